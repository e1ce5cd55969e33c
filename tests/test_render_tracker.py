"""Renderer (world side) and template tracker (controller side), against ground truth.

Ground-truth projections are computed here with an independent numpy pinhole model, not
with ``avs_viz.world.camera``.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from _util import facing_marker  # noqa: E402

from avs_viz.errors import ConfigError
from avs_viz.tracker import StereoFeatureTracker, TemplateTracker, TrackerConfig, TrackResult, to_gray
from avs_viz.world.camera import PinholeCamera
from avs_viz.world.markers import BackgroundPlane, Marker
from avs_viz.world.render import SceneRenderer
from avs_viz.world.textures import MarkerTextures, export_textures

F, W, H = 324.0, 640, 480
K_TEST = np.array([[F, 0.0, W / 2.0], [0.0, F, H / 2.0], [0.0, 0.0, 1.0]])


def project(T_world_cam: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    """Own pinhole projection: pixel (u, v) of world points (N, 3) -> (N, 2)."""
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    pc = (np.atleast_2d(p_world) - t) @ R  # R^T (p - t), row-wise
    uvw = pc @ K_TEST.T
    return uvw[:, :2] / uvw[:, 2:3]


def pose(rvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=float))[0]
    T[:3, 3] = t
    return T


BG = BackgroundPlane(
    point=np.array([0.0, 0.0, 3.0]),
    normal=np.array([0.0, 0.0, -1.0]),
    up=np.array([0.0, -1.0, 0.0]),
    width=6.0,
    height=4.5,
)


@pytest.fixture(scope="module")
def camera() -> PinholeCamera:
    cam = PinholeCamera(f=F, width=W, height=H)
    np.testing.assert_allclose(cam.K, K_TEST)
    return cam


@pytest.fixture(scope="module")
def renderer(camera) -> SceneRenderer:
    return SceneRenderer(camera, BG, seed=0, image_noise_gray=2.0)


@pytest.fixture(scope="module")
def plain_renderer(camera) -> SceneRenderer:
    """No background plane, no noise: every pixel not covered by a marker is plain."""
    return SceneRenderer(camera, None, seed=0, image_noise_gray=0.0, plain_color=(100, 110, 120))


# ------------------------------------------------------------------------------------
# Renderer
# ------------------------------------------------------------------------------------


def test_output_shape_dtype_and_determinism(renderer):
    markers = [facing_marker([0.1 * i - 0.3, 0.05 * i, 1.4], index=i) for i in range(6)]
    T = pose([0.01, -0.02, 0.0], [0.01, 0.0, 0.0])
    a = renderer.render(T, markers, np.random.default_rng(7))
    b = renderer.render(T, markers, np.random.default_rng(7))
    c = renderer.render(T, markers, np.random.default_rng(8))
    clean = renderer.render(T, markers, None)
    assert a.shape == (H, W, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    noise = to_gray(a).astype(float) - to_gray(clean)
    assert 1.8 < noise.std() < 2.2  # image_noise_gray = 2 grey levels
    assert abs(noise.mean()) < 0.05
    assert not np.may_share_memory(a, b)


def test_marker_centre_colour_at_projection(plain_renderer):
    rng = np.random.default_rng(1)
    for kind in ("landmark", "calibration", "target"):
        c = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3), rng.uniform(1.0, 1.6)])
        m = facing_marker(c, kind=kind, index=int(rng.integers(0, 10)), size=0.2, tilt=rng.uniform(-0.3, 0.3, 2))
        img = plain_renderer.render(np.eye(4), [m])
        u, v = np.rint(project(np.eye(4), c)[0]).astype(int)
        expected = MarkerTextures.center_color(kind).astype(int)
        assert np.abs(img[v, u].astype(int) - expected).max() <= 12, (kind, img[v, u], expected)
        # the black frame just inside the corner, the plain colour just outside it
        corner = project(np.eye(4), m.corners[0])[0]
        inward = project(np.eye(4), m.corners[0] + 0.06 * (m.center - m.corners[0]))[0]
        outward = project(np.eye(4), m.corners[0] - 0.03 * (m.center - m.corners[0]))[0]
        ui, vi = np.rint(inward).astype(int)
        uo, vo = np.rint(outward).astype(int)
        assert img[vi, ui].max() < 60, (corner, img[vi, ui])
        np.testing.assert_array_equal(img[vo, uo], (100, 110, 120))


def test_composite_matches_explicit_alpha_blend(plain_renderer):
    """One warp with BORDER_TRANSPARENT == premultiplied alpha with a warped mask, and the
    homography agrees with the corners projected here."""
    rng = np.random.default_rng(2)
    base = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    for _ in range(3):
        c = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.8, 1.5)])
        m = facing_marker(c, kind="target", size=0.1, tilt=rng.uniform(-0.4, 0.4, 2))
        corners_uv = project(np.eye(4), m.corners).astype(np.float32)
        # the renderer's level choice, redone from the projected edge lengths
        edge = np.linalg.norm(corners_uv - np.roll(corners_uv, 1, axis=0), axis=1).max()
        tex = plain_renderer.textures.levels("target", 0)[plain_renderer.textures.level_for(edge)]
        S = tex.shape[0]
        src = np.array([[-0.5, -0.5], [S - 0.5, -0.5], [S - 0.5, S - 0.5], [-0.5, S - 0.5]], np.float32)
        Hm = cv2.getPerspectiveTransform(src, corners_uv)
        warp = dict(flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        col = cv2.warpPerspective(tex, Hm, (W, H), **warp).astype(float)
        alpha = cv2.warpPerspective(np.ones((S, S), np.float32), Hm, (W, H), **warp)[..., None]
        expected = col + (1.0 - alpha) * base

        img = base.copy()
        T_cam_world = np.eye(4)
        plain_renderer._draw_markers(img, T_cam_world[:3, :3], T_cam_world[:3, 3], [m])
        diff = np.abs(img.astype(float) - expected)
        assert diff.max() <= 3.0, diff.max()  # OpenCV's fixed-point weights (1/32 px)
        assert (alpha[..., 0] > 0).sum() > 100


def test_markers_behind_backfacing_or_outside_are_not_drawn(plain_renderer):
    empty = plain_renderer.render(np.eye(4), [])
    assert (empty == (100, 110, 120)).all()
    behind = facing_marker([0.0, 0.0, -1.4])
    behind_flipped = Marker(np.array([0.0, 0.0, -1.4]), np.array([0.0, 0.0, 1.0]), 0.1, "landmark", 0)
    backfacing = Marker(np.array([0.0, 0.0, 1.4]), np.array([0.0, 0.0, 1.0]), 0.1, "landmark", 1)
    outside = facing_marker([3.0, 0.0, 1.4])  # u ~ 1000 px
    straddling_near_plane = facing_marker([0.0, 0.0, 0.0], size=0.2)
    img = plain_renderer.render(np.eye(4), [behind, behind_flipped, backfacing, outside, straddling_near_plane])
    np.testing.assert_array_equal(img, empty)


def test_partly_outside_marker_is_clipped(plain_renderer):
    # centre 5 px left of the image: about half of the marker is inside
    c = np.array([(-5.0 - W / 2.0) / F * 1.4, 0.0, 1.4])
    m = facing_marker(c, kind="calibration", size=0.1)
    img = plain_renderer.render(np.eye(4), [m])
    drawn = np.any(img != (100, 110, 120), axis=2)
    cols = np.flatnonzero(drawn.any(axis=0))
    half = 0.05 / 1.4 * F  # half side [px]
    assert cols.min() == 0
    assert abs(cols.max() - (-5.0 + half)) <= 1.5


def test_painter_order_near_over_far(plain_renderer):
    far = facing_marker([0.0, 0.0, 1.5], kind="landmark", size=0.2)
    near = facing_marker([0.0, 0.0, 0.8], kind="target", size=0.05)
    for markers in ([far, near], [near, far]):
        img = plain_renderer.render(np.eye(4), markers)
        expected = MarkerTextures.center_color("target").astype(int)
        assert np.abs(img[H // 2, W // 2].astype(int) - expected).max() <= 12


def test_background_is_cluttered_and_markers_stand_on_it(renderer):
    img = renderer.render(np.eye(4), [], None)
    assert img.std() > 20  # textured, not plain
    # looking away from the background plane: plain colour only
    away = renderer.render(pose([0.0, np.pi, 0.0], [0.0, 0.0, 0.0]), [], None)
    assert (away == renderer.plain_color).all()
    # a grazing view, with part of the plane behind the camera: the rays that meet the
    # plane behind it (upper image) must not show a mirrored copy of the texture
    graze = renderer.render(pose([1.7, 0.0, 0.0], [0.0, 0.0, 2.0]), [], None)
    assert (graze[:200] == renderer.plain_color).all()
    assert graze[-20:].std() > 10


def test_background_downscale_is_a_blurred_full_render(camera):
    T = pose([0.05, -0.1, 0.02], [0.1, 0.0, 0.3])
    full = SceneRenderer(camera, BG, image_noise_gray=0.0).render(T, [])
    half = SceneRenderer(camera, BG, image_noise_gray=0.0, background_downscale=2).render(T, [])
    assert np.abs(cv2.GaussianBlur(full, (0, 0), 1.0).astype(int) - half).mean() < 1.5


def apply_h(Hm: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A homography applied by hand: (N, 2) -> (N, 2)."""
    q = np.column_stack([x, np.ones(len(x))]) @ Hm.T
    return q[:, :2] / q[:, 2:3]


