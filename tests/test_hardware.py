"""The plant of real hardware wired into the world, each effect against ground truth computed here.

A servo lag's step response in the world's joints, a delay that switches inside a tick, the
rendered blur of a moving marker against its image speed x exposure, the distorted projection
against ``cv2.projectPoints``, frame drops that reach neither the tracker nor the controller, the
ideal preset against the old world's integration written out here, the CLI's validation and a live
change of each Hardware setting. Seeds: every run and scene is seeded; the assertions are about
the plant's arithmetic and hold for any seed (the frame-drop test needs at least one drop: seed 0 at
p = 0.3 over ~100 ticks gives dozens, and the test asserts that there was one).
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from avs_viz.config import PLANT_PRESETS, RunConfig, WorldConfig, plant_preset
from avs_viz.errors import ConfigError
from avs_viz.sim import Simulation
from avs_viz.viz.widgets import LIVE_SETTINGS
from avs_viz.world.camera import PinholeCamera
from avs_viz.world.markers import Marker
from avs_viz.world.plant import exposure_times
from avs_viz.world.render import SceneRenderer
from avs_viz.world.world import World

ROOT = Path(__file__).resolve().parents[1]
DT = 1.0 / 30.0


def _world(**kw) -> World:
    return World(WorldConfig(vision="geometric", **kw), np.random.default_rng(0), dt=DT)


def _geo(**kw) -> RunConfig:
    return RunConfig(duration=2.0, settle_s=0.5).with_(vision="geometric", **kw)


# ---------------------------------------------------------------------------- drive
def test_servo_lag_shows_its_time_constant_in_the_joints_step_response():
    tau = 0.05
    w = _world(servo_tau_s=tau)
    u = 0.02 * w.arm.velocity_limit  # small: no joint reaches a limit
    q0 = w.q.copy()
    w.plant.command(u, w.t - w.plant.delay_s)  # a step taking effect now
    for k in range(1, 16):
        w.step()
        t = k * DT
        # first-order lag: w(t) = u (1 - e^{-t/tau}), q(t) - q0 = u (t - tau (1 - e^{-t/tau}))
        np.testing.assert_allclose(w.q - q0, u * (t - tau * (1.0 - math.exp(-t / tau))), rtol=0, atol=1e-12)
        np.testing.assert_allclose(w.plant.w, u * (1.0 - math.exp(-t / tau)), rtol=0, atol=1e-12)
    # 63.2 % of the command after one time constant (interpolated between the ticks' velocities)
    w2 = _world(servo_tau_s=3 * DT)
    w2.plant.command(u, w2.t - w2.plant.delay_s)
    for _ in range(3):
        w2.step()
    np.testing.assert_allclose(w2.plant.w / u, 1.0 - math.exp(-1.0), rtol=1e-12)


def test_a_delay_of_a_fraction_of_a_tick_switches_inside_the_tick():
    w = _world(plant_delay_s=1.5 * DT)
    u = 0.02 * w.arm.velocity_limit
    q0 = w.q.copy()
    w.plant.command(u, w.t)  # computed from the image taken now: in force 1.5 ticks later
    w.step()
    np.testing.assert_array_equal(w.q, q0)  # not yet
    w.step()
    np.testing.assert_allclose(w.q - q0, u * 0.5 * DT, rtol=1e-12, atol=0)  # the second half of tick 2
    w.step()
    np.testing.assert_allclose(w.q - q0, u * 1.5 * DT, rtol=1e-12, atol=0)


def test_the_ideal_plant_is_the_old_world_integration():
    """The old world, written out: ``q += clip(u, -v, v) dt`` clamped to the limits, the fault
    report measured on the raw command. Commands above the velocity limits and into the limits."""
    w = _world()
    rng = np.random.default_rng(3)
    v, lo, hi = w.arm.velocity_limit, w.arm.lower, w.arm.upper
    q = w.q.copy()
    for k in range(60):
        u = rng.normal(0.0, 1.5, w.n_joints) * v  # often above the limits
        if k % 7 == 0:
            u = 40.0 * v  # straight into the joint limits
        q_cmd = q + u * DT
        excess = max(0.0, float(np.maximum(q_cmd - hi, lo - q_cmd).max()))
        q = np.clip(q + np.clip(u, -v, v) * DT, lo, hi)
        w.step(u)
        np.testing.assert_array_equal(w.q, q)
        assert w.last_step.excess_rad == excess
        assert w.last_step.speed_frac == float((np.abs(u) / v).max())
    assert PLANT_PRESETS["ideal"] == WorldConfig().plant_config


def test_the_ideal_preset_runs_as_the_default_world():
    a = Simulation(_geo(speed_mm_s=600.0), camera_thread=False)
    b = Simulation(_geo(speed_mm_s=600.0, **plant_preset("ideal")), camera_thread=False)
    ra, rb = a.run(), b.run()
    np.testing.assert_array_equal(np.array([r.u for r in a.records]), np.array([r.u for r in b.records]))
    assert ra.mean_error_px == rb.mean_error_px and rb.frames_dropped == 0


def test_the_line_reverses_at_the_target_acceleration():
    """The world's target on a trapezoidal profile written here: from the centre at cruise speed
    ``v`` towards ``+A``, it brakes at ``a`` over ``v^2 / (2a)`` before the end."""
    v, a, A = 1.2, 5.0, 0.3
    w = _world(speed_mm_s=1000 * v, target_accel=a)
    w.target_moving = True
    d_a, t_a = v * v / (2 * a), v / a
    t_cruise = (A - d_a) / v  # [s] from the centre to the start of braking
    for _ in range(30):
        w.step(np.zeros(w.n_joints))
        t = w.t_track
        if t <= t_cruise:
            y = v * t
        elif t <= t_cruise + 2 * t_a:  # braking to rest at +A, then back
            s = t - t_cruise
            y = A - d_a + v * s - 0.5 * a * s**2
        else:
            continue
        np.testing.assert_allclose(w.target_position() - w.target_start, y * w.lateral, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------- lens
def test_the_distorted_projection_equals_cv2_project_points():
    k1 = -0.05
    w = _world(distortion_k1=k1)
    p = w.project()
    pts = np.vstack([w.landmarks, w.calibration])
    K = w.camera.K
    for T_wc, uv in zip(
        w.camera_poses(),
        (np.vstack([p.landmarks_left, p.calibration_left]), np.vstack([p.landmarks_right, p.calibration_right])),
    ):
        R_cw = T_wc[:3, :3].T
        rvec, _ = cv2.Rodrigues(R_cw)
        ref, _ = cv2.projectPoints(pts, rvec, -R_cw @ T_wc[:3, 3], K, np.array([k1, 0.0, 0.0, 0.0]))
        np.testing.assert_allclose(uv, ref[:, 0], rtol=0, atol=1e-9)
    # and it is not the pinhole's: the marks move by k1 r^3 f, a pixel or more
    pin = _world().project()
    assert np.abs(p.landmarks_left - pin.landmarks_left).max() > 1.0
    # the calibration sees the distorted marks too (geometric vision, no noise)
    sim = Simulation(_geo(distortion_k1=k1, noise_px=0.0), camera_thread=False)
    left, _ = sim.world.vision.calibration_points()
    pw = sim.world.truth.project()
    np.testing.assert_allclose(
        left,
        np.vstack([pw.landmarks_left, pw.calibration_left])[
            np.concatenate([pw.landmarks_visible, pw.calibration_visible])
        ],
        atol=1e-12,
    )


def test_rendered_images_are_remapped_through_the_lens():
    """A rendered point at the pinhole pixel appears where ``cv2.projectPoints`` puts it."""
    cam = PinholeCamera()
    r = SceneRenderer(cam, None, image_noise_gray=0.0, gray=True)
    k1 = -0.1
    m = Marker(np.array([0.35, 0.25, 1.0]), np.array([0.0, 0.0, -1.0]), 0.06, "target")
    view = r.views([np.eye(4)], [m])[0]
    sharp, bent = r.draw(view), r.exposed([view], k1)

    def centroid(img):
        d = np.abs(img.astype(float) - r.plain_color[0])
        ys, xs = np.nonzero(d > 0)
        wts = d[ys, xs]
        return np.array([xs @ wts, ys @ wts]) / wts.sum()

    ref, _ = cv2.projectPoints(m.center[None], np.zeros(3), np.zeros(3), cam.K, np.array([k1, 0.0, 0.0, 0.0]))
    pin = cam.K[:2, :2] @ (m.center[:2] / m.center[2]) + cam.K[:2, 2]
    np.testing.assert_allclose(centroid(sharp), pin, atol=0.5)
    np.testing.assert_allclose(centroid(bent), ref[0, 0], atol=0.5)  # moved by ~8 px towards the centre


def test_exposed_windows_equal_the_whole_image_inside_them():
    """Render vision draws only the trackers' windows (through the lens: the pinhole rectangles
    the lens maps onto them); inside the windows the image is the whole image's."""
    sim = Simulation(
        RunConfig(duration=2.0, settle_s=0.5).with_(
            vision="render", distortion_k1=-0.08, exposure_s=0.02, speed_mm_s=900.0
        ),
        camera_thread=False,
    )
    sim.explore()
    for _ in range(5):
        sim.tick()
    v, r = sim.world.vision, sim.world.vision.renderer
    markers, _ = v._scene()
    left, _ = v._exposure_views(markers)
    wins = v.left.windows(sim.world.image_size)
    part, whole = r.exposed(left, -0.08, 0, wins), r.exposed(left, -0.08, 0)
    for x0, y0, x1, y1 in wins:
        x0, y0 = max(x0, 0), max(y0, 0)
        d = np.abs(part[y0:y1, x0:x1].astype(int) - whole[y0:y1, x0:x1].astype(int))
        assert d.max() <= 1 and (d > 0).mean() < 1e-3


