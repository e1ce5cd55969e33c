"""The world's per-tick fast paths against independent ground truth and their slow equivalents.

Covers grey rendering, the views of several cameras at once, drawing only the trackers'
windows, the moved target marker, the threaded render vision and its tracker settings,
and the world's pose/target caches (the controller's half is in ``test_controller_paths.py``).

Ground truth is written here in plain numpy: homographies applied by hand, a pinhole
camera.
"""

from __future__ import annotations

import copy

import cv2
import numpy as np
import pytest

# ---------------------------------------------------------------------------------------
# A verged pinhole pair written in plain numpy (tests/_rig.py), not avs_viz.world.camera
# ---------------------------------------------------------------------------------------
from _rig import F_PX, HEIGHT, WIDTH, rotation  # noqa: E402
from _util import facing_marker  # noqa: E402

from avs_viz.config import RunConfig, WorldConfig
from avs_viz.errors import ConfigError
from avs_viz.sim import Simulation
from avs_viz.tracker import StereoFeatureTracker as _StereoFeatureTracker
from avs_viz.world.camera import PinholeCamera
from avs_viz.world.markers import BackgroundPlane, Marker
from avs_viz.world.render import SceneRenderer
from avs_viz.world.world import World


def apply_h(H, p):
    """x' = H (x, y, 1), divided by w: plain numpy, (N, 2) -> (N, 2)."""
    q = np.column_stack([p, np.ones(len(p))]) @ H.T
    return q[:, :2] / q[:, 2:3]


# ---------------------------------------------------------------------------------------
# 5. Grey rendering
# ---------------------------------------------------------------------------------------

CAM = PinholeCamera(f=F_PX, width=WIDTH, height=HEIGHT)
BG = BackgroundPlane(
    point=np.array([0.0, 0.0, 3.0]),
    normal=np.array([0.0, 0.0, -1.0]),
    up=np.array([0.0, -1.0, 0.0]),
    width=6.0,
    height=4.5,
)


