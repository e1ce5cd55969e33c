"""The MuJoCo world against the kinematic one: same scene, same poses, marks where projected.

Truth first: MuJoCo's flange and camera poses equal Pinocchio's for the same joints; MuJoCo's
projections and image Jacobian equal the kinematic world's (the same intrinsics) and finite
differences of MuJoCo's own kinematics; a mark MuJoCo renders is found where MuJoCo's camera
projects it (which catches a vertical flip and a half-pixel shift). Then the plant: the delay
queue's timing and a still arm under a held zero command. Timing is in
``bench/mujoco_bench.py``, never asserted here.
"""

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _util import skip_without_offscreen_gl

import avs_viz.world.mujoco  # noqa: F401  (picks the offscreen GL backend before MuJoCo is imported)

pytest.importorskip("mujoco")
skip_without_offscreen_gl()

from avs_viz.config import WorldConfig  # noqa: E402
from avs_viz.tracker import TrackerConfig  # noqa: E402
from avs_viz.world.mujoco.render import StereoRenderer  # noqa: E402
from avs_viz.world.mujoco.world import MujocoWorld  # noqa: E402
from avs_viz.world.render import SceneRenderer  # noqa: E402
from avs_viz.world.world import World  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def pair(arm="panda", seed=0, **cfg):
    """The kinematic world and the MuJoCo world of one configuration and seed."""
    c = WorldConfig(arm=arm, **cfg)
    return World(c, np.random.default_rng(seed)), MujocoWorld(c, np.random.default_rng(seed))


@pytest.fixture(scope="module")
def panda():
    return pair("panda")


def postures(world, count, seed):
    lim = world.joint_limits()
    rng = np.random.default_rng(seed)
    margin = 0.05 * (lim.upper - lim.lower)
    return [rng.uniform(lim.lower + margin, lim.upper - margin) for _ in range(count)]


def rotation_error(Ra, Rb) -> float:
    """The angle [rad] of ``Ra^T Rb``."""
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


@pytest.mark.parametrize("arm", ["panda", "ur5"])
def test_flange_and_camera_poses_equal_pinocchio(arm):
    w, mw = pair(arm)
    assert np.array_equal(mw.joint_limits().lower, w.joint_limits().lower)
    assert np.array_equal(mw.joint_limits().upper, w.joint_limits().upper)
    for q in postures(w, 6, seed=1) + [w.q0]:
        T_pin, T_mj = w.arm.fk(q), mw.flange_pose(q)
        assert np.abs(T_pin[:3, 3] - T_mj[:3, 3]).max() < 1e-6
        assert rotation_error(T_pin[:3, :3], T_mj[:3, :3]) < 1e-6
        for Tp, Tm in zip(w._pose(q)[1], mw._pose(q)[1]):
            assert np.abs(Tp[:3, 3] - Tm[:3, 3]).max() < 1e-6
            assert rotation_error(Tp[:3, :3], Tm[:3, :3]) < 1e-6


def test_the_same_seed_gives_the_same_scene(panda):
    w, mw = panda
    assert np.array_equal(mw.q0, w.q0) and np.array_equal(mw.q, w.q0)
    assert np.array_equal(mw.landmarks, w.landmarks) and np.array_equal(mw.calibration, w.calibration)
    s = mw.scene
    assert np.allclose(mw.data.mocap_pos[s.landmark_mocap], w.landmarks, atol=0, rtol=0)
    assert np.array_equal(mw.data.mocap_pos[s.target_mocap], w.target_position())
    # MuJoCo's cameras have the project's intrinsics: a point projects to the same pixel in both worlds
    assert (mw.camera.f, mw.camera._fcc[1], mw.camera._fcc[2]) == pytest.approx((324.0, 320.0, 240.0), abs=1e-9)
    for q in postures(w, 3, seed=2):
        pts = np.vstack([w.landmarks, w.calibration])
        assert np.abs(mw.true_features(pts, q) - w.true_features(pts, q)).max() < 1e-6


def test_the_target_moves_along_the_kinematic_worlds_path():
    w, mw = pair(path="circle", speed_mm_s=600.0, seed=4)
    w.target_moving = mw.target_moving = True
    for _ in range(20):
        w.step(np.zeros(7))
        mw.step(np.zeros(7))
        assert np.array_equal(mw.target_position(), w.target_position())
        assert np.array_equal(mw.data.mocap_pos[mw.scene.target_mocap], w.target_position())