def texture_square(S_x: int, S_y: int) -> np.ndarray:
    """The corners of an S_x x S_y texture (pixel centres at integers), top-left first, clockwise."""
    return np.array([[-0.5, -0.5], [S_x - 0.5, -0.5], [S_x - 0.5, S_y - 0.5], [-0.5, S_y - 0.5]])


def camera_depth(T_world_cam: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    return ((np.atleast_2d(p_world) - T_world_cam[:3, 3]) @ T_world_cam[:3, :3])[:, 2]


def in_image_k(uv: np.ndarray, k: int) -> np.ndarray:
    """Full-resolution pixels -> pixels of the 1/k image (pixel centres at integers)."""
    return (uv + 0.5) / k - 0.5


def texel_in_image(T_world_cam: np.ndarray, x: np.ndarray, k: int, w0: int, h0: int) -> np.ndarray:
    """Where BG's level-0 texel ``x`` (2,) (a ``w0 x h0`` texture over its rectangle) appears in the 1/k image."""
    a = (x[0] + 0.5) * BG.width / w0 - 0.5 * BG.width  # [m] along the right axis from the centre
    b = (x[1] + 0.5) * BG.height / h0 - 0.5 * BG.height
    return in_image_k(project(T_world_cam, BG.point + a * BG.right_axis + b * BG.down_axis)[0], k)


def test_marker_geometry_of_all_cameras_is_each_marker_projected_alone(camera):
    """``views`` computes every marker's box, mip level and homography for all cameras in
    one vectorised pass; here each (camera, marker) pair is redone on its own: corners
    projected by the test's pinhole, the box, the level rule, the paint order, and the
    homography checked on the texture's corners and centre."""
    rng = np.random.default_rng(11)
    kinds = ("landmark", "calibration", "target")
    markers = [
        facing_marker(
            [rng.uniform(-0.8, 0.8), rng.uniform(-0.6, 0.6), rng.uniform(0.4, 3.0)],
            kind=kinds[i % 3],
            index=i,
            size=rng.uniform(0.03, 0.3),
            tilt=rng.uniform(-0.6, 0.6, 2),
        )
        for i in range(16)
    ]
    markers += [
        facing_marker([0.0, 0.0, -1.0]),  # behind the first camera
        Marker(np.array([0.1, 0.0, 1.2]), np.array([0.0, 0.0, 1.0]), 0.1, "landmark", 20),  # its back
        facing_marker([0.0, 0.0, 0.04], size=0.2, index=21, tilt=(0.8, 0.0)),  # through the near plane
        facing_marker([3.0, 0.0, 1.0], index=22),
    ]  # beside the image
    poses = [np.eye(4), pose([0.05, -0.3, 0.02], [0.3, 0.05, 0.1]), pose([0.2, 0.1, -0.4], [-0.2, -0.1, 0.5])]
    r = SceneRenderer(camera, None, seed=0, image_noise_gray=0.0)
    sizes = r.textures.sizes
    views = r.views(poses, markers)
    drawn_counts = []
    for T, (_, _, warps, _) in zip(poses, views):
        expected = []
        for j, m in enumerate(markers):
            z = camera_depth(T, m.corners)
            towards_camera = m.normal @ (T[:3, 3] - m.center) > 0
            if z.min() <= 0.01 or not towards_camera:
                continue
            uv = project(T, m.corners)  # (4, 2) [px]
            x0, y0 = np.clip(np.floor(uv.min(axis=0)) - 1, 0, (W, H)).astype(int)
            x1, y1 = np.clip(np.ceil(uv.max(axis=0)) + 2, 0, (W, H)).astype(int)
            if x1 <= x0 or y1 <= y0:
                continue
            edge = max(np.linalg.norm(uv[i] - uv[(i + 1) % 4]) for i in range(4))
            large_enough = [i for i, s in enumerate(sizes) if s >= edge]
            level = large_enough[-1] if large_enough else 0
            expected.append((z.sum(), j, level, (x0, y0, x1, y1), uv))
        expected.sort(key=lambda e: -e[0])  # far to near
        drawn_counts.append(len(expected))
        assert len(warps) == len(expected)
        for (_, j, level, box, uv), (tex, Hm, roi_size, got_box) in zip(expected, warps):
            m = markers[j]
            assert tex is r.textures.levels(m.kind, m.index)[level]
            assert tuple(got_box) == box and roi_size == (box[2] - box[0], box[3] - box[1])
            S = sizes[level]
            origin = np.array(box[:2], dtype=float)
            np.testing.assert_allclose(apply_h(Hm, texture_square(S, S)), uv - origin, rtol=0, atol=1e-7)
            centre = np.array([[(S - 1) / 2.0, (S - 1) / 2.0]])
            np.testing.assert_allclose(apply_h(Hm, centre), project(T, m.center) - origin, rtol=0, atol=1e-7)
    assert min(drawn_counts) >= 5 and drawn_counts[0] < len(markers)  # some drawn, some skipped


def test_background_geometry_of_all_cameras_is_the_plane_projected_alone(camera):
    """The background plane's pass for several cameras at once against each camera on its
    own: whether its front side is seen, the homography checked on the textured
    rectangle's corners (also at half resolution), whether a corner is behind the camera,
    and the mip level from a finite-difference Jacobian of the texture-to-image map at the
    plane point on the optical axis."""
    along_the_plane = np.eye(4)  # the optical axis along -y, parallel to the plane (exactly)
    along_the_plane[:3, :3] = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    along_the_plane[:3, 3] = [0.0, 0.0, 1.0]
    poses = [
        np.eye(4),
        pose([0.1, -0.2, 0.05], [0.3, -0.2, 0.4]),
        pose([0.6, 0.3, 0.1], [0.0, 0.5, 1.2]),
        pose([1.7, 0.0, 0.0], [0.0, 0.0, 2.0]),  # grazing: part of the plane behind the camera
        along_the_plane,
        pose([0.0, np.pi, 0.0], [0.0, 0.0, 0.0]),  # looking away, on the front side
        pose([0.0, 0.0, 0.0], [0.0, 0.0, 4.0]),  # beyond the plane: its back
        pose([0.0, 0.0, 0.3], [0.5, 0.2, 2.6]),
    ]  # close up: a finer level than afar
    point, normal, right, down = BG.point, BG.normal, BG.right_axis, BG.down_axis
    half_axes = np.stack([0.5 * BG.width * right, 0.5 * BG.height * down])
    rect = point + np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) @ half_axes  # (4, 3) textured corners [m]
    levels_seen = set()
    for k in (1, 2):
        r = SceneRenderer(camera, BG, seed=0, image_noise_gray=0.0, background_downscale=k)
        tex_levels = r._bg_levels
        w0, h0 = tex_levels[0].shape[1], tex_levels[0].shape[0]
        for T, view in zip(poses, r.views(poses)):
            bg = view[3]
            C, z_axis = T[:3, 3], T[:3, 2]
            if normal @ (C - point) <= 0:
                assert bg is None
                continue
            level, HL, behind, _, _ = bg
            assert behind == bool((camera_depth(T, rect) <= 0.01).any())
            tex = tex_levels[level]
            np.testing.assert_allclose(
                apply_h(HL, texture_square(tex.shape[1], tex.shape[0])),
                in_image_k(project(T, rect), k),
                rtol=1e-9,
                atol=1e-6,
            )
            # the texture-to-image map at the point the optical axis meets the plane
            along = normal @ z_axis
            lam = normal @ (point - C) / along if along != 0 else np.inf
            if not (0 < lam < np.inf):
                if along == 0:
                    assert level == 0  # the axis never meets the plane
                continue
            X = C + lam * z_axis
            sx, sy = BG.width / w0, BG.height / h0  # [m per level-0 texel]
            x_tex = np.array(
                [((X - point) @ right + 0.5 * BG.width) / sx - 0.5, ((X - point) @ down + 0.5 * BG.height) / sy - 0.5]
            )
            np.testing.assert_allclose(
                texel_in_image(T, x_tex, k, w0, h0), in_image_k(np.array([W / 2, H / 2]), k), atol=1e-6
            )
            h = 1e-3
            J = np.column_stack(
                [
                    (texel_in_image(T, x_tex + e, k, w0, h0) - texel_in_image(T, x_tex - e, k, w0, h0)) / (2 * h)
                    for e in np.eye(2) * h
                ]
            )
            minification = 1.0 / np.sqrt(abs(np.linalg.det(J)))
            expected = int(np.clip(np.floor(np.log2(max(minification, 1.0))), 0, len(tex_levels) - 1))
            assert level == expected, (T, level, expected, minification)
            levels_seen.add(level)
    assert len(levels_seen) >= 3  # the rule was exercised across levels


