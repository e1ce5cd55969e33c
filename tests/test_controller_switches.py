"""The controller's additions to the published method, each switched off by a setting, and the
modes behind one interface: every switch changes what it claims, with numbers."""

import copy
import dataclasses

import numpy as np
import pytest

from avs_viz import config as config_module
from avs_viz.config import ControllerConfig, RunConfig
from avs_viz.controller import config as controller_config
from avs_viz.controller.control import AVSController
from avs_viz.controller.jacobian import exploration_moves
from avs_viz.controller.modes import MODES, Mode
from avs_viz.controller.modes.extended import ExtendedMode
from avs_viz.controller.target_motion import IMMTargetFilter, RawTargetMotion
from avs_viz.errors import ConfigError
from avs_viz.interface import JointLimits, Observation
from avs_viz.sim import Simulation

SWITCHES = ("guard", "ff_accel", "ff_filter", "explore_until_known", "explore_target_motion", "vstif_gate")


def tracking(ticks: int = 20, seed: int = 0, **changes) -> Simulation:
    """A geometric-vision run past its exploration and ``ticks`` tracking ticks."""
    sim = Simulation(RunConfig(duration=6.0, seed=seed).with_(vision="geometric", **changes))
    sim.explore()
    for _ in range(ticks):
        sim.tick()
    return sim


def test_every_switch_is_on_by_default_and_takes_only_true_or_false():
    c = ControllerConfig()
    assert all(getattr(c, name) is True for name in SWITCHES)
    for name in SWITCHES:
        with pytest.raises(ConfigError, match=name):
            ControllerConfig(**{name: 1})


# ----------------------------------------------------------------------------- guard
def small_controller(n=6, **config) -> AVSController:
    """Joint limits +-1 rad, 2 rad/s."""
    return AVSController(ControllerConfig(**config), JointLimits(-np.ones(n), np.ones(n), np.full(n, 2.0)), (640, 480))


def test_without_the_guard_the_command_is_only_clamped_to_the_joint_limits():
    on, off = small_controller(u_max=0.5), small_controller(u_max=0.5, guard=False)
    theta = np.zeros(6)
    u = np.array([1.5, -0.4, 0.1, 0.0, 0.3, -0.1])  # joint 0 at 75 % of its limit, past u_max = 50 %
    np.testing.assert_allclose(on._guard(theta, u), u / 1.5, rtol=1e-15)  # scaled as a whole to 1 rad/s
    assert on.status.guard_clipped == 1
    np.testing.assert_array_equal(off._guard(theta, u), u)  # within the limits: untouched
    assert off.status.guard_clipped == 0
    fast = np.array([3.0, -5.0, 0.1, 0.0, 0.3, -0.1])
    np.testing.assert_array_equal(off._guard(theta, fast), [2.0, -2.0, 0.1, 0.0, 0.3, -0.1])  # each joint alone
    assert off.status.guard_clipped == 1
    near = theta.copy()
    near[0] = 0.99  # inside the guard's margin (0.02 rad + the latency's 2 ticks at 1 rad/s), short of the limit
    assert on._guard(near, u)[0] == 0.0
    np.testing.assert_array_equal(off._guard(near, u), u)
    at = theta.copy()
    at[0], at[1] = 1.0, -1.0  # at the limits: no further
    np.testing.assert_array_equal(off._guard(at, u), [0.0, 0.0, 0.1, 0.0, 0.3, -0.1])
    np.testing.assert_array_equal(off._guard(at, -u), -u)  # away from them is allowed
    np.testing.assert_array_equal(off._guard(theta, np.full(6, np.nan)), np.zeros(6))
    assert off.status.notice == "non-finite command suppressed"