def fd_jacobian(mw, h=1e-6):
    q, p = mw.q.copy(), mw.target_position()
    return np.column_stack(
        [(mw.true_feature(q + h * e, p) - mw.true_feature(q - h * e, p)) / (2 * h) for e in np.eye(mw.n_joints)]
    )


def test_true_jacobian_is_the_derivative_of_mujocos_projection(panda):
    w, mw = panda
    J = mw.true_jacobian()
    assert np.abs(J - fd_jacobian(mw)).max() < 1e-5 * np.abs(J).max()
    assert np.abs(J - w.true_jacobian()).max() < 1e-6 * np.abs(J).max()


def test_true_jacobian_after_the_arm_moved():
    """After physics steps, the Jacobian is the one of the joints now (``mj_jac`` reads the joint
    axes ``mj_comPos`` computes; left stale, the step's start gave 1.3e-3 relative error)."""
    w, mw = pair()
    for _ in range(5):
        mw.step(np.full(7, 0.5))
        w.step(np.full(7, 0.5))
    J = mw.true_jacobian()
    assert np.abs(J - fd_jacobian(mw)).max() < 1e-5 * np.abs(J).max()
    w.q = mw.q.copy()
    assert np.abs(J - w.true_jacobian()).max() < 1e-6 * np.abs(J).max()


@pytest.mark.parametrize("principal", ["project", "centre"])
def test_a_rendered_mark_is_tracked_at_its_projection(principal):
    """Templates cut from the kinematic renderer's image (marks at PinholeCamera's projections)
    find the same marks in MuJoCo's image at MuJoCo's projections (the project's tracker, its
    near search): a flip, a swapped camera or a half-pixel shift of the principal point would
    move them by 0.5 px or more. Each view's 13 marks, the start posture and three others."""
    c = WorldConfig()
    w = World(c, np.random.default_rng(0))
    mw = MujocoWorld(c, np.random.default_rng(0), principal=principal)
    if principal == "centre":
        assert (mw.camera._fcc[1], mw.camera._fcc[2]) == pytest.approx((319.5, 239.5), abs=1e-6)
    kin = SceneRenderer(w.camera, w.background_plane(), seed=0, image_noise_gray=0.0, gray=True)
    mj = StereoRenderer(mw.model, mw.scene.camera_ids, c.width, c.height)
    markers = w.scene_markers(w.static_markers())
    errors = []
    for q in [w.q0] + [w.q0 + d for d in np.random.default_rng(5).normal(0.0, 0.02, (3, 7))]:
        w.q = mw.q = q  # MujocoWorld.q's setter places the arm there, at rest
        images_mj = mj.gray(mw.data)
        for side, T_wc, img in zip((0, 1), w.camera_poses(), images_mj):
            img_kin = kin.render(T_wc, markers)
            pk, pm = w.project(q), mw.project(q)
            uv_k = np.vstack([[pk.target_left, pk.target_right][side], [pk.landmarks_left, pk.landmarks_right][side]])
            uv_m = np.vstack([[pm.target_left, pm.target_right][side], [pm.landmarks_left, pm.landmarks_right][side]])
            tracker = TrackerConfig().near_tracker(8)
            tracker.init(img_kin, uv_k)
            res = tracker.track(img, uv_m)
            assert res.ok.all()
            errors.append(res.uv - uv_m)
    e = np.concatenate(errors)  # (marks x views, 2) [px]
    # measured (104 marks): bias below 0.01 px per axis, median 0.04 px, the worst 0.21 / 0.33 px
    # (project / centre: MuJoCo samples its textures without the kinematic renderer's pre-blur)
    assert np.abs(e.mean(axis=0)).max() < 0.03  # no bias: the conventions agree
    assert np.median(np.hypot(*e.T)) < 0.1
    assert np.hypot(*e.T).max() < 0.5
    mj.close()


def test_a_command_takes_effect_the_delay_after_its_image():
    c = WorldConfig(plant_delay_s=0.05)
    mw = MujocoWorld(c, np.random.default_rng(0))
    u = np.zeros(7)
    u[0] = 0.2
    assert mw.plant.command(u, 0.0) == pytest.approx(0.05)
    mw.step()  # [0, 33.3 ms]: the command is not in force yet
    assert np.array_equal(mw.q, mw.q0) and mw.plant.pending == 1
    mw.step()  # [33.3, 66.7 ms]: in force from 50 ms, a first-order lag of about 7 ms
    moved = mw.q[0] - mw.q0[0]
    T = 1.0 / 30.0 * 2 - 0.05
    tau = 0.0072
    assert moved == pytest.approx(0.2 * (T - tau * (1 - np.exp(-T / tau))), rel=0.1)
    assert mw.plant.pending == 0 and mw.last_plant_step.switches == 1