def test_export_textures_small_and_loadable(tmp_path, camera):
    paths = export_textures(tmp_path)
    assert len(paths) == 21
    assert sum(p.stat().st_size for p in paths) < 200_000
    loaded = MarkerTextures(texture_dir=tmp_path).levels("landmark", 3)
    generated = MarkerTextures().levels("landmark", 3)
    assert [lv.shape for lv in loaded] == [lv.shape for lv in generated]
    assert np.abs(loaded[-1].astype(int) - generated[-1]).mean() < 3.0
    r = SceneRenderer(camera, None, image_noise_gray=0.0, texture_dir=tmp_path)
    assert r.render(np.eye(4), [facing_marker([0.0, 0.0, 1.4], index=3)]).shape == (H, W, 3)


def test_config_errors(camera):
    with pytest.raises(ConfigError):
        Marker(np.zeros(3), np.zeros(3), 0.1, "landmark", 0)
    with pytest.raises(ConfigError):
        Marker(np.zeros(3), np.array([0.0, 0.0, 1.0]), -0.1, "landmark", 0)
    with pytest.raises(ConfigError):
        Marker(np.zeros(3), np.array([0.0, 0.0, 1.0]), 0.1, "hat", 0)
    with pytest.raises(ConfigError):
        SceneRenderer(camera, None, image_noise_gray=-1.0)
    with pytest.raises(ConfigError):
        TemplateTracker(template_size=20)
    with pytest.raises(ConfigError):
        TemplateTracker(search_radius=0)
    with pytest.raises(ConfigError):
        TemplateTracker(subpixel="cubic")
    r = SceneRenderer(camera, BG, image_noise_gray=0.0)
    bad_pose = np.eye(4)
    bad_pose[0, 3] = np.nan
    for poses in ([bad_pose], [np.eye(4), np.eye(3)], [np.eye(4)[:3]], []):
        with pytest.raises(ConfigError):
            r.views(poses, [facing_marker([0.0, 0.0, 1.4])])
    with pytest.raises(ConfigError):
        r.render(bad_pose)


