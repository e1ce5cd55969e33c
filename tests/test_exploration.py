"""The initial exploration with a target that does not wait (``explore_target_motion``): the fit
separates the target's own smooth image motion from the joints' dither, on synthetic data built
here without the module's spline, and in a closed loop whose target moves from the first tick."""

import numpy as np
import pytest

from avs_viz.config import RunConfig
from avs_viz.controller.exploration import jacobian_with_target_motion, spline_basis
from avs_viz.controller.jacobian import exploration_moves, jacobian_from_exploration
from avs_viz.sim import Simulation

DT = 1.0 / 30.0


def _poses(n: int, step: float, cycles: int, held_cycles: int) -> np.ndarray:
    """Joint values seen over an exploration: the designed moves summed, from zero."""
    moves = [np.tile(exploration_moves(n, step), (cycles, 1))]
    moves += [exploration_moves(n, 2 * step, hold=2)] * held_cycles
    return np.vstack([np.zeros((1, n)), np.cumsum(np.vstack(moves), axis=0)])


def _target(ts: np.ndarray) -> np.ndarray:
    """A target's own image motion (k, 4) [px], smooth in time and far larger than the joints':
    a back-and-forth of +-120 px with a period of 1.6 s in x, a drift and a bend in y."""
    x = 120.0 * np.sin(2 * np.pi * ts / 1.6)
    y = 40.0 * ts - 15.0 * ts**2
    return np.stack([x, y, x - 8.0 * np.cos(2 * np.pi * ts / 1.6), y], axis=1)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_fit_recovers_the_jacobian_from_under_a_moving_target(seed):
    rng = np.random.default_rng(seed)
    n, m = 7, 4
    J = rng.normal(0.0, 500.0, (m, n))  # [px/rad], columns x 0.02 rad: ~10 px a move
    th = 0.3 + _poses(n, 0.02, cycles=2, held_cycles=2)
    ts = DT * np.arange(len(th))
    xs = 300.0 + (th - th[0]) @ J.T + _target(ts) + rng.normal(0.0, 0.5, (len(th), m))
    J_fit, rel_se, moved = jacobian_with_target_motion(th, xs, ts)
    err = np.linalg.norm(J_fit - J) / np.linalg.norm(J)
    assert moved and err < 0.05 and err < 3.0 * rel_se and rel_se < 0.1
    # the fit that takes the target as still books its motion to the joints
    J_still = jacobian_from_exploration(th - th.mean(axis=0), xs - xs.mean(axis=0))
    assert np.linalg.norm(J_still - J) / np.linalg.norm(J) > 0.5


def test_a_target_that_waits_gives_the_fit_without_its_motion():
    rng = np.random.default_rng(4)
    J = rng.normal(0.0, 500.0, (4, 7))
    th = _poses(7, 0.02, cycles=2, held_cycles=1)
    ts = DT * np.arange(len(th))
    xs = 300.0 + th @ J.T + rng.normal(0.0, 0.5, (len(th), 4))
    J_fit, rel_se, moved = jacobian_with_target_motion(th, xs, ts)
    J_still, se_still = jacobian_from_exploration(th - th.mean(axis=0), xs - xs.mean(axis=0), with_error=True)
    assert not moved and rel_se == se_still
    np.testing.assert_array_equal(J_fit, J_still)
    # an F test passed by fiat (alpha > 1) is not enough: the spline leaves J less well known
    assert jacobian_with_target_motion(th, xs, ts, alpha=1.1)[1:] == (se_still, False)


def test_the_spline_basis_holds_cubics_and_sums_to_one():
    ts = np.sort(np.random.default_rng(5).uniform(0.0, 1.3, 50))
    B = spline_basis(ts, 0.25)
    assert B.shape == (50, 6 + 3)
    np.testing.assert_allclose(B.sum(axis=1), 1.0, atol=1e-12)
    cubic = 2.0 - ts + 3.0 * ts**2 - 1.5 * ts**3
    coef, *_ = np.linalg.lstsq(B, cubic, rcond=None)
    np.testing.assert_allclose(B @ coef, cubic, atol=1e-9)


def _explored(target_motion: bool) -> Simulation:
    """A dev-split run (seed 100, not a test-split seed) whose target moves from the first tick."""
    run = RunConfig(duration=2.0, seed=100).with_(
        vision="geometric",
        noise_px=0.5,
        speed_mm_s=1050.0,
        target_accel=5.0,
        moving_start=True,
        explore_target_motion=target_motion,
    )
    sim = Simulation(run)
    sim.explore()
    return sim


def test_a_moving_start_ends_the_exploration_well_before_its_cap():
    """Seed 100, 1050 mm/s, 0.5 px: with the target's motion in the fit the exploration ends
    after 2 of its 8 cycles (32 ticks of at most 304), the initial Jacobian 21 % off the truth at
    the target's last position (the target moved on meanwhile, and the Jacobian with it); without,
    it runs to its cap (302 ticks) and the Jacobian is 320 % off."""
    sim = _explored(True)
    cap = sim.controller.longest_exploration_ticks()
    J_true = sim.world.truth.true_jacobian()
    J0 = sim.controller.status.J
    assert sim.exploration_ticks < 0.4 * cap
    assert np.linalg.norm(J0 - J_true) / np.linalg.norm(J_true) < 0.3
    still = _explored(False)
    assert still.exploration_ticks > 0.95 * cap
    J0 = still.controller.status.J
    assert np.linalg.norm(J0 - still.world.truth.true_jacobian()) / np.linalg.norm(J_true) > 2.0
