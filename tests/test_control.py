"""The control law (eq. 29), its guards, and closed-loop behaviour on a linear toy plant."""

import dataclasses
import math
import warnings

import numpy as np
import pytest
import scipy.linalg
from _rig import observe, scene

from avs_viz.config import ControllerConfig
from avs_viz.controller.control import AVSController, TargetMotionFilter, damped_pinv, servo_command
from avs_viz.controller.jacobian import RLSJacobian
from avs_viz.controller.stereo import StereoRectifier
from avs_viz.errors import AVSError, ConfigError
from avs_viz.interface import JointLimits, Observation


def test_damped_pinv_is_exact_above_the_threshold_and_suppresses_weak_directions():
    rng = np.random.default_rng(0)
    U, _ = np.linalg.qr(rng.normal(size=(4, 4)))
    V, _ = np.linalg.qr(rng.normal(size=(7, 7)))
    s = np.array([450.0, 300.0, 10.0, 1e-6])  # a strong, a medium, a depth-like and a null direction
    J = U @ np.diag(s) @ V[:4]
    np.testing.assert_allclose(damped_pinv(J, 0.0), np.linalg.pinv(J, rcond=1e-12), rtol=1e-6, atol=1e-9)
    Jd = damped_pinv(J, 0.1)  # eps = 45
    # exact inverse on the strong directions
    np.testing.assert_allclose(J @ Jd @ U[:, :2], U[:, :2], atol=1e-9)
    # gain sigma / eps^2 below the threshold: the depth direction is 20x weaker, the null one ~0
    np.testing.assert_allclose(np.linalg.norm(Jd @ U[:, 2]), 10.0 / 45.0**2, rtol=1e-9)
    assert np.linalg.norm(Jd @ U[:, 3]) < 1e-8
    assert np.isfinite(damped_pinv(np.zeros((4, 7)), 0.1)).all()


def test_zero_error_and_no_target_motion_give_zero_command():
    rng = np.random.default_rng(1)
    c = ControllerConfig(latency_ticks=1)
    J = rng.normal(0, 300, (4, 7))
    x_od = np.array([320.0, 240.0, 320.0, 240.0])
    theta = rng.normal(size=7)
    u, _ = servo_command(c, J, x_od, x_od.copy(), theta, np.zeros(4), [np.zeros(7)], theta.copy())
    np.testing.assert_allclose(u, 0.0, atol=1e-12)
    u, _ = servo_command(c.__class__(mode="conventional"), J, x_od, x_od.copy(), theta, None, [np.zeros(7)], theta)
    np.testing.assert_allclose(u, 0.0, atol=1e-12)


def test_command_reduces_the_error_at_the_gain_and_cancels_target_motion():
    """With the true J (full row rank), J u = K e - v exactly (no damping, no latency)."""
    rng = np.random.default_rng(2)
    c = ControllerConfig(latency_ticks=0, damping=0.0, null_gain=0.0, gain=5.0)
    J = rng.normal(0, 300, (4, 7))
    x_od, x_o = np.array([320.0, 240, 320, 240]), np.array([300.0, 250, 310, 250])
    v = np.array([50.0, -10, 50, -10])
    u, _ = servo_command(c, J, x_od, x_o, np.zeros(7), v, [], None)
    np.testing.assert_allclose(J @ u, 5.0 * (x_od - x_o) - v, rtol=1e-9, atol=1e-9)


def test_latency_prediction_accounts_for_pending_commands():
    """A pending command that will already remove the error leaves nothing to command."""
    rng = np.random.default_rng(3)
    c = ControllerConfig(latency_ticks=1, damping=0.0, null_gain=0.0, gain=5.0)
    J = rng.normal(0, 300, (4, 7))
    x_od = np.array([320.0, 240, 320, 240])
    e = np.array([3.0, -1.0, 2.0, -1.0])
    u_pending = np.linalg.pinv(J) @ (e / c.dt)  # moves the feature by e over one tick
    u, _ = servo_command(c, J, x_od, x_od - e, np.zeros(7), None, [u_pending], None)
    np.testing.assert_allclose(u, 0.0, atol=1e-9)