# ------------------------------------------------------------------------------------
# Tracker
# ------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["gaussian", "quadratic"])
def test_tracker_subpixel_accuracy_on_rendered_frames(renderer, method):
    """The marker centre, tracked from a first frame into a second one after a small camera
    motion (a few px of image motion, arbitrary sub-pixel phase), with 2 grey levels of noise."""
    rng = np.random.default_rng(3)
    errors = []
    for trial in range(8):
        c = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.35, 0.35), 1.4])
        m = facing_marker(
            c, kind=("landmark", "calibration", "target")[trial % 3], index=trial, tilt=rng.uniform(-0.3, 0.3, 2)
        )
        T1 = pose(rng.uniform(-0.01, 0.01, 3), rng.uniform(-0.01, 0.01, 3))
        angle, axis = rng.uniform(0.004, 0.015), rng.uniform(0, 2 * np.pi)
        rvec = angle * np.array([np.cos(axis), np.sin(axis), rng.uniform(-0.3, 0.3)])
        T2 = T1 @ pose(rvec, rng.uniform(-0.005, 0.005, 3))  # pans by ~1-5 px
        uv1, uv2 = project(T1, c)[0], project(T2, c)[0]
        assert 0.5 < np.linalg.norm(uv2 - uv1) < 10.0
        tracker = TemplateTracker(template_size=21, search_radius=20, min_score=0.6, subpixel=method)
        tracker.init(to_gray(renderer.render(T1, [m], rng)), uv1[None])
        res = tracker.track(to_gray(renderer.render(T2, [m], rng)))
        assert isinstance(res, TrackResult) and res.ok.all() and res.score[0] > 0.8
        errors.append(np.linalg.norm(res.uv[0] - uv2))
    errors = np.array(errors)
    assert errors.max() < 0.2, errors
    assert errors.mean() < 0.1, errors


