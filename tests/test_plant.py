"""The hardware plant against ground truth computed here: the lagged and rate-limited drive
(closed forms, a fine Euler integration), a delay in seconds (the switch inside a tick),
the whole-tick pipeline it replaces, the finite-acceleration line, lens distortion against
OpenCV, frame drops at their rate; then the ideal plant against today's world."""

import math
from collections import deque

import cv2
import numpy as np
import pytest

from avs_viz.errors import ConfigError
from avs_viz.interface import JointLimits
from avs_viz.world.lens import check_distortion, distort, distort_px, fold_radius, undistort, undistort_px
from avs_viz.world.paths import LinePath
from avs_viz.world.plant import PLANT_PRESETS, JointPlant, PlantConfig, drive_response, exposure_times, frame_dropped

DT = 1.0 / 30.0
N_J = 3
LIMITS = JointLimits(np.full(N_J, -2.0), np.full(N_J, 2.0), np.array([1.0, 1.5, 2.0]))
LATERAL = np.array([0.0, -1.0, 0.0])


def run_plant(config: PlantConfig, delay_s: float, commands: np.ndarray, q0=None, limits=LIMITS):
    """Joints after each tick when command k is computed from the image of tick k (time k DT), (K, n)."""
    plant = JointPlant(config, limits, delay_s)
    q = np.zeros(len(limits.lower)) if q0 is None else np.array(q0, dtype=float)
    t, out = 0.0, []
    for u in commands:
        plant.command(u, t)
        q = plant.advance(q, t, DT).q
        out.append(q)
        t += DT
    return np.array(out)


def euler_reference(tau, a_max, delay_s, commands, h=1e-5, limits=LIMITS, period=DT, rows=None):
    """The drive ``dw/dt = clip((u - w)/tau, -a, a)`` (``w = u`` when tau = 0 and a = inf) integrated with
    explicit Euler steps of ``h``; command k comes from the image at ``k DT``, and the one in force at
    time s is the last whose image time + delay is <= s (zero before the first). Joints at the end of
    each ``period`` (DT: each tick), ``rows`` of them (default len(commands)), (rows, n)."""
    K = len(commands) if rows is None else rows
    v = limits.velocity
    u_cl = np.clip(commands, -v, v)
    steps_per_tick = int(round(period / h))
    q, w = np.zeros(N_J), np.zeros(N_J)
    out = []
    for k in range(K):
        for i in range(steps_per_tick):
            s = k * period + (i + 0.5) * h
            j = int(math.floor((s - delay_s) / DT + 1e-12))
            u = u_cl[min(j, len(u_cl) - 1)] if j >= 0 else np.zeros(N_J)
            if tau == 0 and math.isinf(a_max):
                w = u
            elif tau == 0:
                w = w + np.clip(u - w, -a_max * h, a_max * h)
            else:
                w = w + h * np.clip((u - w) / tau, -a_max, a_max)
            q = q + h * w
        out.append(q.copy())
    return np.array(out)


# ---------------------------------------------------------------------------- the drive
def test_first_order_lag_step_response_has_its_time_constant():
    tau = 0.1
    u = np.array([1.0, -0.5, 2.0])
    w, dq = drive_response(u, np.zeros(3), tau, tau, math.inf)
    np.testing.assert_allclose(w / u, 1.0 - math.exp(-1.0), rtol=1e-12)  # 63.2 % after tau
    assert abs(w[0] - 0.6321205588) < 1e-9
    # closed form of the displacement: integral of u (1 - e^{-t/tau})
    np.testing.assert_allclose(dq, u * (tau - tau * (1.0 - math.exp(-1.0))), rtol=1e-12)
    # through the plant, tick by tick (no delay), against the same closed form at every tick
    q = run_plant(PlantConfig(servo_tau_s=tau), 0.0, np.tile([0.3, -0.2, 0.1], (30, 1)))
    t = DT * np.arange(1, 31)
    expect = np.outer(t - tau * (1.0 - np.exp(-t / tau)), [0.3, -0.2, 0.1])
    np.testing.assert_allclose(q, expect, rtol=1e-12, atol=1e-15)