def test_null_space_term_pulls_the_posture_home_without_moving_the_features():
    """The posture term of eq. 29's command, (I - J^+ J) k_n (theta_h - theta), against the null
    space of J computed here by SVD (scipy): it moves only there, and on a plant that moves as J
    says the posture's null-space offset decays by (1 - k_n dt) a tick while the features stay."""
    rng = np.random.default_rng(5)
    c = ControllerConfig(latency_ticks=0, damping=0.0, null_gain=2.0, null_speed_max=math.inf, gain=5.0)
    J = rng.normal(0, 300, (4, 7))
    N = scipy.linalg.null_space(J)  # (7, 3)
    x_od = np.array([320.0, 240, 320, 240])
    home = rng.normal(size=7)
    theta = home + rng.normal(0, 0.1, 7)
    u, _ = servo_command(c, J, x_od, x_od.copy(), theta, None, [], home)
    np.testing.assert_allclose(u, N @ N.T @ (c.null_gain * (home - theta)), atol=1e-12)
    np.testing.assert_allclose(J @ u, 0.0, atol=1e-9)
    offset0 = N.T @ (theta - home)
    x = x_od.copy()
    for _ in range(30):
        u, _ = servo_command(c, J, x_od, x, theta, None, [], home)
        theta = theta + u * c.dt
        x = x + J @ u * c.dt
    np.testing.assert_allclose(N.T @ (theta - home), offset0 * (1 - c.null_gain * c.dt) ** 30, atol=1e-12)
    np.testing.assert_allclose(x, x_od, atol=1e-9)
    # far from the posture the pull keeps its direction at a bounded speed (its largest joint's)
    far = home + 0.5 * (theta - home) / np.abs(theta - home).max()  # 0.5 rad off at most: 1 rad/s unbounded
    bounded = dataclasses.replace(c, null_speed_max=0.3)
    u, _ = servo_command(bounded, J, x_od, x_od.copy(), far, None, [], home)
    np.testing.assert_allclose(u, N @ N.T @ (0.3 * (home - far) / np.abs(home - far).max()), atol=1e-12)
    near = home + 0.1 * (theta - home) / np.abs(theta - home).max()  # 0.2 rad/s: within the bound
    u_near, _ = servo_command(bounded, J, x_od, x_od.copy(), near, None, [], home)
    np.testing.assert_allclose(u_near, N @ N.T @ (2.0 * (home - near)), atol=1e-12)


def test_target_motion_filter_recovers_constant_velocity_from_noisy_increments():
    rng = np.random.default_rng(4)
    dt = 1 / 30
    f = TargetMotionFilter(4, dt, meas_noise_px=0.5, accel_px_s2=300.0, gate=4.0)
    v = np.array([100.0, -20.0, 100.0, -20.0])
    pos = np.zeros(4)
    noise_prev = np.zeros(4)
    for _ in range(150):
        noise = rng.normal(0, 0.3, 4)
        f.update(v * dt + noise - noise_prev)  # increments of a noisy position measurement
        noise_prev = noise
        pos += v * dt
    assert np.abs(f.velocity - v).max() < 8.0  # px/s, against 0.3 px noise per tick (9 px/s raw)
    # a reversal is followed within two ticks (a plain constant-velocity filter is still
    # about half the jump off then: the manoeuvre restart is what turns it round)
    for _ in range(2):
        f.update(-v * dt)
    assert np.abs(f.velocity + v).max() < 0.25 * np.abs(v).max()


def _toy_run(mode: str, rng, ticks=600, latency=1):
    """x(k+1) = x(k) + J_true u T + v T: a linear plant with a constant-velocity target. It has
    no posture to hold (the arm travels without bound after the target), so no null-space pull:
    through the estimate's error it would fight the task."""
    c = ControllerConfig(mode=mode, latency_ticks=latency, gain=8.0, null_gain=0.0)
    J_true = rng.normal(0, 300, (4, 7))
    est = RLSJacobian(J_true + rng.normal(0, 20, J_true.shape), rho=c.rho, p0=c.p0, trace_max=c.trace_max)
    filt = TargetMotionFilter(4, c.dt, c.ff_meas_noise_px, c.ff_accel_px_s2, c.ff_maneuver_gate)
    x_od = np.array([320.0, 240, 320, 240])
    v_t = np.array([120.0, 30.0, 120.0, 30.0])  # px/s
    x, theta = x_od.copy(), np.zeros(7)
    pending = [np.zeros(7)] * latency
    prev = None
    errs = []
    for _ in range(ticks):
        x_meas = x + rng.normal(0, 0.1, 4)
        if prev is not None:
            dth = theta - prev[1]
            if mode == "extended":
                dx_self = J_true @ dth + rng.normal(0, 0.1, 4)
                est.update(dth, dx_self)
                filt.update(x_meas - prev[0] - dx_self)
            else:
                est.update(dth, x_meas - prev[0])
        u, _ = servo_command(
            c, est.J, x_od, x_meas, theta, filt.velocity if mode == "extended" else None, pending, np.zeros(7)
        )
        prev = (x_meas, theta.copy())
        if latency:  # the oldest pending command moves the plant; u joins the queue
            u_apply, pending = pending[0], pending[1:] + [u]
        else:
            u_apply = u
        theta = theta + u_apply * c.dt
        x = x + J_true @ (u_apply * c.dt) + v_t * c.dt
        errs.append(np.linalg.norm(x[:2] - x_od[:2]))
    return np.array(errs)