def test_tracker_many_features_and_prediction(renderer):
    rng = np.random.default_rng(4)
    xy = [(-0.4, -0.2), (0.0, -0.25), (0.4, -0.2), (-0.3, 0.2), (0.3, 0.25)]
    centres = np.array([[x, y, 1.4 + 0.05 * k] for k, (x, y) in enumerate(xy)])
    markers = [facing_marker(c, kind="target" if k == 4 else "landmark", index=k) for k, c in enumerate(centres)]
    T1 = np.eye(4)
    T2 = pose([0.0, 0.03, 0.0], [0.0, 0.0, 0.0])  # ~10 px of image motion
    uv1, uv2 = project(T1, centres), project(T2, centres)
    tracker = TemplateTracker(search_radius=6)
    tracker.init(renderer.render(T1, markers, rng), uv1)  # BGR accepted
    lost = tracker.track(to_gray(renderer.render(T2, markers, rng)))
    assert not lost.ok.any()  # beyond the search radius from the old position
    np.testing.assert_array_equal(lost.uv, uv1)  # the last good positions are kept
    found = tracker.track(to_gray(renderer.render(T2, markers, rng)), predicted_uv=uv2 + rng.uniform(-3, 3, uv2.shape))
    assert found.ok.all()
    assert np.abs(found.uv - uv2).max() < 0.2
    np.testing.assert_allclose(tracker.uv, found.uv)


