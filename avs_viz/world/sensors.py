"""The cameras as sensors: what the vision front end reports, from the world's truth.

``GeometricVision`` is an ideal tracker (true projection plus Gaussian pixel noise);
``RenderVision`` renders both images and hands them to the template trackers
(:mod:`avs_viz.tracker`), which see pixels only, as the paper's tracking module did.

Both see through the lens (``distortion_k1``: the world's projections are distorted, the
rendered images remapped) and over the exposure (``exposure_s``): geometric vision projects
the scene at the exposure's midpoint, render vision averages ``World.EXPOSURE_SUBFRAMES``
renders over it (motion blur in the images the trackers match).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..interface import TrackedFeatures
from ..tracker import StereoFeatureTracker, TrackerConfig, to_gray
from .render import SceneRenderer
from .world import World


def tracked_features(uv_l: np.ndarray, ok_l: np.ndarray, uv_r: np.ndarray, ok_r: np.ndarray) -> TrackedFeatures:
    """What two trackers of the target (row 0) and the landmarks (rows 1...) found, as the
    controller's :class:`TrackedFeatures` (copies): a feature counts where both images have it."""
    return TrackedFeatures(
        uv_l[0].copy(),
        uv_r[0].copy(),
        bool(ok_l[0] and ok_r[0]),
        uv_l[1:].copy(),
        uv_r[1:].copy(),
        (ok_l[1:] & ok_r[1:]).copy(),
    )


def _with_noise(uv: np.ndarray, noise_px: float, rng: np.random.Generator) -> np.ndarray:
    """A copy of ``uv`` with Gaussian pixel noise of ``noise_px`` [px] added."""
    if noise_px <= 0:
        return np.array(uv, dtype=float)
    return uv + rng.normal(0.0, noise_px, np.shape(uv))