def test_extended_mode_steady_error_is_far_below_conventional_on_a_toy_plant():
    ext = _toy_run("extended", np.random.default_rng(5))
    conv = _toy_run("conventional", np.random.default_rng(5))
    ext_ss, conv_ss = ext[-200:].mean(), conv[-200:].mean()
    assert np.isfinite(conv_ss) and np.isfinite(ext_ss)
    # conventional: feedback only, so it lags a constant-velocity target by pixels (here by
    # less than |v| / K = 15.5 px)
    assert conv_ss > 2.0
    assert ext_ss < 0.2 * conv_ss
    assert ext_ss < 1.0


def test_controller_config_rejects_bad_values():
    for bad in (
        dict(mode="fast"),
        dict(model="cubic"),
        dict(rho=0.0),
        dict(rho=1.2),
        dict(gain=-1.0),
        dict(latency_ticks=-1),
        dict(latency_ticks=1.5),
        dict(gain=float("nan")),
        dict(u_max=0),
        dict(null_speed_max=0.0),
        dict(null_speed_max=float("nan")),
        dict(null_speed_max="fast"),
    ):
        with pytest.raises(ConfigError):
            ControllerConfig(**bad)
    assert ControllerConfig(null_speed_max=math.inf).null_speed_max == math.inf  # no bound


# ----------------------------------------------------------------------------- the controller's guards
def controller(n=6, **config) -> AVSController:
    lim = JointLimits(-np.ones(n), np.ones(n), np.full(n, 2.0))
    return AVSController(ControllerConfig(**config), lim, (640, 480))


def observation(L=12, n=6, **changes) -> Observation:
    good = dict(
        target_left=np.array([300.0, 200.0]),
        target_right=np.array([290.0, 200.0]),
        target_ok=True,
        landmarks_left=np.zeros((L, 2)),
        landmarks_right=np.zeros((L, 2)),
        landmarks_ok=np.ones(L, bool),
        t=0.0,
        theta=np.zeros(n),
    )
    return Observation(**dict(good, **changes))


def test_misfit_observation_arrays_are_refused_before_anything_changes(rect):
    c = controller()
    c.rectifier = rect
    for key, bad in (
        ("landmarks_ok", np.ones(10, bool)),
        ("landmarks_right", np.zeros((11, 2))),
        ("landmarks_left", np.zeros((12, 3))),
        ("landmarks_ok", np.ones(12, int)),
        ("target_left", np.zeros(3)),
        ("theta", np.zeros(5)),
        ("landmarks_left", [[0.0, 0.0]] * 12),
    ):
        with pytest.raises(AVSError, match="observation arrays"):
            c.step(observation(**{key: bad}))
    assert c.phase == "explore" and c._prev is None and c.landmarks is None  # nothing was taken in


def _explore_linear(c: AVSController, A: np.ndarray) -> Observation:
    """Run ``c``'s exploration on the plant ``x = x0 + A theta`` until it tracks; the last observation."""
    theta, obs = np.zeros(c.n), None
    for k in range(200):
        x = np.array([300.0, 200.0, 290.0, 200.0]) + A @ theta
        obs = observation(n=c.n, target_left=x[:2], target_right=x[2:], t=k * c.config.dt, theta=theta.copy())
        theta = theta + c.step(obs) * c.config.dt
        if c.phase == "track":
            return obs
    raise AssertionError("exploration did not finish")