def test_tracker_occluded_or_missing_marker_not_ok(renderer):
    rng = np.random.default_rng(5)
    c = np.array([0.05, -0.03, 1.4])
    m = facing_marker(c, kind="target")
    uv = project(np.eye(4), c)
    tracker = TemplateTracker()
    tracker.init(to_gray(renderer.render(np.eye(4), [m], rng)), uv)
    gone = tracker.track(to_gray(renderer.render(np.eye(4), [], rng)))
    assert not gone.ok[0] and gone.score[0] < 0.6
    np.testing.assert_array_equal(gone.uv, uv)
    # occluded by a nearer, larger landmark
    occluder = facing_marker([0.05, -0.03, 1.0], kind="landmark", index=5, size=0.15)
    hidden = tracker.track(to_gray(renderer.render(np.eye(4), [m, occluder], rng)))
    assert not hidden.ok[0]
    again = tracker.track(to_gray(renderer.render(np.eye(4), [m], rng)))
    assert again.ok[0] and np.abs(again.uv - uv).max() < 0.2


def test_tracker_near_and_outside_the_border(renderer):
    rng = np.random.default_rng(6)
    # a marker whose centre projects 14.3 px from the left edge: its search window is clipped
    c = np.array([(14.3 - W / 2.0) / F * 1.4, (200.7 - H / 2.0) / F * 1.4, 1.4])
    m = facing_marker(c, kind="target")
    uv_m = project(np.eye(4), c)[0]
    gray = to_gray(renderer.render(np.eye(4), [m], rng))
    uv0 = np.array([[2.0, 3.0], [W - 1.0, H / 2.0], [320.0, 240.0], uv_m, [-40.0, 100.0]])
    tracker = TemplateTracker()
    tracker.init(gray, uv0)  # templates partly outside the image: border pixels repeated
    pred = np.array([[2.0, 3.0], [W + 50.0, H / 2.0], [np.nan, 240.0], uv_m + (3.0, -2.0), [-40.0, 100.0]])
    res = tracker.track(to_gray(renderer.render(np.eye(4), [m], rng)), pred)
    assert res.uv.shape == (5, 2) and res.ok.dtype == bool
    assert not res.ok[[1, 2, 4]].any()  # window outside the image, or no prediction
    assert np.isnan(res.score[[1, 2, 4]]).all()
    np.testing.assert_array_equal(res.uv[[1, 2, 4]], uv0[[1, 2, 4]])
    assert res.ok[3] and np.abs(res.uv[3] - uv_m).max() < 0.2
    with pytest.raises(ConfigError):
        tracker.track(gray, pred[:2])
    flat = TemplateTracker()
    flat.init(np.full((H, W), 90, np.uint8), [[100.0, 100.0]])
    assert not flat.track(gray).ok[0]