# ----------------------------------------------------------------------------- feed-forward
@pytest.mark.parametrize("accel", [True, False])
def test_the_acceleration_feed_forward_adds_the_filters_acceleration_or_nothing(accel):
    """With the identified drive the velocity fed forward is v + a (H + T/2) (law.servo_command):
    the addition is along the IMM's acceleration, one positive factor for every coordinate; with
    ff_accel off it is the filter's velocity exactly (both unweighed: ff_weigh off)."""
    sim = tracking(ticks=0, speed_mm_s=600.0, target_accel=5.0, ff_accel=accel, ff_weigh=False)
    ctrl = sim.controller
    assert isinstance(ctrl.filter, IMMTargetFilter)
    factors = []
    for _ in range(60):
        sim.tick()
        v, a = ctrl._v_ff(), ctrl.filter.acceleration
        added = ctrl.status.v_target - v
        if not accel:
            np.testing.assert_array_equal(added, np.zeros(4))
        elif np.abs(a).min() > 1.0:
            factors.append(added / a)
    if accel:
        assert len(factors) > 30
        for k in factors:
            np.testing.assert_allclose(k, k[0], rtol=1e-9)  # along the acceleration
            assert 0.0 < k[0] < 0.2  # H + T/2 [s]: the drive's delay, a few ticks


def test_without_the_filter_the_feed_forward_is_the_last_ticks_target_motion_over_the_period():
    """ff_filter off: eq. 29's dx'_ro / T, with dx'_ro = x_o(k) - x'_o(k) (eq. 27); on a tick
    without a VSTIF (ff_fill) the observed change less J dtheta, over T (unweighed: ff_weigh off)."""
    sim = tracking(ticks=0, speed_mm_s=600.0, ff_filter=False, ff_weigh=False)
    ctrl = sim.controller
    assert isinstance(ctrl.filter, RawTargetMotion)
    T = ctrl.config.dt
    for _ in range(20):
        rec = sim.tick()
        assert rec.x_prime is not None
        np.testing.assert_allclose(ctrl.status.v_target, (rec.x_meas - rec.x_prime) / T, rtol=0, atol=1e-12)
    prev, J = ctrl._prev, ctrl.J
    obs = sim.observe()
    blind = dataclasses.replace(obs, landmarks_ok=np.zeros_like(obs.landmarks_ok))
    ctrl.step(blind)
    assert ctrl.status.x_prime is None
    expected = (blind.x_o - prev.x_o - J @ (blind.theta - prev.theta)) / T
    np.testing.assert_allclose(ctrl.status.v_target, expected, rtol=0, atol=1e-9)
    # and it is not what the default filter feeds forward
    filtered = tracking(ticks=20, speed_mm_s=600.0).controller.status.v_target
    assert np.abs(filtered - ctrl.status.v_target).max() > 1.0


# ----------------------------------------------------------------------------- exploration
@pytest.mark.parametrize("until_known", [True, False])
def test_the_exploration_goes_on_only_until_known(until_known):
    """At 2 px the Jacobian is not known after two cycles: by default more cycles follow;
    without explore_until_known exactly two, 2 x 14 moves, the flush and the fit."""
    sim = Simulation(
        RunConfig(duration=3.0, seed=3).with_(vision="geometric", noise_px=2.0, explore_until_known=until_known)
    )
    sim.explore()
    ctrl, c = sim.controller, sim.controller.config
    moves = len(exploration_moves(7, c.explore_step))  # 14
    if until_known:
        assert ctrl._cycles > c.explore_cycles and sim.exploration_ticks > 2 * moves + 4
        assert ctrl.longest_exploration_ticks() == 2 * moves + 6 * 3 * moves + 8 * (c.latency_ticks + 2)
    else:
        assert ctrl._cycles == c.explore_cycles == 2
        assert sim.exploration_ticks == 2 * moves + (c.latency_ticks + 2) + 1
        assert ctrl.longest_exploration_ticks() == 2 * moves + 2 * (c.latency_ticks + 2)
        assert "relative standard error" in sim.records[-1].notice  # said, not explored on


