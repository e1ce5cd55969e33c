"""Extended AVS under pixel noise: the landmarks' drift rule does not take noise for drift,
a tick without a plausible VSTIF still measures the target's motion, and in closed loop
extended beats conventional at 1 px (docs/hardware.md, the envelope)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _rig import move_rig, observe, random_motion, scene  # noqa: E402

from avs_viz.config import RunConfig
from avs_viz.controller.landmarks import LandmarkQualifier
from avs_viz.sim import Simulation


def _noisy_rectified(rect, rig, lm, target, rng, noise_px):
    pl, pr = observe(rig, np.vstack([lm, target[None]]))
    px = np.hstack([pl, pr]) + rng.normal(0.0, noise_px, (len(lm) + 1, 4))
    return rect.xyd(px), np.ones(len(px), dtype=bool)


@pytest.mark.parametrize("noise_px", [1.0, 2.0])
def test_pixel_noise_alone_rejects_no_landmark(rig, rect, noise_px):
    """12 stationary landmarks, 200 ticks of small rig motion, fresh pixel noise each tick: no
    landmark is rejected as drifting (the rule with the suspicion by size alone,
    ``SUSPECT_RATIO = 0``, rejects some here: see the second half)."""
    out = []
    for ratio in (LandmarkQualifier.SUSPECT_RATIO, 0.0):
        rng = np.random.default_rng(7)
        lm, target = scene(rng, 12), np.array([0.0, 0.0, 1.45])
        qual = LandmarkQualifier(12)
        qual.SUSPECT_RATIO = ratio
        rig_k = rig
        q0, ok0 = _noisy_rectified(rect, rig_k, lm, target, rng, noise_px)
        for _ in range(200):
            rig_k = move_rig(rig_k, *random_motion(rng, rot_deg=0.2, trans_m=0.002))
            q1, ok1 = _noisy_rectified(rect, rig_k, lm, target, rng, noise_px)
            qual.fit(q0, ok0, q1, ok1, "projective", gate_px=1.5)
            q0, ok0 = q1, ok1
        out.append(qual.n_rejected)
    assert out[0] == 0
    assert out[1] > 0  # the check can fail: by size alone, noise gets landmarks rejected


def test_a_tick_without_a_vstif_measures_the_target_by_the_jacobian():
    """Extended mode, tracking: an observation whose landmarks are all lost has no VSTIF; the
    target-motion filter's path grows by the observed change less the Jacobian's prediction
    for the joints' step (ff_fill), and stays as it was with ff_fill off."""
    for fill in (True, False):
        sim = Simulation(RunConfig(duration=2.0, seed=0).with_(vision="geometric", ff_fill=fill))
        sim.explore()
        for _ in range(20):
            sim.tick()
        ctrl = sim.controller
        prev = ctrl._prev
        J = ctrl.J
        s_before = ctrl.filter._s.copy()
        obs = sim.observe()
        blind = dataclasses.replace(obs, landmarks_ok=np.zeros_like(obs.landmarks_ok))
        ctrl.step(blind)
        assert ctrl.status.x_prime is None
        grown = ctrl.filter._s - s_before
        if fill:
            expected = (blind.x_o - prev.x_o) - J @ (blind.theta - prev.theta)
            np.testing.assert_allclose(grown, expected, rtol=0, atol=1e-9)
        else:
            np.testing.assert_array_equal(grown, np.zeros(4))


@pytest.mark.parametrize("seed", [0, 1])
def test_extended_beats_conventional_at_one_pixel_of_noise(seed):
    """1 px of noise, 50 ms of servo lag and a tick of delay the controller is not told, 300
    mm/s with 5 m/s^2 reversals: extended's mean error is well below conventional's."""
    plant = dict(noise_px=1.0, servo_tau_s=0.05, plant_delay_s=2 / 30, target_accel=5.0, speed_mm_s=300.0)
    res = {}
    for mode in ("conventional", "extended"):
        run = RunConfig(duration=12.0, seed=seed).with_(vision="geometric", mode=mode, **plant)
        res[mode] = Simulation(run).run()
    assert not res["extended"].lost and not res["conventional"].lost
    assert res["extended"].mean_error_px < 0.75 * res["conventional"].mean_error_px