def test_template_centre_is_uv0():
    """A symmetric blob at a sub-pixel position gives a centre-symmetric template."""
    yy, xx = np.mgrid[0:100, 0:120].astype(np.float32)
    u0, v0 = 57.37, 41.81
    img = (40 + 180 * np.exp(-((xx - u0) ** 2 + (yy - v0) ** 2) / (2 * 3.0**2))).astype(np.float32)
    tracker = TemplateTracker(template_size=15)
    tracker.init(img, np.array([[u0, v0]]))
    tpl = tracker.templates[0]
    np.testing.assert_allclose(tpl, tpl[::-1, ::-1], atol=0.5)
    res = tracker.track(img)
    assert res.ok[0] and np.abs(res.uv[0] - (u0, v0)).max() < 0.01


def test_template_update_follows_a_rolling_view(renderer):
    """Fixed templates are lost after ~20 deg of roll; updating below a score keeps them."""
    c = np.array([0.12, 0.05, 1.4])
    m = facing_marker(c, kind="target")
    results = {}
    for update_below in (None, 0.9):
        rng = np.random.default_rng(9)
        tracker = TemplateTracker(update_below=update_below)
        tracker.init(to_gray(renderer.render(np.eye(4), [m], rng)), project(np.eye(4), c))
        for k in range(1, 16):
            P = pose([0.0, 0.0, np.deg2rad(2.0 * k)], [0.0, 0.0, 0.0])
            res = tracker.track(to_gray(renderer.render(P, [m], rng)))
        results[update_below] = (res, np.linalg.norm(res.uv[0] - project(P, c)[0]), tracker.n_updates)
    fixed, updated = results[None], results[0.9]
    assert not fixed[0].ok[0] and fixed[2] == 0
    assert updated[0].ok[0] and updated[1] < 0.3 and updated[2] >= 1
    with pytest.raises(ConfigError):
        TemplateTracker(min_score=0.6, update_below=0.5)