def cam_pose(rvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation(np.asarray(rvec, dtype=float))
    T[:3, 3] = t
    return T


def some_markers(rng):
    kinds = ["landmark"] * 6 + ["calibration"] * 3 + ["target"]
    return [
        facing_marker(
            [rng.uniform(-0.5, 0.5), rng.uniform(-0.35, 0.35), rng.uniform(0.9, 2.0)],
            kind=k,
            index=i,
            size=rng.uniform(0.06, 0.25),
            tilt=rng.uniform(-0.4, 0.4, 2),
        )
        for i, k in enumerate(kinds)
    ]


@pytest.fixture(scope="module")
def world():
    return World(WorldConfig(vision="geometric"), np.random.default_rng(0))


def test_grey_render_is_the_grey_of_the_colour_render(world):
    """Grey textures are cv2.COLOR_BGR2GRAY of the colour ones, warped: the same image up to
    the rounding of the (linear) conversion before instead of after the bilinear warps.
    Measured over 60 poses of both scenes: mean |diff| 0.036-0.043, max 2, at most 1 pixel
    per image above 1."""
    rng = np.random.default_rng(61)
    cases = []
    markers = some_markers(rng)
    grey = SceneRenderer(CAM, BG, seed=0, image_noise_gray=0.0, gray=True)
    colour = SceneRenderer(CAM, BG, seed=0, image_noise_gray=0.0, gray=False)
    for _ in range(3):
        cases.append((grey, colour, cam_pose(rng.normal(0, 0.05, 3), rng.normal(0, 0.05, 3)), markers))
    wg = SceneRenderer(world.camera, world.background_plane(), seed=1, image_noise_gray=0.0, gray=True)
    wc = SceneRenderer(world.camera, world.background_plane(), seed=1, image_noise_gray=0.0, gray=False)
    wm = world.static_markers() + [world.target_marker()]
    for T in world.camera_poses():
        cases.append((wg, wc, T, wm))
    cases.append((grey, colour, cam_pose([0, 0, 0], [0, 0, 0]), []))  # background only
    for g, c, T, mk in cases:
        ig, ic = g.render(T, mk), c.render(T, mk)
        assert ig.shape == (HEIGHT, WIDTH) and ig.dtype == np.uint8
        assert ic.shape == (HEIGHT, WIDTH, 3) and ic.dtype == np.uint8
        d = np.abs(ig.astype(int) - cv2.cvtColor(ic, cv2.COLOR_BGR2GRAY).astype(int))
        assert d.mean() < 0.15, d.mean()
        assert d.max() <= 3, d.max()
        assert (d > 1).mean() < 1e-3, (d > 1).sum()
        assert ig.std() > 20  # a textured image, not a flat one
    # the plain colour (no background plane) is converted the same way
    plain_g = SceneRenderer(CAM, None, seed=0, image_noise_gray=0.0, gray=True, plain_color=(100, 110, 120))
    img = plain_g.render(np.eye(4), [])
    expected = cv2.cvtColor(np.array([[[100, 110, 120]]], np.uint8), cv2.COLOR_BGR2GRAY)[0, 0]
    np.testing.assert_array_equal(img, expected)


def test_grey_render_noise_and_predrawn_offsets(world):
    r = SceneRenderer(world.camera, world.background_plane(), seed=2, image_noise_gray=2.0, gray=True)
    markers = world.static_markers() + [world.target_marker()]
    T = world.camera_poses()[0]
    clean = r.render(T, markers)
    noise_free = SceneRenderer(world.camera, world.background_plane(), seed=2, image_noise_gray=0.0, gray=True)
    np.testing.assert_array_equal(clean, noise_free.render(T, markers, np.random.default_rng(0)))
    for seed in (0, 1):
        noisy = r.render(T, markers, np.random.default_rng(seed))
        assert noisy.shape == (HEIGHT, WIDTH) and noisy.dtype == np.uint8
        n = noisy.astype(float) - clean
        assert 1.8 < n.std() < 2.2, n.std()  # sigma 2 (rounded: 2.02)
        assert abs(n.mean()) < 0.1, n.mean()
        # independent per pixel: no correlation between neighbours (a colour-style bank,
        # each value repeated for 3 channels, would give ~2/3 along a row)
        for a, b in ((n[:, :-1], n[:, 1:]), (n[:-1], n[1:])):
            assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < 0.03
        # render(rng) == render(noise_offset drawn from an equally seeded generator)
        off = r.draw_noise(np.random.default_rng(seed))
        np.testing.assert_array_equal(noisy, r.render(T, markers, noise_offset=off))
    a = r.render(T, markers, np.random.default_rng(0))
    b = r.render(T, markers, np.random.default_rng(1))
    assert not np.array_equal(a, b)
    # one draw per image from the generator, in order
    g1, g2 = np.random.default_rng(5), np.random.default_rng(5)
    seq = [r.render(T, markers, g1) for _ in range(2)]
    offs = [r.draw_noise(g2) for _ in range(2)]
    for img, off in zip(seq, offs):
        np.testing.assert_array_equal(img, r.render(T, markers, noise_offset=off))
    assert not np.array_equal(seq[0], seq[1])


def test_views_of_several_cameras_draw_as_single_renders(world):
    """``views`` computes the marker geometry of all cameras in one pass; each ``draw`` is
    the image ``render`` gives for that camera alone, noise-free and with noise offsets,
    also when a marker is seen by one camera only (behind, or seen from its back, by another)."""
    r = SceneRenderer(world.camera, world.background_plane(), seed=4, image_noise_gray=2.0, gray=True)
    markers = world.static_markers() + [world.target_marker()]
    T_l, T_r = world.camera_poses()
    T_turned = T_l.copy()
    T_turned[:3, :3] = T_l[:3, :3] @ rotation(np.array([0.0, 0.6, 0.0]))  # half the marks out of view
    T_behind = T_l.copy()
    T_behind[:3, 3] = T_l[:3, 3] + 2.0 * world.forward  # amid the marks: some behind, some from the back
    poses = [T_l, T_r, T_turned, T_behind]
    views = r.views(poses, markers)
    assert len(views) == 4
    counts = [len(v[2]) for v in views]
    assert counts[0] == len(markers) and counts[2] < counts[0] and counts[3] < counts[0]
    g = np.random.default_rng(9)
    offsets = [r.draw_noise(g) for _ in poses]
    for T, view, off in zip(poses, views, offsets):
        np.testing.assert_array_equal(r.draw(view), r.render(T, markers))
        np.testing.assert_array_equal(r.draw(view, off), r.render(T, markers, noise_offset=off))
    assert not np.array_equal(r.draw(views[0]), r.draw(views[1]))


def test_drawing_only_windows_gives_the_whole_image_inside_them(world):
    """``draw(view, offset, windows)``: inside every window (overlapping or running off the
    image) each pixel is the whole image's, background, markers and noise, for the rig's
    views (a steeply slanted view can differ by one grey level at rare pixels, see
    ``SceneRenderer.draw``); outside them the background is not drawn."""
    from avs_viz.world.render import _disjoint

    r = SceneRenderer(world.camera, world.background_plane(), seed=4, image_noise_gray=2.0, gray=True)
    markers = world.static_markers() + [world.target_marker()]
    rng = np.random.default_rng(83)
    W, H = world.camera.width, world.camera.height
    for view in r.views(list(world.camera_poses()), markers):
        off = r.draw_noise(rng)
        whole = r.draw(view, off)
        windows = [
            (int(x), int(y), int(x + w), int(y + h))
            for x, y, w, h in zip(
                rng.integers(-40, W, 14), rng.integers(-40, H, 14), rng.integers(10, 90, 14), rng.integers(10, 90, 14)
            )
        ]
        part = r.draw(view, off, windows)
        covered = np.zeros((H, W), bool)
        for x0, y0, x1, y1 in windows:
            x0, y0 = max(x0, 0), max(y0, 0)
            covered[y0:y1, x0:x1] = True
            np.testing.assert_array_equal(part[y0:y1, x0:x1], whole[y0:y1, x0:x1])
        assert covered.any() and not covered.all()
        # the disjoint cover of the windows holds all of them, each pixel once
        rects = _disjoint(windows, W, H)
        count = np.zeros((H, W), int)
        for x0, y0, x1, y1 in rects:
            count[y0:y1, x0:x1] += 1
        assert count.max() == 1 and (count[covered] == 1).all()
        outside = count == 0
        assert (part[outside] != whole[outside]).mean() > 0.5  # the background is left out there


def floor_view_renderer(**kw):
    """A camera 1.5 m above a floor (z = 0, 20 x 20 m, from x = -5 to 15 m), looking
    horizontally along +x: its optical axis is parallel to the plane, and the plane reaches
    behind the camera."""
    from avs_viz.world.markers import BackgroundPlane

    cam = PinholeCamera()
    floor = BackgroundPlane(np.array([5.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), 20.0, 20.0)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # camera x, y, z in the world
    T[:3, 3] = [0.0, 0.0, 1.5]
    return cam, SceneRenderer(cam, floor, seed=0, image_noise_gray=0.0, gray=True, **kw), T


def test_a_view_along_the_plane_renders_the_floor_below_the_horizon():
    """The optical axis parallel to the plane (a zero in the mip level's formula) renders:
    nothing above the horizon row, nothing up to where the floor's far edge (15 m) appears,
    the floor below that."""
    cam, r, T = floor_view_renderer()
    img = r.render(T)
    cy = cam.K[1, 2]
    far_edge = cy + cam.K[1, 1] * 1.5 / 15.0  # image row of the floor's far edge
    plain = r.plain_color[0]
    assert (img[: int(cy) - 1] == plain).all()
    assert (img[int(cy) + 2 : int(far_edge) - 1] == plain).all()
    assert (img[int(far_edge) + 2 :] != plain).mean() > 0.9


def test_windows_with_the_plane_behind_the_camera_are_the_whole_image():
    """With part of the plane behind the camera the horizon crosses the image, where the
    windows' shifted homographies are ill-conditioned: the whole background is drawn, so
    every window is the whole image's exactly."""
    cam, r, T = floor_view_renderer()
    rot = cv2.Rodrigues(np.array([0.35, 0.2, 0.1]))[0]
    for R in (np.eye(3), rot):
        Tv = T.copy()
        Tv[:3, :3] = T[:3, :3] @ R  # steeper views too
        view = r.views([Tv])[0]
        assert view[3] is not None and view[3][2]  # seen, and partly behind the camera
        whole = r.draw(view)
        tiles = [(x, y, x + 40, y + 40) for x in range(0, 640, 50) for y in range(0, 480, 50)]
        part = r.draw(view, None, tiles)
        np.testing.assert_array_equal(part, whole)


def test_tracker_reads_only_its_windows():
    """``TemplateTracker.windows`` names every pixel ``track`` reads: tracking in an image
    that is garbage outside them gives the same result as in the real image."""
    from avs_viz.tracker import TemplateTracker

    rng = np.random.default_rng(84)
    r = SceneRenderer(CAM, BG, seed=0, image_noise_gray=2.0, gray=True)
    markers = some_markers(rng)
    T = np.eye(4)
    img = r.render(T, markers, np.random.default_rng(1))
    uv0 = np.array([[CAM.width * 0.5, CAM.height * 0.5], [100.0, 80.0], [500.0, 400.0], [5.0, 240.0], [np.nan, 1.0]])
    trk = TemplateTracker(search_radius=15)
    trk.init(img, uv0[:4])
    trk._uv = uv0[:4].copy()
    pred = uv0[:4] + rng.uniform(-6, 6, (4, 2))
    garbage = rng.integers(0, 256, img.shape, dtype=np.uint8)
    for x0, y0, x1, y1 in trk.windows((CAM.width, CAM.height), pred):
        garbage[y0:y1, x0:x1] = img[y0:y1, x0:x1]
    a, b = copy.deepcopy(trk).track(img, pred), copy.deepcopy(trk).track(garbage, pred)
    np.testing.assert_array_equal(a.uv, b.uv)
    np.testing.assert_array_equal(a.ok, b.ok)
    np.testing.assert_array_equal(a.score, b.score)
    assert a.ok[:3].all()


def test_lost_feature_gets_the_whole_image(monkeypatch):
    """Render vision draws only the near windows while all is found; a lost feature's wider
    searches run in an image asked for only then (its wide windows, or the whole image for a
    whole-image search), and the run equals one that always draws the whole image."""
    calls = []
    orig_track = _StereoFeatureTracker.track

    def counting_track(self, gray, full_image=None):
        def whole(*windows):
            calls.append(1)
            return full_image(*windows)

        return orig_track(self, gray, None if full_image is None else whole)

    run = RunConfig(duration=5.0, seed=2).with_(vision="render", occlusions=(("target", 0, 0.3, 0.6),))

    def ticks(n=60):
        sim = Simulation(run, camera_thread=False)
        asked = []
        for _ in range(n):
            sim.tick()
            asked.append(len(calls))
        return [r.u for r in sim.records], [r.x_meas for r in sim.records], asked

    monkeypatch.setattr(_StereoFeatureTracker, "track", counting_track)
    u_a, x_a, asked = ticks()
    # a vision that never asks for windows draws the whole image every tick
    monkeypatch.setattr(_StereoFeatureTracker, "windows", lambda self, size: None)
    u_b, x_b, _ = ticks()
    assert asked[10] == 0  # not while everything was found
    assert 0 < asked[-1] < 60  # while the target was hidden (on 2 images a tick), not every tick
    for a, b in zip(u_a, u_b):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(x_a, x_b):
        np.testing.assert_array_equal(a, b)


def test_views_paint_far_to_near_per_camera():
    """Two overlapping markers whose depth order differs between two cameras: each view
    paints them far to near in its own camera's depth (the nearer one on top)."""
    n = np.array([1.0, 0.0, -1.0]) / np.sqrt(2.0)  # faces both cameras
    m1 = Marker(np.array([-0.1, 0.0, 1.0]), n, 0.8, "landmark", 0, up=np.array([0.0, -1.0, 0.0]))
    m2 = Marker(np.array([0.1, 0.0, 1.5]), n, 0.8, "target", 0, up=np.array([0.0, -1.0, 0.0]))
    T_a = np.eye(4)  # looks along +z: m1 (z = 1.0) nearer than m2 (z = 1.5)
    T_b = np.eye(4)  # at x = 2 looking along -x: m2 (x = 0.1) nearer than m1 (x = -0.1)
    T_b[:3, :3] = np.column_stack([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    T_b[:3, 3] = [2.0, 0.0, 1.25]
    r = SceneRenderer(CAM, None, seed=0, image_noise_gray=0.0, gray=True, plain_color=(0, 0, 0))
    views = r.views([T_a, T_b], [m1, m2])
    for T, view, near, far in ((T_a, views[0], m1, m2), (T_b, views[1], m2, m1)):
        only_near, only_far = r.render(T, [near]), r.render(T, [far])
        inside_near = cv2.erode((only_near > 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0  # off its AA edge
        both = inside_near & (only_far > 0)
        assert both.sum() > 500  # they overlap in this camera
        img = r.draw(view)
        np.testing.assert_array_equal(img[both], only_near[both])  # the nearer one on top
        assert not np.array_equal(img[both], only_far[both])
        np.testing.assert_array_equal(img, r.render(T, [m2, m1]))  # whatever the list order


# ---------------------------------------------------------------------------------------
# 6. Marker.moved_to
# ---------------------------------------------------------------------------------------


def test_marker_moved_to_equals_a_fresh_marker():
    rng = np.random.default_rng(71)
    ups = (("target", np.array([0.0, 0.0, 1.0])), ("landmark", None), ("calibration", np.array([0.3, -1.0, 0.2])))
    for kind, up in ups:
        normal = rng.normal(size=3)
        normal[2] = -abs(normal[2]) - 0.5
        c0, c1 = rng.normal(size=3), rng.normal(size=3)
        m = Marker(c0, normal, 0.12, kind, 3, up=up)
        names = ("center", "corners", "_frame", "right_axis", "down_axis", "normal")
        before = {k: np.array(getattr(m, k)) for k in names}
        moved = m.moved_to(c1)
        fresh = Marker(c1, normal, 0.12, kind, 3, up=up)
        for name in names:
            assert np.array_equal(getattr(moved, name), getattr(fresh, name)), name
            assert not getattr(moved, name).flags.writeable, name
            assert np.array_equal(getattr(m, name), before[name]), name  # the original is unchanged
        assert (moved.size, moved.kind, moved.index) == (fresh.size, fresh.kind, fresh.index)
        assert moved is not m and not np.array_equal(moved.center, m.center)
        np.testing.assert_allclose(moved.corners.mean(axis=0), c1, atol=1e-15)
        for bad in ([np.nan, 0.0, 1.0], [0.0, np.inf, 1.0]):
            with pytest.raises(ConfigError):
                m.moved_to(bad)
    # the caller's array stays the caller's
    c = np.array([0.1, 0.2, 1.3])
    mv = m.moved_to(c)
    c[0] = 9.0
    assert mv.center[0] == 0.1


def test_moved_marker_renders_as_a_fresh_one():
    """The renderer's stacked-geometry cache updates only the changed marker each tick."""
    rng = np.random.default_rng(72)
    static = some_markers(rng)[:8]
    target = facing_marker([0.0, 0.0, 1.5], kind="target", size=0.12)
    r = SceneRenderer(CAM, BG, seed=0, image_noise_gray=0.0, gray=True)
    T = cam_pose([0.01, -0.02, 0.0], [0.01, 0.0, 0.0])
    first = r.render(T, static + [target])
    for c in ([0.05, 0.02, 1.5], [-0.08, 0.04, 1.45]):
        moved = target.moved_to(c)
        fresh = facing_marker(c, kind="target", size=0.12)
        img = r.render(T, static + [moved])  # cached path: one marker changed
        ref = SceneRenderer(CAM, BG, seed=0, image_noise_gray=0.0, gray=True).render(T, static + [fresh])
        np.testing.assert_array_equal(img, ref)
        assert not np.array_equal(img, first)


# ---------------------------------------------------------------------------------------
# 7. Render vision: the second-camera thread changes nothing
# ---------------------------------------------------------------------------------------


class _Done:
    def __init__(self, value):
        self._value = value

    def result(self):
        return self._value


class SyncExecutor:
    """Runs each submitted call at once, on the caller's thread."""

    def __init__(self):
        self.calls = 0

    def submit(self, fn, *args):
        self.calls += 1
        return _Done(fn(*args))

    def shutdown(self, wait=True):
        pass


OBS_FIELDS = (
    "t",
    "theta",
    "target_left",
    "target_right",
    "target_ok",
    "landmarks_left",
    "landmarks_right",
    "landmarks_ok",
)


def run_render(n_ticks, sync=False, camera_thread=True):
    sim = Simulation(RunConfig(duration=2.0, seed=3).with_(vision="render"), camera_thread=camera_thread)
    if sync:
        sim.world.vision._pool = SyncExecutor()
    obs, cmds = [], []
    try:
        for _ in range(n_ticks):
            rec = sim.tick()
            obs.append(sim.last_observation)
            cmds.append(rec.u.copy())
        images = tuple(im.copy() for im in sim.world.vision.images)
        pool = sim.world.vision._pool
        phase = sim.controller.phase
    finally:
        sim.world.vision.close()
    return obs, cmds, images, pool, phase


def test_render_vision_threaded_equals_sequential():
    from concurrent.futures import ThreadPoolExecutor

    n = 40
    a_obs, a_cmd, a_img, a_pool, phase = run_render(n)
    b_obs, b_cmd, b_img, _, _ = run_render(n)
    c_obs, c_cmd, c_img, c_pool, _ = run_render(n, sync=True)
    d_obs, d_cmd, d_img, d_pool, _ = run_render(n, camera_thread=False)  # as a sweep worker runs
    assert isinstance(a_pool, ThreadPoolExecutor)  # the threaded run did use the thread
    assert isinstance(c_pool, SyncExecutor) and c_pool.calls == n
    assert d_pool is None
    assert phase == "track"  # the run got past exploration: tracking commands compared too
    assert sum(o.target_ok for o in a_obs) == n
    assert any(np.abs(u).max() > 0 for u in a_cmd)
    for other_obs, other_cmd, other_img in ((b_obs, b_cmd, b_img), (c_obs, c_cmd, c_img), (d_obs, d_cmd, d_img)):
        for k, (oa, ob) in enumerate(zip(a_obs, other_obs)):
            for name in OBS_FIELDS:
                va, vb = getattr(oa, name), getattr(ob, name)
                assert np.array_equal(va, vb, equal_nan=isinstance(va, np.ndarray) and va.dtype.kind == "f"), (k, name)
        for k, (ua, ub) in enumerate(zip(a_cmd, other_cmd)):
            assert np.array_equal(ua, ub), k
        for ia, ib in zip(a_img, other_img):
            np.testing.assert_array_equal(ia, ib)
    # the two cameras really see different images, and the scene moves between ticks
    assert not np.array_equal(a_img[0], a_img[1])
    assert not np.array_equal(a_obs[0].landmarks_left, a_obs[-1].landmarks_left)


def test_render_vision_passes_its_tracker_config_through(monkeypatch):
    """``RenderVision(tracker=...)`` sets both cameras' searches (the windows drawn follow
    the near radius) and the calibration frame's search; anything else is refused."""
    from avs_viz.tracker import TrackerConfig
    from avs_viz.world.sensors import RenderVision

    radii = []
    near_tracker = TrackerConfig.near_tracker
    monkeypatch.setattr(TrackerConfig, "near_tracker", lambda self, r=None: radii.append(r) or near_tracker(self, r))
    world = World(WorldConfig(vision="render"), np.random.default_rng(0))
    c = TrackerConfig(near_radius=15, wide_radius=60, full_search_after=3, calibration_radius=12)
    vision = RenderVision(world, 0.0, np.random.default_rng(1), seed=0, camera_thread=False, tracker=c)
    for side in (vision.left, vision.right):
        assert side.config is c and side.near.search_radius == 15 and side.wide.search_radius == 60
    left, right = vision.calibration_points()
    assert radii == [None, None, 12, 12] and len(left) == len(right) >= 8
    sizes = {(x1 - x0, y1 - y0) for x0, y0, x1, y1 in vision.left.windows((world.camera.width, world.camera.height))}
    assert (21 + 2 * 15, 21 + 2 * 15) in sizes and max(max(s) for s in sizes) == 21 + 2 * 15
    seen = vision.measure()
    assert seen.target_ok and seen.landmarks_ok.all()
    with pytest.raises(ConfigError):
        RenderVision(world, 0.0, np.random.default_rng(1), seed=0, camera_thread=False, tracker={"near_radius": 15})


# ---------------------------------------------------------------------------------------
# 8. World caches
# ---------------------------------------------------------------------------------------


def pinhole_features(cam, poses, p):
    """[u_l, v_l, u_r, v_r] of world points: p_c = R^T (p - t), u = f X/Z + cx."""
    f = cam.f
    cx = cam.width / 2.0 if cam.cx is None else cam.cx
    cy = cam.height / 2.0 if cam.cy is None else cam.cy
    out = []
    for T in poses:
        R, t = T[:3, :3], T[:3, 3]
        pc = (p - t) @ R
        out.append(np.column_stack([f * pc[:, 0] / pc[:, 2] + cx, f * pc[:, 1] / pc[:, 2] + cy]))
    return np.hstack(out)


@pytest.fixture
def fresh_world():
    return World(WorldConfig(vision="geometric"), np.random.default_rng(0))


def test_world_rig_pose_cache_follows_the_joints(fresh_world):
    w = fresh_world
    rng = np.random.default_rng(81)
    q_now = w.q.copy()
    q_other = q_now + rng.normal(0.0, 0.1, w.n_joints)
    T_now = w.T_world_rig()
    np.testing.assert_allclose(T_now, w.arm.fk(q_now) @ w.T_flange_rig, rtol=0, atol=1e-12)
    T_other = w.T_world_rig(q_other)
    np.testing.assert_allclose(T_other, w.arm.fk(q_other) @ w.T_flange_rig, rtol=0, atol=1e-12)
    assert np.abs(T_other - T_now).max() > 1e-3
    # back to the current joints after asking about others
    np.testing.assert_allclose(w.T_world_rig(), T_now, rtol=0, atol=0)
    # a copy: scribbling on it does not reach the cache
    T_now[:] = 0.0
    np.testing.assert_allclose(w.T_world_rig(), w.arm.fk(q_now) @ w.T_flange_rig, rtol=0, atol=1e-12)
    # camera poses and projections follow the same cache
    T_l, T_r = w.camera_poses()
    np.testing.assert_allclose(T_l, w.T_world_rig() @ w.rig.T_rig_cam_left, rtol=0, atol=1e-12)
    np.testing.assert_allclose(T_r, w.T_world_rig() @ w.rig.T_rig_cam_right, rtol=0, atol=1e-12)
    # a step moves the arm: the pose follows
    u = 0.5 * w.arm.velocity_limit * np.sign(rng.normal(size=w.n_joints))
    w.step(u)
    assert not np.array_equal(w.q, q_now)
    T_new = w.T_world_rig()
    np.testing.assert_allclose(T_new, w.arm.fk(w.q) @ w.T_flange_rig, rtol=0, atol=1e-12)
    assert np.abs(T_new - w.arm.fk(q_now) @ w.T_flange_rig).max() > 1e-4
    np.testing.assert_allclose(w.camera_poses()[0], T_new @ w.rig.T_rig_cam_left, rtol=0, atol=1e-12)
    # the joint vector changed in place: keyed by value, not by identity
    w.q[0] += 0.05
    np.testing.assert_allclose(w.T_world_rig(), w.arm.fk(w.q) @ w.T_flange_rig, rtol=0, atol=1e-12)


def test_scene_markers_hide_occluded_marks_and_move_the_moving_landmark():
    """What render vision draws and what the demo shows: occluded marks left out, the
    moving landmark where it has got to (as a fresh marker there would be), the target
    while it is not hidden; the static marker objects themselves are passed on."""
    w = World(
        WorldConfig(
            vision="render",
            occlusions=(("target", 0, 1.0, 2.0), ("landmark", 5, 0.0, 2.0)),
            moving_landmark=3,
            moving_landmark_start=0.5,
        ),
        np.random.default_rng(0),
    )
    static = w.static_markers()
    w.target_moving = True
    seen = []
    for _ in range(45):  # 1.5 s of tracking time
        w.step(np.zeros(w.n_joints))
        seen.append((w.t_track, w.scene_markers(static)))
    for t, markers in seen:
        kinds = [(m.kind, m.index) for m in markers]
        assert (("target", 0) in kinds) == (not 1.0 <= t <= 2.0), t
        assert ("landmark", 5) not in kinds
        lm3 = next(m for m in markers if (m.kind, m.index) == ("landmark", 3))
        if t > 0.5 + 1e-9:
            assert lm3 is not static[3]
        calibration = [m for m in markers if m.kind == "calibration"]
        assert len(calibration) == sum(m.kind == "calibration" for m in static)
        assert all(any(m is s for s in static) for m in calibration)
    last = seen[-1][1]
    lm3 = next(m for m in last if (m.kind, m.index) == ("landmark", 3))
    fresh = Marker(w.landmarks[3], static[3].normal, static[3].size, "landmark", 3, up=static[3].up)
    assert np.array_equal(lm3.corners, fresh.corners)
    assert np.linalg.norm(lm3.center - static[3].center) > 0.05  # it did move


def test_world_target_position_follows_the_path(fresh_world):
    w = fresh_world
    lateral = w.lateral
    np.testing.assert_allclose(w.target_position(), w.target_start, rtol=0, atol=0)
    w.target_moving = True
    for _ in range(10):
        w.step(np.zeros(w.n_joints))
    d = w.path_distance
    assert d == pytest.approx(10 * 0.15 / 30.0, rel=1e-12)
    # the line path (default): d along the image's x direction (d < amplitude)
    np.testing.assert_allclose(w.target_position(), w.target_start + d * lateral, rtol=0, atol=1e-12)
    # an explicit distance does not disturb the current one
    np.testing.assert_allclose(w.target_position(0.1), w.target_start + 0.1 * lateral, rtol=0, atol=1e-12)
    np.testing.assert_allclose(w.target_position(), w.target_start + d * lateral, rtol=0, atol=1e-12)
    # a new path restarts the target at its start
    old_path = w.path
    at_01 = w.target_position(0.1)  # the old path's point, now in the cache
    w.set_path("eight", np.random.default_rng(0))
    np.testing.assert_allclose(w.target_position(0.1), w.target_start + w.path.offset(0.1), rtol=0, atol=1e-12)
    assert np.linalg.norm(w.target_position(0.1) - at_01) > 1e-2  # not the old path's point
    assert w.path is not old_path and w.path_distance == 0.0
    np.testing.assert_allclose(w.target_position(), w.target_start, rtol=0, atol=1e-12)
    w.step(np.zeros(w.n_joints))
    d1 = w.path_distance
    assert d1 == pytest.approx(0.15 / 30.0, rel=1e-12)
    p = w.target_position()
    np.testing.assert_allclose(p, w.target_start + w.path.offset(d1), rtol=0, atol=1e-12)
    # the lemniscate leaves its centre diagonally: (lateral + up) / sqrt(2) (an inflection point)
    np.testing.assert_allclose(p, w.target_start + d1 * (lateral + w.up) / np.sqrt(2), rtol=0, atol=2e-5)
    assert np.linalg.norm(p - (w.target_start + d1 * lateral)) > 1e-3  # not the old line
    # the feature of the target follows it
    np.testing.assert_allclose(
        w.true_feature(), pinhole_features(w.camera, w.camera_poses(), p[None])[0], rtol=0, atol=1e-9
    )


def test_world_true_features_are_pinhole_projections(fresh_world):
    w = fresh_world
    rng = np.random.default_rng(83)
    pts = w.target_start + rng.normal(0.0, 0.3, (15, 3))
    got = w.true_features(pts)
    assert got.shape == (15, 4)
    np.testing.assert_allclose(got, pinhole_features(w.camera, w.camera_poses(), pts), rtol=0, atol=1e-9)
    # at other joints (explicit q), and the cache returns to the current pose afterwards
    q = w.q + rng.normal(0.0, 0.05, w.n_joints)
    poses_q = w.rig.camera_poses(w.arm.fk(q) @ w.T_flange_rig)
    other = w.true_features(pts, q)
    np.testing.assert_allclose(other, pinhole_features(w.camera, poses_q, pts), rtol=0, atol=1e-9)
    assert np.abs(other - got).max() > 1.0
    np.testing.assert_allclose(w.true_features(pts), got, rtol=0, atol=0)
    # after a step
    w.step(0.3 * w.arm.velocity_limit)
    np.testing.assert_allclose(
        w.true_features(pts), pinhole_features(w.camera, w.camera_poses(), pts), rtol=0, atol=1e-9
    )
    assert np.abs(w.true_features(pts) - got).max() > 1.0