def test_acceleration_bound_ramps_at_a_max():
    a = 2.0
    plant = JointPlant(PlantConfig(accel_limit=a), LIMITS, 0.0)
    plant.command(np.array([1.0, -1.0, 0.05]), 0.0)
    ws, qs, q, t = [], [], np.zeros(N_J), 0.0
    for _ in range(30):
        st = plant.advance(q, t, DT)
        q, t = st.q, t + DT
        ws.append(st.w)
        qs.append(q)
    ws, qs = np.array(ws), np.array(qs)
    tt = DT * np.arange(1, 31)
    # the velocity is a ramp of slope a_max until it reaches the command, then holds it
    np.testing.assert_allclose(ws[:, 0], np.minimum(a * tt, 1.0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(ws[:, 1], -np.minimum(a * tt, 1.0), rtol=0, atol=1e-12)
    assert np.all(np.abs(np.diff(np.vstack([np.zeros(N_J), ws]), axis=0)) <= a * DT + 1e-12)
    # the displacement: a t^2 / 2 on the ramp (0.5 s), then 1/(2a) + (t - 1/a)
    ramp = 1.0 / a
    expect = np.where(tt < ramp, 0.5 * a * tt**2, 0.5 * a * ramp**2 + (tt - ramp))
    np.testing.assert_allclose(qs[:, 0], expect, rtol=0, atol=1e-12)
    # a small command is reached within the first tick
    assert ws[0, 2] == pytest.approx(0.05, abs=1e-15)


@pytest.mark.parametrize("tau,a_max", [(0.05, 3.0), (0.0, 3.0), (0.05, math.inf), (0.02, 40.0)])
def test_lag_and_bound_match_a_fine_euler_integration(tau, a_max):
    rng = np.random.default_rng(7)  # any seed: random commands, some above the velocity limits
    commands = rng.normal(0.0, 1.2, (12, N_J))
    q = run_plant(PlantConfig(servo_tau_s=tau, accel_limit=a_max), 0.0, commands)
    ref = euler_reference(tau, a_max, 0.0, commands)
    np.testing.assert_allclose(q, ref, rtol=0, atol=2e-5)  # Euler's own error is O(h) = 1e-5


def test_lag_rate_is_bounded_and_continuous_where_the_lag_takes_over():
    # far from the command the rate is a_max; once within a_max tau the lag's rate (u - w)/tau
    tau, a = 0.1, 2.0
    w_ramp_end = 1.0 - a * tau  # the ramp ends where (u - w)/tau = a
    t_r = w_ramp_end / a
    w1, _ = drive_response(np.array([1.0]), np.array([0.0]), t_r, tau, a)
    assert w1[0] == pytest.approx(w_ramp_end, abs=1e-14)
    h = 0.05
    w2, dq2 = drive_response(np.array([1.0]), np.array([0.0]), t_r + h, tau, a)
    assert w2[0] == pytest.approx(1.0 - a * tau * math.exp(-h / tau), abs=1e-14)
    assert dq2[0] == pytest.approx(0.5 * a * t_r**2 + h - a * tau * tau * (1 - math.exp(-h / tau)), abs=1e-14)


# ---------------------------------------------------------------------------- the delay
@pytest.mark.parametrize("frac", [0.4, 1.5, 2.75])
def test_delay_between_ticks_switches_inside_the_tick(frac):
    rng = np.random.default_rng(3)  # any seed: random commands within the velocity limits
    commands = rng.uniform(-0.9, 0.9, (10, N_J))
    delay = frac * DT
    # ideal drive: over tick k the old command acts for the fraction phi before the switch
    q = run_plant(PlantConfig(), delay, commands)
    n_whole, phi = int(frac), frac - int(frac)
    u_at = [commands[j] if j >= 0 else np.zeros(N_J) for j in range(-n_whole - 1, len(commands))]
    expect, qq = [], np.zeros(N_J)
    for k in range(len(commands)):
        old, new = u_at[k], u_at[k + 1]  # images k - n_whole - 1 and k - n_whole
        qq = qq + old * phi * DT + new * (1 - phi) * DT
        expect.append(qq)
    np.testing.assert_allclose(q, np.array(expect), rtol=0, atol=1e-12)
    # with a lag, against the fine Euler integration of the switched command
    qt = run_plant(PlantConfig(servo_tau_s=0.03), delay, commands)
    np.testing.assert_allclose(qt, euler_reference(0.03, math.inf, delay, commands), rtol=0, atol=2e-5)


def test_switch_time_is_image_time_plus_delay():
    plant = JointPlant(PlantConfig(), LIMITS, 0.05)
    assert plant.command(np.ones(N_J) * 0.5, 1.0) == pytest.approx(1.05)
    st = plant.advance(np.zeros(N_J), 1.0 + DT, DT)  # [1.0333, 1.0667]: the switch at 1.05 is inside
    assert st.switches == 1 and plant.pending == 0
    np.testing.assert_allclose(st.q, 0.5 * (1.0 + 2 * DT - 1.05), rtol=1e-12)


def test_joints_at_exposure_times_inside_a_tick():
    rng = np.random.default_rng(9)  # any seed: random commands within the velocity limits
    commands = rng.uniform(-0.9, 0.9, (6, N_J))
    delay, tau, per_tick = 1.4 * DT, 0.03, 3000
    plant = JointPlant(PlantConfig(servo_tau_s=tau), LIMITS, delay)
    q, t = np.zeros(N_J), 0.0
    # Euler's joints after every fine step of half-ticks: row 2 j + 1 is the end of half-tick j
    halves = euler_reference(tau, math.inf, delay, commands, h=DT / per_tick, period=DT / 2, rows=2 * len(commands))
    for k, u in enumerate(commands):
        plant.command(u, t)
        at = np.array([t, t + 0.5 * DT, t + DT])  # the switch falls at 0.4 of each tick
        st = plant.advance(q, t, DT, at=at)
        assert np.array_equal(st.q_at[0], q) and np.allclose(st.q_at[2], st.q, rtol=0, atol=1e-15)
        np.testing.assert_allclose(st.q_at[1], halves[2 * k], rtol=0, atol=2e-5)  # the middle of tick k
        q, t = st.q, t + DT
    lag = JointPlant(PlantConfig(servo_tau_s=tau), LIMITS, 0.0)
    lag.command(np.full(N_J, 0.5), 0.0)
    st = lag.advance(np.zeros(N_J), 0.0, DT, at=exposure_times(DT, DT / 2, 1))  # mid-exposure: 0.75 DT
    np.testing.assert_allclose(st.q_at[0], 0.5 * (0.75 * DT - tau * (1 - math.exp(-0.75 * DT / tau))), rtol=1e-12)


@pytest.mark.parametrize("ticks", [0, 1, 2, 3])
def test_delay_of_whole_ticks_equals_the_deque_pipeline_bit_for_bit(ticks):
    rng = np.random.default_rng(11)  # any seed: large commands so the clip and the limits act too
    commands = rng.normal([1.0, -1.0, 0.0], 2.0, (150, N_J))  # drifting into the limits of joints 1 and 2
    q = run_plant(PlantConfig(), ticks * DT, commands)
    pipeline = deque(np.zeros(N_J) for _ in range(ticks))
    qq, expect = np.zeros(N_J), []
    v = LIMITS.velocity
    for u in commands:
        pipeline.append(u)
        qq = np.clip(qq + np.clip(pipeline.popleft(), -v, v) * DT, LIMITS.lower, LIMITS.upper)
        expect.append(qq)
    expect = np.array(expect)
    assert np.any(expect[:, 0] == 2.0) and np.any(expect[:, 1] == -2.0)  # the limits were reached
    assert np.array_equal(q, expect)


def test_limits_clamp_report_the_excess_and_stop_the_joint():
    plant = JointPlant(PlantConfig(servo_tau_s=0.02), LIMITS, 0.0, w0=np.array([1.0, 0.0, 0.0]))
    q0 = np.array([1.99, 0.0, -1.995])
    plant.command(np.array([1.0, 0.1, -2.0]), 0.0)
    st = plant.advance(q0, 0.0, DT)
    _, dq = drive_response(np.array([1.0, 0.1, -2.0]), np.array([1.0, 0.0, 0.0]), DT, 0.02, math.inf)
    free = q0 + dq
    assert st.excess_rad == pytest.approx(max(free[0] - 2.0, -2.0 - free[2]), abs=1e-15)
    assert st.q[0] == 2.0 and st.q[2] == -2.0 and st.q[1] == pytest.approx(free[1])
    assert st.w[0] == 0.0 and st.w[2] == 0.0 and st.w[1] != 0.0  # stopped at the limit
    assert st.speed_frac == pytest.approx(1.0)  # joint 3 at its velocity limit 2 rad/s


def test_bad_commands_hold_the_joints_and_are_flagged():
    plant = JointPlant(PlantConfig(), LIMITS, 0.0)
    q0 = np.array([0.1, 0.2, 0.3])
    for bad in (np.array([np.nan, 0.0, 0.0]), np.array([np.inf, 0.0, 0.0]), np.zeros(2)):
        plant.command(bad, 0.0)
        st = plant.advance(q0, 0.0, DT)
        assert not st.finite and np.array_equal(st.q, q0)
    plant.command(np.array([3.0, 0.0, 0.0]), DT)
    st = plant.advance(q0, DT, DT)
    assert st.finite and st.speed_frac == pytest.approx(3.0) and st.q[0] == pytest.approx(0.1 + 1.0 * DT)


def test_a_lost_frame_holds_the_last_command_and_a_shorter_delay_supersedes():
    plant = JointPlant(PlantConfig(), LIMITS, DT)
    q = np.zeros(N_J)
    plant.command(np.full(N_J, 0.5), 0.0)
    q = plant.advance(q, 0.0, DT).q  # the command is not in force yet
    assert np.array_equal(q, np.zeros(N_J))
    q = plant.advance(q, DT, DT).q  # no new command (a lost image): it is in force
    q = plant.advance(q, 2 * DT, DT).q  # and stays in force
    np.testing.assert_allclose(q, 2 * 0.5 * DT)
    plant.command(np.full(N_J, 0.2), 3 * DT)  # due at 4 DT
    plant.retune(PlantConfig(), 0.0)
    plant.command(np.full(N_J, -0.2), 3 * DT)  # due at 3 DT: supersedes the queued one
    assert plant.pending == 1
    q1 = plant.advance(q, 3 * DT, DT).q
    np.testing.assert_allclose(q1 - q, -0.2 * DT)
    with pytest.raises(ConfigError, match="delay"):
        plant.retune(PlantConfig(), -0.01)
    assert plant.delay_s == 0.0  # unchanged by the refused value
    with pytest.raises(ConfigError, match="initial joint velocities"):
        JointPlant(PlantConfig(), LIMITS, 0.0, w0=np.zeros(2))


def test_the_ideal_plant_reproduces_the_world():
    from avs_viz.config import WorldConfig
    from avs_viz.world.world import World

    rng = np.random.default_rng(5)  # any seed: commands of up to 3x the velocity limits
    w_old = World(WorldConfig(vision="geometric"), np.random.default_rng(0))
    limits = w_old.joint_limits()
    plant = JointPlant(PLANT_PRESETS["ideal"], limits, PLANT_PRESETS["ideal"].delay(w_old.dt, 1))
    pipeline = deque([np.zeros(w_old.n_joints)])
    q, t = w_old.q.copy(), 0.0
    for _ in range(90):
        u = rng.normal(0.0, 1.0, w_old.n_joints) * limits.velocity
        plant.command(u, t)
        st = plant.advance(q, t, w_old.dt)
        q, t = st.q, t + w_old.dt
        pipeline.append(u)
        w_old.step(pipeline.popleft())
        assert np.array_equal(q, w_old.q)
        assert st.speed_frac == w_old.last_step.speed_frac
        if w_old.last_step.speed_frac <= 1.0:  # the world measures the excess before its speed clip
            assert st.excess_rad == pytest.approx(w_old.last_step.excess_rad, abs=1e-15)


# ---------------------------------------------------------------------------- frame drops
def test_frame_drops_at_rate_p_seeded_and_nested():
    n, p = 20000, 0.1
    drops = np.array([frame_dropped(r, p) for r in [np.random.default_rng(42)] for _ in range(n)])
    k = int(drops.sum())
    assert abs(k - n * p) <= 5.0 * math.sqrt(n * p * (1 - p))  # 5 sigma: fails with probability < 1e-6
    again = np.array([frame_dropped(r, p) for r in [np.random.default_rng(42)] for _ in range(n)])
    assert np.array_equal(drops, again)  # a pure function of the generator
    more = np.array([frame_dropped(r, 0.3) for r in [np.random.default_rng(42)] for _ in range(n)])
    assert np.all(more[drops]) and more.sum() > k  # the drops at 0.1 are among those at 0.3
    none = [frame_dropped(r, 0.0) for r in [np.random.default_rng(42)] for _ in range(1000)]
    assert not any(none)


def test_exposure_samples_span_the_exposure():
    ts = exposure_times(2.0, 0.02, 4)
    np.testing.assert_allclose(ts, [1.9825, 1.9875, 1.9925, 1.9975])
    assert ts.mean() == pytest.approx(2.0 - 0.01)
    assert np.array_equal(exposure_times(2.0, 0.0, 4), [2.0])


# ---------------------------------------------------------------------------- the line
def old_line(distance: float, A: float) -> float:
    """Today's line written out: 0 -> A -> 0 -> -A -> 0 over 4 A of arc length."""
    s = distance % (4 * A)
    return s if s <= A else (2 * A - s if s <= 3 * A else s - 4 * A)


@pytest.mark.parametrize("speed", [0.15, 0.75, 1.2])
def test_instant_line_equals_the_old_line(speed):
    from avs_viz.world.world import make_path

    old = make_path(
        "line", 0.3, LATERAL, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), np.random.default_rng(0)
    )
    path = LinePath(0.3, LATERAL, speed)
    ts = np.arange(0, 600) * DT
    new = path.offset_at(ts)
    np.testing.assert_allclose(new, np.array([old.offset(speed * t) for t in ts]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(new @ LATERAL, [old_line(speed * t, 0.3) for t in ts], rtol=0, atol=1e-12)
    assert path.offset_at(1.0).shape == (3,)


@pytest.mark.parametrize("speed,accel", [(1.2, 5.0), (0.15, 0.5), (1.2, 2.4)])
def test_finite_acceleration_line_is_trapezoidal(speed, accel):
    A = 0.3
    path = LinePath(A, LATERAL, speed, accel)
    P = 2 * (2 * A / speed + speed / accel)
    assert path.period == pytest.approx(P)
    h = 1e-4
    t = np.arange(0.0, 2 * P, h)
    y, v = path.coordinate(t), path.velocity(t)
    # position continuous, never past the ends, which are reached at rest
    assert np.max(np.abs(np.diff(y))) <= speed * h * (1 + 1e-9)
    assert y.max() == pytest.approx(A, abs=1e-6) and y.min() == pytest.approx(-A, abs=1e-6)
    assert np.max(np.abs(v[np.abs(y) > A - 1e-9])) < 1e-4
    # the velocity is the derivative of the position (central differences)
    np.testing.assert_allclose((y[2:] - y[:-2]) / (2 * h), v[1:-1], rtol=0, atol=accel * h)
    # trapezoidal: |v| is the cruise speed or changes at exactly a
    dv = np.diff(v) / h
    ramp = np.abs(v[1:]) < speed - 1e-9
    assert np.allclose(np.abs(dv[ramp & (np.abs(dv) > 1e-6)]), accel, rtol=1e-6)
    assert np.all(np.abs(dv[~ramp & (np.abs(v[:-1]) >= speed - 1e-9)]) < 1e-6)
    # decelerating from +v to rest takes v / a; the whole reversal to -v takes 2 v / a
    t_stop = path.t0 + 0.5 * path.half_period  # at +A
    assert float(path.velocity(t_stop - speed / accel)) == pytest.approx(speed, rel=1e-9)
    assert float(path.velocity(t_stop)) == pytest.approx(0.0, abs=1e-9)
    assert float(path.velocity(t_stop + speed / accel)) == pytest.approx(-speed, rel=1e-9)
    cruising = np.abs(np.abs(v) - speed) < 1e-9
    assert cruising.mean() == pytest.approx((2 * A / speed - speed / accel) / (P / 2), abs=2e-3)
    # the start as the old line: the centre, at cruise speed towards +A
    assert float(path.coordinate(0.0)) == 0.0 and float(path.velocity(0.0)) == speed


def test_line_too_slow_to_reach_cruise_speed_is_an_error():
    with pytest.raises(ConfigError, match=r"v\^2/\(2a\) = 0\.360 m.*at least 2\.400 m/s\^2"):
        LinePath(0.3, LATERAL, 1.2, 2.0)
    LinePath(0.3, LATERAL, 1.2, 2.4)  # exactly enough: a triangular profile
    for a in (0.0, -1.0, float("nan")):
        with pytest.raises(ConfigError, match="acceleration"):
            LinePath(0.3, LATERAL, 1.2, a)


@pytest.mark.parametrize("t", [0.1, 0.29, 0.55, 0.9, 1.37])
def test_retimed_line_keeps_position_and_direction(t):
    path = LinePath(0.3, LATERAL, 1.2, 5.0)
    for speed in (0.6, 0.15, 0.9):
        new = path.retimed(speed, t)
        assert float(new.coordinate(t)) == pytest.approx(float(path.coordinate(t)), abs=1e-12)
        vo, vn = float(path.velocity(t)), float(new.velocity(t))
        assert vo * vn > 0 or (vo == 0.0 and vn == 0.0) or abs(vo) < 1e-9
    held = path.retimed(0.0, t)
    np.testing.assert_allclose(held.offset_at(np.array([t, t + 5.0])), [path.offset_at(t)] * 2, atol=1e-15)
    with pytest.raises(ConfigError, match="too low"):
        path.retimed(2.0, t)


# ---------------------------------------------------------------------------- lens
@pytest.mark.parametrize("k1", [-0.2, -0.05, 0.1])
def test_distortion_matches_opencv_project_points(k1):
    rng = np.random.default_rng(2)  # any seed: points across the field of view
    f, c = 324.0, np.array([320.0, 240.0])
    K = np.array([[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]])
    P = np.column_stack([rng.uniform(-1.0, 1.0, 200), rng.uniform(-0.7, 0.7, 200), rng.uniform(1.0, 3.0, 200)])
    P[:, :2] *= P[:, 2:] * 0.9  # within r ~ 1.2 of the axis, as the image corner
    uv_cv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, np.array([k1, 0.0, 0.0, 0.0]))
    uv_pin = f * P[:, :2] / P[:, 2:] + c
    np.testing.assert_allclose(distort_px(uv_pin, f, c, k1), uv_cv[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(distort(P[:, :2] / P[:, 2:], k1), (uv_cv[:, 0] - c) / f, rtol=0, atol=1e-12)
    np.testing.assert_allclose(undistort_px(uv_cv[:, 0], f, c, k1), uv_pin, rtol=0, atol=1e-9)


def test_undistort_solves_the_radial_cubic():
    k1 = -0.15
    rng = np.random.default_rng(4)  # any seed
    x_d = rng.uniform(-0.65, 0.65, (50, 2))  # within the fold's image, r_d < 0.994
    x = undistort(x_d, k1)
    for xd, xu in zip(x_d, x):
        roots = np.roots([k1, 0.0, 1.0, -np.hypot(*xd)])  # k1 r^3 + r - r_d = 0
        r = min(z.real for z in roots if abs(z.imag) < 1e-9 and z.real >= 0)  # the lens's branch
        assert np.hypot(*xu) == pytest.approx(r, abs=1e-12)
        assert xu[0] * xd[1] == pytest.approx(xu[1] * xd[0], abs=1e-15)  # radial: same direction
    np.testing.assert_allclose(distort(x, k1), x_d, rtol=0, atol=1e-14)
    assert np.array_equal(undistort(x_d, 0.0), x_d) and np.array_equal(distort_px(x_d, 324.0, np.zeros(2), 0.0), x_d)
    beyond = np.array([[(2 / 3) * fold_radius(k1) + 0.01, 0.0]])
    assert np.isnan(undistort(beyond, k1)).all()


def test_a_folding_lens_is_refused():
    r_corner = math.hypot(320.0, 240.0) / 324.0
    check_distortion(-0.2, r_corner)
    check_distortion(0.3, r_corner)
    with pytest.raises(ConfigError, match="folds the image back"):
        check_distortion(-0.3, r_corner)


# ---------------------------------------------------------------------------- settings
@pytest.mark.parametrize(
    "field,value,match",
    [
        ("servo_tau_s", -0.01, r"servo_tau_s must be in \[0, 1\] s, got -0.01"),
        ("servo_tau_s", float("nan"), r"servo_tau_s must be a number \(\[0, 1\] s\), got nan"),
        ("servo_tau_s", True, "servo_tau_s must be a number"),
        ("accel_limit", 0.0, r"accel_limit must be in \(0, inf\] rad/s\^2, got 0"),
        ("delay_s", 2.0, r"delay_s must be in \[0, 1\] s, got 2"),
        ("delay_s", float("inf"), "delay_s must be a finite number"),
        ("exposure_s", 0.5, r"exposure_s must be in \[0, 0.1\] s"),
        ("distortion_k1", 1.0, r"distortion_k1 must be in \[-0.5, 0.5\], got 1"),
        ("target_accel", -1.0, "target_accel must be in"),
        ("frame_drop", 1.0, r"frame_drop must be in \[0, 1\), got 1"),
        ("frame_drop", "0.1", "frame_drop must be a number"),
    ],
)
def test_bad_plant_settings_are_clear_errors(field, value, match):
    with pytest.raises(ConfigError, match=match):
        PlantConfig(**{field: value})
    with pytest.raises(ConfigError, match="unknown plant setting"):
        PlantConfig().with_(servo_lag=0.1)


def test_presets():
    ideal = PLANT_PRESETS["ideal"]
    assert ideal == PlantConfig() and ideal.ideal_drive and ideal.delay(DT, 2) == 2 * DT
    paper = PLANT_PRESETS["paper"]
    assert not paper.ideal_drive and paper.delay(DT, 1) == paper.delay_s
    assert 1.0 < paper.delay_s / DT < 2.0  # the delay falls between ticks
    for mm_s in (150, 300, 600, 750, 900, 1200):  # every Table 1 speed reaches cruise on the +-0.3 m line
        LinePath(0.3, LATERAL, mm_s / 1000.0, paper.target_accel)
    check_distortion(paper.distortion_k1, math.hypot(320.0, 240.0) / 324.0)
    assert paper.with_(frame_drop=0.05).frame_drop == 0.05