def test_a_held_zero_command_keeps_the_arm_still():
    """Gravity compensated through the actuators: 2 s of zero velocity command, from the start
    posture and from others, moves no joint by more than 1e-6 rad."""
    w, mw = pair()
    for q in [mw.q0] + postures(mw, 2, seed=7):
        mw.place_arm(q)
        for _ in range(60):
            mw.step(np.zeros(7))
        assert np.abs(mw.q - q).max() < 1e-6


def test_bad_commands_hold_the_joints_and_are_reported():
    _, mw = pair()
    mw.step(np.full(7, np.nan))
    assert not mw.last_step.finite and np.abs(mw.q - mw.q0).max() < 1e-9
    mw.step(np.full(7, 10.0))
    assert mw.last_step.speed_frac == pytest.approx(10.0 / 2.175)
    assert np.all(np.abs(mw.plant.u_active) <= mw.joint_limits().velocity)


def test_a_mark_seen_through_the_lens_is_tracked_at_its_distorted_projection():
    """Barrel distortion (k1 = -0.05, the paper preset's): MuJoCo's pinhole images remapped
    through the project's lens model (a wider pinhole render: the lens reads beyond the
    edges) put every mark where the truth projects it (pinhole, then ``distort_px``, as the
    kinematic world's ``_project``). Templates cut from the kinematic renderer's distorted
    image at the kinematic world's distorted projections, found in MuJoCo's distorted image
    at MuJoCo's. The lens moves these marks by up to 2.9 px: a map the wrong way round (or
    none) would be off by that much."""
    k1 = -0.05
    c = WorldConfig(distortion_k1=k1)
    w = World(c, np.random.default_rng(0))
    mw = MujocoWorld(c, np.random.default_rng(0))
    kin = SceneRenderer(w.camera, w.background_plane(), seed=0, image_noise_gray=0.0, gray=True)
    mj = StereoRenderer(mw.model, mw.scene.camera_ids, c.width, c.height, camera=mw.camera)
    markers = w.scene_markers(w.static_markers())
    pinhole = MujocoWorld(WorldConfig(), np.random.default_rng(0))
    errors, moved = [], []
    for q in [w.q0] + [w.q0 + d for d in np.random.default_rng(5).normal(0.0, 0.02, (3, 7))]:
        w.q = mw.q = q
        images_mj = mj.gray(mw.data, k1=k1)
        views = kin.views(w.camera_poses(), markers)
        pk, pm, p0 = w.project(q), mw.project(q), pinhole.project(q)
        for side, img in zip((0, 1), images_mj):
            img_kin = kin.exposed([views[side]], k1)
            uv_k = np.vstack([[pk.target_left, pk.target_right][side], [pk.landmarks_left, pk.landmarks_right][side]])
            uv_m = np.vstack([[pm.target_left, pm.target_right][side], [pm.landmarks_left, pm.landmarks_right][side]])
            uv_0 = np.vstack([[p0.target_left, p0.target_right][side], [p0.landmarks_left, p0.landmarks_right][side]])
            assert np.abs(uv_m - uv_k).max() < 1e-5  # the same lens on the same projections
            tracker = TrackerConfig().near_tracker(8)
            tracker.init(img_kin, uv_k)
            res = tracker.track(img, uv_m)
            assert res.ok.all()
            errors.append(res.uv - uv_m)
            moved.append(np.hypot(*(uv_m - uv_0).T))
    e = np.concatenate(errors)
    assert np.concatenate(moved).max() > 2.0  # the lens matters here
    # measured (104 marks): bias below 0.01 px per axis, median 0.037 px, rms 0.056, the worst 0.15 px
    assert np.abs(e.mean(axis=0)).max() < 0.03
    assert np.median(np.hypot(*e.T)) < 0.1
    assert np.hypot(*e.T).max() < 0.5
    mj.close()