# ----------------------------------------------------------------------------- VSTIF gate
@pytest.mark.parametrize("gate", [True, False])
def test_without_the_gate_an_implausible_vstif_teaches_the_jacobian(gate):
    """Every landmark seen 30 px to the right, the joints where they were: the VSTIF says the
    rig moved, the observed change says it did not. The gate rejects it (Jacobian frozen);
    without the gate the estimator is taught its self-motion, exactly."""
    sim = tracking(vstif_gate=gate)
    ctrl = sim.controller
    prev, obs = ctrl._prev, sim.observe()
    shift = np.array([30.0, 0.0])
    odd = dataclasses.replace(
        obs, landmarks_left=obs.landmarks_left + shift, landmarks_right=obs.landmarks_right + shift
    )
    probe = copy.deepcopy(ctrl)
    split = probe._split(prev, odd)
    assert split is not None and not probe.mode.fallback
    expected = odd.x_o - prev.x_o - probe._v_ff() * (odd.t - prev.t)
    assert not ExtendedMode.plausible(split, expected)
    est, J_before = copy.deepcopy(ctrl.estimator), ctrl.J
    ctrl.step(odd)
    if gate:
        assert "implausible" in ctrl.status.notice and ctrl.status.x_prime is None
        np.testing.assert_array_equal(ctrl.J, J_before)
    else:
        assert "implausible" not in ctrl.status.notice
        np.testing.assert_array_equal(ctrl.status.x_prime, split.x_prime)
        est.update(odd.theta - prev.theta, split.dx_self_epipolar)
        np.testing.assert_array_equal(ctrl.J, est.J)
        assert np.abs(ctrl.J - J_before).max() > 0.1


def test_the_published_method_runs_with_every_addition_off():
    """All additions off (the identified drive, the filter, the acceleration, the damping, the
    null-space pull, the guard, the exploration until known and its target model, the gate): a 600 mm/s line tracked,
    each tick's command the guard's plain clamp of eq. 29's."""
    published = dict(
        drive_id=False,
        ff_filter=False,
        ff_accel=False,
        damping=0.0,
        null_gain=0.0,
        guard=False,
        explore_until_known=False,
        explore_target_motion=False,
        vstif_gate=False,
    )
    sim = Simulation(RunConfig(duration=3.0, seed=2).with_(vision="geometric", speed_mm_s=600.0, **published))
    res = sim.run()
    track = [r for r in sim.records if r.phase == "track"]
    assert not res.lost and len(track) == 90 and all(np.isfinite(r.u).all() for r in track)
    assert not any("implausible" in r.notice for r in track)
    vel = sim.world.joint_limits().velocity
    for r in track:
        np.testing.assert_array_equal(r.u, np.clip(r.u_raw, -vel, vel))
    assert res.mean_error_px < 30.0  # 18.8 px here, against 2.6 px with every addition on


# ----------------------------------------------------------------------------- modes
def test_the_modes_are_registered_by_the_names_the_settings_accept():
    assert tuple(MODES) == config_module.MODES
    for name, cls in MODES.items():
        assert issubclass(cls, Mode) and cls.name == name
    assert [n for n, cls in MODES.items() if cls.needs_rectifier] == ["extended"]
    assert [n for n, cls in MODES.items() if cls.estimate == "J|v"] == ["dynamic-broyden"]


class HoldMode(Mode):
    """A fourth mode for the test: the exploration's Jacobian kept, nothing fed forward."""

    name = "hold"

    def learn(self, prev, obs):
        self.host.status.notice = "held"

    def feed_forward(self):
        return None, None


def test_a_fourth_mode_is_a_class_and_a_registry_line(monkeypatch):
    monkeypatch.setitem(MODES, "hold", HoldMode)
    monkeypatch.setattr(controller_config, "MODES", (*controller_config.MODES, "hold"))
    ctrl = small_controller(mode="hold", null_gain=0.0, latency_ticks=0, drive_id=False)
    A = np.random.default_rng(9).normal(0.0, 100.0, (4, 6))
    theta = np.zeros(6)
    for k in range(60):
        x = np.array([300.0, 200.0, 290.0, 200.0]) + A @ theta
        obs = Observation(
            target_left=x[:2],
            target_right=x[2:],
            target_ok=True,
            landmarks_left=np.zeros((3, 2)),
            landmarks_right=np.zeros((3, 2)),
            landmarks_ok=np.ones(3, bool),
            t=k / 30,
            theta=theta.copy(),
        )
        theta = theta + ctrl.step(obs) / 30
    assert isinstance(ctrl.mode, HoldMode) and ctrl.status.notice == "held"
    np.testing.assert_allclose(ctrl.J, A, rtol=1e-9, atol=1e-6)  # the exploration's fit, exact on a linear plant
    x = A @ theta + [300.0, 200.0, 290.0, 200.0]
    assert np.abs(x - [320.0, 240.0, 320.0, 240.0]).max() < 0.01  # servoed to the centres from 40 px off
    ctrl.set_params(mode="conventional")
    assert ctrl.mode.name == "conventional" and ctrl.status.notice == "held"