# ---------------------------------------------------------------------------- exposure
def test_the_rendered_blur_has_the_length_of_image_speed_times_exposure():
    cam = PinholeCamera()
    r = SceneRenderer(cam, None, image_noise_gray=0.0, gray=True)
    Z, V, e = 1.0, 2.0, 0.02  # [m], [m/s] lateral, [s]
    v_px = cam.f * V / Z  # the marker's image speed, written here: u = f X / Z + c_x
    K = World.EXPOSURE_SUBFRAMES
    t = 0.1
    m0 = Marker(np.array([0.0, 0.0, Z]), np.array([0.0, 0.0, -1.0]), 0.08, "target")

    def view_at(tk):
        return r.views([np.eye(4)], [m0.moved_to(np.array([V * tk - V * t, 0.0, Z]))])[0]

    def extent(img):
        cols = np.nonzero((img != r.plain_color[0]).any(axis=0))[0]
        return cols[-1] - cols[0] + 1

    times = exposure_times(t, e, K)
    blurred = r.exposed([view_at(tk) for tk in times])
    sharp = r.draw(view_at(t))
    # the smear: K sub-frames at the midpoints of K equal parts span (K - 1)/K of v e;
    # each stands for 1/K of the exposure, so the blur's length is v e
    smear = extent(blurred) - extent(sharp)
    assert abs(smear - v_px * e * (K - 1) / K) <= 1.0, (smear, v_px * e)
    # the blurred marker's centre is the sharp one at the exposure's midpoint
    rows = blurred.astype(float) - r.plain_color[0]
    mid = r.draw(view_at(t - e / 2)).astype(float) - r.plain_color[0]
    cx = (np.abs(rows).sum(axis=0) @ np.arange(cam.width)) / np.abs(rows).sum()
    cm = (np.abs(mid).sum(axis=0) @ np.arange(cam.width)) / np.abs(mid).sum()
    assert abs(cx - cm) < 0.5