@pytest.mark.parametrize(("noise_px", "lag_s"), [(0.0, 0.0), (2.0, 0.0), (2.0, 0.1)])
def test_the_exploration_goes_on_until_the_jacobian_is_known(noise_px, lag_s):
    """Without noise two cycles give the Jacobian to within the steps' curvature (0.5 %) and
    the exploration stops there; at 2 px
    (and with a 100 ms servo lag that shortens every step) it explores on with longer steps
    until its standard error is small, and the initial Jacobian is within 25% of the truth
    (two cycles left it 35% off without lag, 140% with it)."""
    run = RunConfig(duration=3.0, seed=3).with_(vision="geometric", noise_px=noise_px, servo_tau_s=lag_s)
    sim = Simulation(run)
    sim.explore()
    ctrl = sim.controller
    J_true = sim.world.truth.true_jacobian()
    err = np.linalg.norm(ctrl.J - J_true) / np.linalg.norm(J_true)
    cycles = ctrl._cycles
    if noise_px == 0:
        assert cycles == ctrl.config.explore_cycles and err < 0.01
    else:
        assert cycles > ctrl.config.explore_cycles and err < 0.25


def test_without_ff_fill_the_vstif_is_judged_by_the_jacobian_and_used_at_speed():
    """ff_fill off: the filter is not taught on rejected ticks, so the VSTIF is judged against
    J dtheta as before; at 1500 mm/s it is used on nearly every tracking tick (judged against
    the filter instead, a filter that starts at rest would reject the fast target's VSTIFs
    and never learn its speed)."""
    run = RunConfig(duration=3.0, seed=0).with_(vision="geometric", speed_mm_s=1500.0, ff_fill=False)
    sim = Simulation(run)
    sim.run()
    track = [r for r in sim.records if r.phase == "track"]
    assert sum(r.x_prime is not None for r in track) >= 0.9 * len(track)


def test_the_feed_forward_is_weighed_by_what_the_filter_knows_of_the_velocity():
    """ff_shrink: v v^2 / (v^2 + var) per coordinate, the variance being the IMM's mixture
    variance of its velocity (written out here from the two models' states); off, v whole."""
    sim = Simulation(RunConfig(duration=3.0, seed=1).with_(vision="geometric", noise_px=1.0, ff_shrink=True))
    sim.explore()
    for _ in range(40):
        sim.tick()
    ctrl = sim.controller
    f = ctrl.filter
    v = f.velocity
    var = sum(f.mu[j] * (f._Pj[j, :, 1, 1] + (f._xj[j, :, 1] - v) ** 2) for j in range(2))
    np.testing.assert_allclose(f.velocity_variance, var, rtol=1e-12)
    np.testing.assert_allclose(ctrl._v_ff(), v * v * v / (v * v + var), rtol=1e-12)
    assert np.abs(ctrl._v_ff()).max() < np.abs(v).max()
    ctrl.config = dataclasses.replace(ctrl.config, ff_shrink=False)
    np.testing.assert_array_equal(ctrl._v_ff(), v)


def test_render_start_up_at_two_pixels_keeps_the_target():
    """Render vision, 2 px, seed 6: with the default null-space pull towards the start posture
    (null_gain 2/s) the run is not lost within its 3 s. At 0.5/s the noise-driven commands turn
    the arm along its redundant directions until the target's template no longer matches, unless
    the feed-forward is weighed by its uncertainty (ff_shrink, off by default; docs/hardware.md).
    All with ff_weigh off: the feed-forward weighed by its skill keeps the 0.5/s run too."""
    res = {}
    for null_gain, shrink in ((None, False), (0.5, False), (0.5, True)):
        run = RunConfig(duration=3.0, seed=6).with_(vision="render", noise_px=2.0, ff_shrink=shrink, ff_weigh=False)
        if null_gain is not None:
            run = run.with_(null_gain=null_gain)
        res[null_gain, shrink] = Simulation(run).run()
    assert not res[None, False].lost
    assert res[0.5, False].lost  # the check can fail
    assert not res[0.5, True].lost