@pytest.mark.parametrize("mode", ["extended", "conventional", "dynamic-broyden"])
def test_only_an_extended_tracking_tick_needs_the_rectifier(rig, mode):
    rng = np.random.default_rng(3)  # any plant: the test is about when the rectifier is asked for
    A = rng.normal(0.0, 100.0, (4, 6))
    c = controller(mode=mode)
    obs = _explore_linear(c, A)  # explored without a rectifier
    nxt = observation(t=obs.t + c.config.dt, theta=obs.theta)
    if mode == "extended":
        with pytest.raises(AVSError, match="not calibrated"):
            c.step(nxt)
        c.calibrate(*observe(rig, scene(np.random.default_rng(100), 12)))  # allowed: no extended tick tracked yet
    u = c.step(nxt)
    assert np.isfinite(u).all() and c.phase == "track"


def test_switching_to_extended_without_a_rectifier_is_refused_and_changes_nothing():
    c = controller(mode="dynamic-broyden")
    _explore_linear(c, np.random.default_rng(4).normal(0.0, 100.0, (4, 6)))
    est = c.estimator
    with pytest.raises(AVSError, match="rectification"):
        c.set_params(mode="extended")
    assert c.config.mode == "dynamic-broyden" and c.estimator is est


def test_a_point_on_the_line_at_infinity_is_an_unusable_landmark_not_an_exception():
    """A landmark that a rectifying homography sends to infinity gives a non-finite row,
    marked unusable, without a warning; the other rows are rectified exactly (by hand here)."""
    H_left = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, -5.0]])  # w = x - 5
    rect = StereoRectifier(np.eye(3), H_left, np.eye(3), (640, 480), 0.0)
    c = controller()
    c.rectifier = rect
    obs = observation(
        L=2,
        landmarks_left=np.array([[5.0, 1.0], [7.0, 2.0]]),
        landmarks_right=np.array([[3.0, 1.0], [6.0, 2.0]]),
        target_left=np.array([8.0, 1.0]),
        target_right=np.array([6.0, 1.0]),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        q, ok = c._rectified(obs)
    assert not np.isfinite(q[0]).all() and not ok[0]
    assert ok[1] and ok[2]
    np.testing.assert_allclose(q[1], [7.0 / 2.0, (2.0 / 2.0 + 2.0) / 2, 7.0 / 2.0 - 6.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(q[2], [8.0 / 3.0, (1.0 / 3.0 + 1.0) / 2, 8.0 / 3.0 - 6.0], rtol=0, atol=1e-15)


def test_guard_clamps_speed_keeps_direction_stops_at_limits_and_says_so():
    n = 6
    c = controller(n, u_max=0.5, latency_ticks=1)  # vmax = 1 rad/s per joint
    theta = np.zeros(n)
    u = np.array([0.2, -0.4, 0.1, 0.0, 0.3, -0.1])
    np.testing.assert_array_equal(c._guard(theta, u), u)  # within every limit: untouched
    assert c.status.guard_clipped == 0
    fast = 10.0 * u  # 4 rad/s on joint 1
    out = c._guard(theta, fast)
    np.testing.assert_allclose(out, fast / 4.0, rtol=1e-15)  # one factor for all joints
    assert np.abs(out).max() == pytest.approx(1.0) and c.status.guard_clipped == 1
    margin = 0.02 + 1.0 * c.config.dt * 2  # 0.02 rad + what the latency covers at vmax
    at_limit = theta.copy()
    at_limit[0], at_limit[1] = 1.0 - margin, -1.0 + margin / 2  # joint 0 near its upper, 1 past its lower margin
    out = c._guard(at_limit, u)
    np.testing.assert_array_equal(out, [0.0, 0.0, 0.1, 0.0, 0.3, -0.1])  # no further into a limit
    assert c.status.guard_clipped == 1
    out = c._guard(at_limit, -u)  # away from the limits is allowed
    np.testing.assert_array_equal(out, -u)
    assert c.status.guard_clipped == 0
    for bad in (np.full(n, np.nan), np.ones(n + 1)):
        np.testing.assert_array_equal(c._guard(theta, bad), np.zeros(n))
        assert c.status.notice == "non-finite command suppressed"


def test_step_reports_the_command_before_the_guard(rect):
    c = controller(u_max=0.1)
    c.rectifier = rect
    u = c.step(observation())  # the first exploration move: explore_step / dt = 0.6 rad/s on joint 0
    np.testing.assert_allclose(c.status.u_raw, [c.config.explore_step / c.config.dt, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(u, [0.2, 0, 0, 0, 0, 0])  # clamped to 0.1 * 2 rad/s
    assert c.status.guard_clipped == 1
    np.testing.assert_array_equal(c.status.u, u)