def test_geometric_vision_sees_the_exposure_midpoint():
    sim = Simulation(_geo(speed_mm_s=900.0, noise_px=0.0, exposure_s=0.02), camera_thread=False)
    sim.explore()
    for _ in range(10):
        sim.tick()
    w = sim.world.truth
    obs = sim.observe()
    # the target half an exposure ago, with the joints there (from the plant), projected here
    q_mid = w.exposure_state(1)[0][0]
    p_mid = w.target_back(0.01)
    np.testing.assert_allclose(obs.x_o, w.true_feature(q_mid, p_mid), atol=1e-9)
    assert np.abs(obs.x_o - w.true_feature()).max() > 0.05  # and not the scene now (the arm follows: a small lag)


# ---------------------------------------------------------------------------- frame drops
def test_frame_drops_reach_neither_the_tracker_nor_the_controller():
    sim = Simulation(_geo(frame_drop=0.3), camera_thread=False)
    calls = {"measure": 0, "step": 0}
    measure, step = sim.world.vision.measure, sim.controller.step

    def counting_measure():
        calls["measure"] += 1
        return measure()

    def counting_step(obs):
        calls["step"] += 1
        return step(obs)

    sim.world.vision.measure, sim.controller.step = counting_measure, counting_step
    held, after_drop = [], False
    for _ in range(100):
        rec = sim.tick()
        if after_drop:  # no command came from the lost pair: with a 1-tick delay nothing switches now
            held.append(sim.world.truth.last_plant_step.switches == 0)
        after_drop = rec.dropped
    dropped = sum(r.dropped for r in sim.records)
    assert dropped > 0
    assert calls["measure"] == calls["step"] == 100 - dropped
    assert all(held)
    assert all(np.isnan(r.u).all() for r in sim.records if r.dropped)
    # the other random streams are untouched: the same seed without drops draws the same scene
    assert np.array_equal(sim.world.truth.landmarks, Simulation(_geo(), camera_thread=False).world.truth.landmarks)