def test_the_exposure_blurs_over_the_recorded_joints_and_the_target_path():
    """An exposure of 1/60 s with the arm and the target moving (1200 mm/s): the joints
    recorded at the sub-frame times lie on the physics' path (the tick's start and end
    exactly at its ends), and render vision tracks the blurred target at the projection of
    the exposure's midpoint (where geometric vision puts it), not at the projection now."""
    from avs_viz.world.mujoco.vision import MujocoRenderVision

    c = WorldConfig(exposure_s=1.0 / 60.0, speed_mm_s=1200.0)
    mw = MujocoWorld(c, np.random.default_rng(0))
    vision = MujocoRenderVision(mw, 0.0, np.random.default_rng(1))
    mw.target_moving = True
    q_start = mw.q
    st = mw.plant.advance(mw.t, mw.dt, at=np.array([mw.t - 0.01, mw.t, mw.t + mw.dt]))
    assert np.array_equal(st.q_at[0], q_start) and np.array_equal(st.q_at[1], q_start)
    assert np.array_equal(st.q_at[2], st.q)
    off_now, off_mid = [], []
    for i in range(8):
        mw.plant.command(np.full(7, 0.1), t_image=mw.t)  # in force a tick later (the delay)
        mw.step()
        times, q_at = mw.exposure_q
        assert len(times) == World.EXPOSURE_SUBFRAMES + 1 and q_at.shape == (len(times), 7)
        if i >= 2:  # the arm moves: earlier than the tick's end, it was elsewhere
            assert np.all(np.abs(q_at - mw.q).max(axis=1) > 1e-5)
        m = vision.measure()
        qm, pm = mw.exposure_state(1)
        mid, now = mw.project(qm[0], pm[0]), mw.project()
        off_mid.append(np.hypot(*(m.target_left - mid.target_left)))
        off_now.append(np.hypot(*(m.target_left - now.target_left)))
    # measured: within 0.09 px of the midpoint's projection, 1.3 px or more from now's
    assert max(off_mid) < 0.5
    assert min(off_now) > 0.8
    vision.close()


def test_mujoco_is_imported_by_its_package_alone():
    """Nothing outside ``avs_viz/world/mujoco`` imports MuJoCo, and importing the package does not."""
    for f in (ROOT / "avs_viz").rglob("*.py"):
        if "mujoco" in f.relative_to(ROOT / "avs_viz").parts[:-1]:
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            assert not any(n.split(".")[0] == "mujoco" for n in names), f
    code = "import sys, avs_viz, avs_viz.sim, avs_viz.world.mujoco; assert 'mujoco' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True)


def test_the_images_show_the_target_where_it_is_now():
    """After a tick the rendered target is at its projection now, not a tick behind (MuJoCo's
    poses follow ``mocap_pos`` only at ``mj_kinematics``): at 600 mm/s a tick is 4 px."""
    from avs_viz.world.mujoco.vision import MujocoRenderVision

    c = WorldConfig(speed_mm_s=600.0, image_noise_gray=0.0)
    mw = MujocoWorld(c, np.random.default_rng(0))
    vision = MujocoRenderVision(mw, 0.0, np.random.default_rng(1))
    mw.target_moving = True
    for _ in range(6):
        mw.step(np.zeros(7))
        m = vision.measure()
        p = mw.project(calibration=False)
        assert m.target_ok
        assert np.abs(np.concatenate([m.target_left - p.target_left, m.target_right - p.target_right])).max() < 0.3
        g = mw.model.body("target_000").id
        assert np.array_equal(mw.data.xpos[g], mw.target_position())
    vision.close()


def test_occluded_marks_leave_the_images_and_a_faulty_landmark_moves():
    c = WorldConfig(occlusions=(("target", 0, 0.01, 0.5), ("landmark", 2, 0.01, 0.5)), moving_landmark=4,
                    moving_landmark_start=0.0, image_noise_gray=0.0)  # fmt: skip
    mw = MujocoWorld(c, np.random.default_rng(0))
    s = mw.scene
    renderer = StereoRenderer(mw.model, s.camera_ids, c.width, c.height)
    before = renderer.gray(mw.data)[0]
    mw.target_moving = True
    mw.step(np.zeros(7))  # tracking time 1/30 s: the target and landmark 2 hidden, landmark 4 moving
    after = renderer.gray(mw.data)[0]
    p = mw.project(calibration=False)
    for uv in (p.target_left, p.landmarks_left[2]):
        u, v = np.round(uv).astype(int)
        patch = (slice(v - 4, v + 5), slice(u - 4, u + 5))
        assert np.abs(after[patch].astype(int) - before[patch]).mean() > 20  # the mark is gone: wall behind
    assert np.array_equal(mw.data.xpos[mw.model.body("landmark_004").id], mw.landmarks[4])
    assert not np.array_equal(mw.landmarks[4], mw.landmarks0[4])
    renderer.close()