class GeometricVision:
    """An ideal tracker: true projection plus Gaussian pixel noise; lost outside the image."""

    kind = "geometric"

    def __init__(self, world: World, noise_px: float, rng: np.random.Generator):
        self.world, self.noise_px, self.rng = world, float(noise_px), rng
        self.images: tuple[np.ndarray, np.ndarray] | None = None

    def _noisy(self, uv: np.ndarray) -> np.ndarray:
        return _with_noise(uv, self.noise_px, self.rng)

    def calibration_points(self, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Marks seen by both cameras at the current pose: landmarks and calibration marks,
        (K, 2) each [px], with the pixel noise (drawn from ``rng``, default the vision's own)."""
        p = self.world.project()
        ok_l = np.concatenate([p.landmarks_visible, p.calibration_visible])
        left = np.vstack([p.landmarks_left, p.calibration_left])[ok_l]
        right = np.vstack([p.landmarks_right, p.calibration_right])[ok_l]
        rng = self.rng if rng is None else rng
        return _with_noise(left, self.noise_px, rng), _with_noise(right, self.noise_px, rng)

    def measure(self) -> TrackedFeatures:
        w = self.world
        if w.config.exposure_s > 0.0:  # the scene at the exposure's midpoint
            q, target = w.exposure_state(1)
            p = w.project(q[0], target[0], calibration=False)
        else:
            p = w.project(calibration=False)
        t_hidden, lm_hidden = self.world.hidden_masks()
        t_ok = p.target_visible and not t_hidden
        lm_ok = p.landmarks_visible & ~lm_hidden
        # one draw for all (the same numbers, in the same order, as one draw per array)
        n_lm = len(lm_ok)
        uv = self._noisy(
            np.concatenate([p.target_left, p.target_right, p.landmarks_left.ravel(), p.landmarks_right.ravel()])
        )
        tl, tr = uv[0:2], uv[2:4]
        ll, lr = uv[4 : 4 + 2 * n_lm].reshape(n_lm, 2), uv[4 + 2 * n_lm :].reshape(n_lm, 2)
        if not t_ok:  # a tracker that does not see the target reports no position
            tl[:] = tr[:] = np.nan
        ll[~lm_ok] = np.nan
        lr[~lm_ok] = np.nan
        return TrackedFeatures(tl, tr, bool(t_ok), ll, lr, lm_ok)


class RenderVision:
    """Rendered images and template tracking, as the paper's tracking module did.

    The trackers start at the operator's selection (the paper: "all reference markers and
    the target are prespecified by the programmer"): here the marks' positions in the
    first frame. From then on they see only images. ``tracker`` sets their search radii,
    scores and delays (:class:`~avs_viz.tracker.TrackerConfig`; default: its defaults).
    """

    kind = "render"

    def __init__(
        self,
        world: World,
        noise_px: float,
        rng: np.random.Generator,
        seed: int,
        camera_thread: bool = True,
        tracker: TrackerConfig | None = None,
    ):
        self.world, self.noise_px, self.rng = world, float(noise_px), rng
        self.tracker_config = TrackerConfig() if tracker is None else tracker
        #: render and track the right camera on a second thread (results are the same either way)
        self.camera_thread = bool(camera_thread)
        self._pool: ThreadPoolExecutor | None = None
        # grey images: what the tracker works on (the demo renders colour for display)
        self.renderer = SceneRenderer(
            world.camera, world.background_plane(), seed=seed, image_noise_gray=world.config.image_noise_gray, gray=True
        )
        self._landmark_markers = world.static_markers()
        self.images = self.render()
        gl, gr = (to_gray(im) for im in self.images)
        p = world.project()
        self.left = StereoFeatureTracker(gl, np.vstack([p.target_left[None], p.landmarks_left]), self.tracker_config)
        self.right = StereoFeatureTracker(gr, np.vstack([p.target_right[None], p.landmarks_right]), self.tracker_config)
        # the calibration's own trackers: templates of the landmarks and calibration marks cut
        # from the first (whole) images, then followed from pose to pose by calibration_points()
        c = self.tracker_config
        self._calib = (c.near_tracker(c.calibration_radius), c.near_tracker(c.calibration_radius))
        self._calib[0].init(gl, np.vstack([self.left.uv[1:], p.calibration_left[p.calibration_visible]]))
        self._calib[1].init(gr, np.vstack([self.right.uv[1:], p.calibration_right[p.calibration_visible]]))

    def _scene(self) -> tuple[list, tuple[np.ndarray, np.ndarray]]:
        """The markers in view now and the two camera poses."""
        return self.world.scene_markers(self._landmark_markers), self.world.camera_poses()

    def render(self, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Both whole images at the current pose, their image noise drawn from ``rng`` (default
        the vision's own)."""
        rng = self.rng if rng is None else rng
        markers, (T_l, T_r) = self._scene()
        r, k1 = self.renderer, self.world.config.distortion_k1
        if k1 == 0.0:
            return (r.render(T_l, markers, rng), r.render(T_r, markers, rng))
        views = r.views((T_l, T_r), markers)
        return tuple(r.exposed([v], k1, r.draw_noise(rng)) for v in views)

    def _exposure_views(self, markers: list) -> tuple[list, list] | None:
        """The left and right views at the exposure's sub-frames (the arm's pose from the plant,
        the target from its path); ``None`` without exposure."""
        w = self.world
        if w.config.exposure_s <= 0.0:
            return None
        qs, targets = w.exposure_state(w.EXPOSURE_SUBFRAMES)
        poses = [T for q in qs for T in w._pose(q)[1]]  # left, right of each sub-frame
        it = [i for i, m in enumerate(markers) if m.kind == "target"]
        moved = (it[0], np.repeat(targets, 2, axis=0)) if it else None
        views = self.renderer.views(poses, markers, moved)  # all sub-frames' geometry in one pass
        return views[0::2], views[1::2]

    def calibration_points(self, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Landmarks and calibration marks found in both images of a fresh whole frame at the
        current pose, (K, 2) each [px], with the pixel noise.

        The calibration's own trackers (templates from the first frame, as the operator
        selected the marks) search within ``calibration_radius`` of where they last found each
        mark, so a call per pose follows the marks as the arm explores. A mark not found in
        both images is left out of this view. The frame's image noise and the pixel noise are
        drawn from ``rng`` (default the vision's own). Costs one whole render of both images.
        """
        rng = self.rng if rng is None else rng
        gl, gr = (to_gray(im) for im in self.render(rng))
        rl, rr = self._calib[0].track(gl), self._calib[1].track(gr)
        ok = rl.ok & rr.ok
        return _with_noise(rl.uv[ok], self.noise_px, rng), _with_noise(rr.uv[ok], self.noise_px, rng)

    def _noisy(self, uv: np.ndarray) -> np.ndarray:
        return _with_noise(uv, self.noise_px, self.rng)

    def measure(self) -> TrackedFeatures:
        """Render and track both images, the right one on a second thread (``camera_thread``).

        Only the trackers' search windows are rendered (the whole image's pixels, see
        :meth:`SceneRenderer.draw` and, over an exposure or through a lens,
        :meth:`SceneRenderer.exposed`; ``images`` then holds them on a plain ground): the near
        windows, then a lost feature's wide windows; the whole image only for a whole-image
        search. OpenCV
        releases the GIL in its rendering and matching calls, so the two cameras run side by
        side. The random draws stay in their sequential order (left image noise, right image
        noise, then the pixel noise of both), so a run is the same with or without the thread.
        """
        markers, poses = self._scene()
        r = self.renderer
        # the views (and the shared state drawing reads, built here: the threads only read it)
        exposure = self._exposure_views(markers)
        view_l, view_r = r.views(poses, markers) if exposure is None else exposure
        noise = (r.draw_noise(self.rng), r.draw_noise(self.rng))
        k1 = self.world.config.distortion_k1
        if exposure is None and k1 != 0.0:  # through the lens
            view_l, view_r = [view_l], [view_r]

        size = (self.world.camera.width, self.world.camera.height)

        def side(view, offset, tracker):
            # only the near search windows are drawn, unless a feature is lost
            if isinstance(view, list):  # over the exposure, through the lens
                drawn = [r.exposed(view, k1, offset, tracker.windows(size))]
            else:
                drawn = [r.draw(view, offset, tracker.windows(size))]

            def full_image(windows=None):  # the wide searches' windows, or the whole image
                if isinstance(view, list):
                    drawn.append(r.exposed(view, k1, offset, windows))
                else:
                    drawn.append(r.draw(view, offset, windows))
                return drawn[-1]

            result = tracker.track(drawn[0], full_image)
            return drawn[-1], result

        if self.camera_thread:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="avs-right-camera")
            right = self._pool.submit(side, view_r, noise[1], self.right)
            img_l, (uv_l, ok_l) = side(view_l, noise[0], self.left)
            img_r, (uv_r, ok_r) = right.result()
        else:
            img_l, (uv_l, ok_l) = side(view_l, noise[0], self.left)
            img_r, (uv_r, ok_r) = side(view_r, noise[1], self.right)
        self.images = (img_l, img_r)
        return tracked_features(self._noisy(uv_l), ok_l, self._noisy(uv_r), ok_r)

    def close(self) -> None:
        """Stop the second camera's thread (it also ends with the interpreter)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __getstate__(self):  # copies (the bench's) do not share the thread
        state = self.__dict__.copy()
        state["_pool"] = None
        return state