# ---------------------------------------------------------------------------- live settings
HARDWARE = [s for s in LIVE_SETTINGS if s.folder == "Hardware"]
GOOD = {
    "servo_tau_s": 0.03,
    "accel_limit": 5.0,
    "plant_delay_s": 0.05,
    "exposure_s": 0.01,
    "distortion_k1": -0.04,
    "target_accel": 4.0,
    "frame_drop": 0.1,
    "plant": "paper",
}
BAD = {
    "servo_tau_s": -0.01,
    "accel_limit": 0.0,
    "plant_delay_s": 2.0,
    "exposure_s": 0.5,
    "distortion_k1": -0.4,
    "target_accel": 0.5,
    "frame_drop": 1.0,
    "plant": "lab",
}


def test_the_hardware_folder_holds_every_plant_setting():
    assert {s.name for s in HARDWARE} == set(GOOD)
    assert next(s for s in HARDWARE if s.name == "plant").choices == tuple(PLANT_PRESETS)


@pytest.mark.parametrize("name", sorted(GOOD))
def test_a_live_change_of_each_hardware_setting(name):
    sim = Simulation(_geo(speed_mm_s=600.0), camera_thread=False)
    sim.explore()
    for _ in range(5):
        sim.tick()
    before, q = sim.run_config, sim.world.truth.q.copy()
    with pytest.raises(ConfigError):
        sim.apply(**{name: BAD[name]})  # 0.5 m/s^2 cannot reach 600 mm/s on +-0.3 m
    assert sim.run_config == before and sim.world.config == before.world
    sim.apply(**{name: GOOD[name]})
    w = sim.world.truth
    if name == "plant":
        for k, v in plant_preset("paper").items():
            assert getattr(w.config, k) == v
        assert w.plant.config == PLANT_PRESETS["paper"] and w.plant.delay_s == 0.05
    else:
        assert getattr(w.config, name) == GOOD[name]
        pc = w.plant.config
        assert (w.plant.delay_s if name == "plant_delay_s" else getattr(pc, name)) == GOOD[name]
    p0 = w.target_position()
    for _ in range(10):
        sim.tick()
    assert np.isfinite(w.q).all() and not np.array_equal(w.q, q)
    if name == "target_accel":  # the line, retimed where the target was, now at 4 m/s^2
        assert type(w.path).__name__ == "LinePath" and w.path.accel == 4.0
        assert np.linalg.norm(w.target_position() - p0) < 10 * DT * 0.6 + 1e-9


# ---------------------------------------------------------------------------- CLI
def _app(*args, timeout=120):
    return subprocess.run(
        [sys.executable, str(ROOT / "app.py"), *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


@pytest.mark.parametrize(
    "args, words",
    [
        (["--servo-lag", "-10"], "servo_lag (world.servo_tau_s) must be in [0, 1000] ms, got -10"),
        (["--accel-limit", "0"], "accel_limit (world.accel_limit) must be in (0, inf] rad/s^2, got 0"),
        (["--plant-delay", "2000"], "plant_delay (world.plant_delay_s) must be in [0, 1000] ms, got 2000"),
        (["--exposure", "500"], "exposure"),
        (["--distortion", "-0.3"], "folds the image"),
        (["--speed", "1200", "--target-accel", "1"], "use at least 2.400"),
        (["--frame-drop", "1"], "frame_drop (world.frame_drop) must be in [0, 1), got 1"),
        (["--plant", "lab"], "invalid choice"),
        (["--servo-lag", "x"], "not a number"),
    ],
)
def test_hardware_flags_validate(args, words):
    p = _app("--headless", "--vision", "geometric", "--duration", "2", *args)
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert words in p.stderr and "Traceback" not in p.stderr
    assert len([ln for ln in p.stderr.splitlines() if ln.startswith("app.py: error")]) == 1


def test_the_paper_preset_with_an_override_reaches_the_json(tmp_path):
    out = tmp_path / "run.json"
    p = _app(
        "--headless",
        "--vision",
        "geometric",
        "--duration",
        "2",
        "--plant",
        "paper",
        "--servo-lag",
        "30",
        "--json",
        str(out),
    )
    assert p.returncode == 0, p.stderr
    d = json.loads(out.read_text())
    assert d["plant"] == "paper" and d["servo_lag_ms"] == pytest.approx(30.0) and d["accel_limit"] == 7.5
    assert d["plant_delay_ms"] == pytest.approx(50.0) and d["exposure_ms"] == pytest.approx(1000 / 60)
    assert d["distortion_k1"] == -0.05 and d["target_accel"] == 5.0 and d["frame_drop"] == 0.0
    assert d["frames_dropped"] == 0
    p = _app("--headless", "--vision", "geometric", "--duration", "2", "--latency", "2", "--json", str(out))
    d = json.loads(out.read_text())
    assert d["plant"] == "ideal" and d["accel_limit"] is None and d["target_accel"] is None  # inf: none
    assert d["plant_delay_ms"] == pytest.approx(2000 / 30)  # the told latency, the ideal world's truth