# ------------------------------------------------------------------------------------
# The stereo tracker's policy (TrackerConfig)
# ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad",
    [
        dict(template_size=20),
        dict(template_size=3),
        dict(template_size=21.5),
        dict(template_size=True),
        dict(subpixel="cubic"),
        dict(near_radius=0),
        dict(near_radius=2.5),
        dict(wide_radius=20),
        dict(calibration_radius=0),
        dict(near_min_score=1.5),
        dict(wide_min_score=-1.0),
        dict(full_min_score=float("nan")),
        dict(near_min_score="high"),
        dict(full_search_after=-1),
        dict(full_search_after=2.5),
    ],
)
def test_tracker_config_rejects_bad_settings(bad):
    with pytest.raises(ConfigError):
        TrackerConfig(**bad)
    with pytest.raises(ConfigError):
        TrackerConfig().with_(**bad)  # a copy is checked again


def test_tracker_config_copies_with_changes():
    c = TrackerConfig().with_(near_radius=15, wide_min_score=0.9)
    assert (c.near_radius, c.wide_min_score, c.wide_radius) == (15, 0.9, TrackerConfig().wide_radius)
    with pytest.raises(ConfigError):
        TrackerConfig().with_(search_radius=15)  # not a setting


def test_stereo_tracker_takes_its_searches_from_the_config(plain_renderer):
    gray = to_gray(plain_renderer.render(np.eye(4), [facing_marker([0.0, 0.0, 1.4])]))
    uv0 = project(np.eye(4), np.array([0.0, 0.0, 1.4]))
    c = TrackerConfig(
        template_size=15,
        subpixel="quadratic",
        near_radius=9,
        near_min_score=0.5,
        wide_radius=40,
        wide_min_score=0.7,
        full_min_score=0.9,
    )
    trk = StereoFeatureTracker(gray, uv0, c)
    searches = [(t.template_size, t.subpixel, t.search_radius, t.min_score) for t in (trk.near, trk.wide, trk.full)]
    assert searches == [(15, "quadratic", 9, 0.5), (15, "quadratic", 40, 0.7), (15, "quadratic", W, 0.9)]
    calib = c.near_tracker(c.calibration_radius)
    assert (calib.template_size, calib.subpixel, calib.search_radius, calib.min_score) == (15, "quadratic", 20, 0.5)
    with pytest.raises(ConfigError):
        StereoFeatureTracker(gray, uv0, {"near_radius": 9})


@pytest.mark.parametrize(
    "changes,first_found",
    [
        ({}, 1),
        ({"wide_radius": 30}, 6),
        ({"wide_radius": 30, "full_search_after": 0}, 1),
        ({"wide_radius": 30, "full_search_after": 2}, 3),
    ],
)
def test_stereo_tracker_follows_its_policy(plain_renderer, changes, first_found):
    """Every feature jumps ~50 px between two frames, beyond the near search (21 px): the
    default wide search (90 px) finds them all at once; a 30 px one does not, and the
    whole-image search then finds the target (searched first) once it has been lost for
    ``full_search_after`` ticks."""
    centres = np.array([[-0.25, -0.15, 1.4], [0.2, -0.2, 1.4], [0.25, 0.15, 1.4], [-0.2, 0.2, 1.4], [0.0, 0.05, 1.4]])
    markers = [facing_marker(c, kind="target" if k == 0 else "landmark", index=k) for k, c in enumerate(centres)]
    T2 = pose([0.0, 0.0, 0.0], [50.0 * 1.4 / F, 0.0, 0.0])  # the camera moves right: the image 50 px left
    uv1, uv2 = project(np.eye(4), centres), project(T2, centres)
    np.testing.assert_allclose(uv1 - uv2, np.tile([50.0, 0.0], (5, 1)), atol=1e-9)
    first = to_gray(plain_renderer.render(np.eye(4), markers))
    trk = StereoFeatureTracker(first, uv1, TrackerConfig().with_(**changes))
    moved = to_gray(plain_renderer.render(T2, markers))
    found = None
    for tick in range(1, 9):
        uv, ok = trk.track(moved)
        if ok.any():
            found = tick
            break
    assert found == first_found
    assert ok[0] and np.abs(uv[0] - uv2[0]).max() < 0.2
    assert ok.all() == (changes == {})  # the wide search finds all; the whole-image one a feature per tick
