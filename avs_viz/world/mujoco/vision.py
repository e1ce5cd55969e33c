"""Render vision in the MuJoCo world: MuJoCo's images, the project's template trackers.

:class:`MujocoRenderVision` offers what :class:`~avs_viz.world.sensors.RenderVision` offers the
run loop (``measure()``, ``calibration_points()``, ``images``, ``noise_px``) with MuJoCo's
renderer in place of the project's: the trackers (:mod:`avs_viz.tracker`) start at the marks'
true positions in the first frame (the operator's selection) and from then on see only
MuJoCo's pixels. Geometric vision needs nothing new: the project's
:class:`~avs_viz.world.sensors.GeometricVision` reads :meth:`MujocoWorld.project` as it is.
MuJoCo renders whole frames (about the cost of the kinematic renderer's search windows), on
the calling thread: a MuJoCo GL context belongs to one thread.

Through the lens (``distortion_k1``) MuJoCo's pinhole images are remapped as the kinematic
renderer's are (:class:`~avs_viz.world.mujoco.render.StereoRenderer`); over the exposure
(``exposure_s``) :attr:`World.EXPOSURE_SUBFRAMES` renders at the arm's and the target's states of
the exposure's sub-frame times (the joints recorded during the physics) are averaged: that
many renders per image, at their cost.
"""

from __future__ import annotations

import numpy as np

from ...interface import TrackedFeatures
from ...tracker import StereoFeatureTracker, TrackerConfig
from ..sensors import _with_noise, tracked_features
from .render import StereoRenderer
from .world import MujocoWorld


class MujocoRenderVision:
    """MuJoCo's stereo images and template tracking.

    Args:
        world: the MuJoCo world.
        noise_px: Gaussian noise added to each tracked pixel coordinate [px].
        rng: the vision's random generator (image noise, pixel noise).
        tracker: the trackers' search radii and scores (default: :class:`TrackerConfig`'s).
        seed: seeds the sensor noise bank (the run's seed, as the kinematic renderer's).
    """

    kind = "render"

    def __init__(
        self,
        world: MujocoWorld,
        noise_px: float,
        rng: np.random.Generator,
        tracker: TrackerConfig | None = None,
        seed: int = 0,
    ):
        self.world, self.noise_px, self.rng = world, float(noise_px), rng
        self.tracker_config = TrackerConfig() if tracker is None else tracker
        c = world.config
        self.renderer = StereoRenderer(
            world.model, world.scene.camera_ids, c.width, c.height, c.image_noise_gray, seed=seed, camera=world.camera
        )
        self.images = self.render()
        gl, gr = self.images
        p = world.project()
        self.left = StereoFeatureTracker(gl, np.vstack([p.target_left[None], p.landmarks_left]), self.tracker_config)
        self.right = StereoFeatureTracker(gr, np.vstack([p.target_right[None], p.landmarks_right]), self.tracker_config)
        tc = self.tracker_config
        self._calib = (tc.near_tracker(tc.calibration_radius), tc.near_tracker(tc.calibration_radius))
        self._calib[0].init(gl, np.vstack([self.left.uv[1:], p.calibration_left[p.calibration_visible]]))
        self._calib[1].init(gr, np.vstack([self.right.uv[1:], p.calibration_right[p.calibration_visible]]))

    def render(self, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Both grey images at the current state (over the exposure, through the lens), their
        noise drawn from ``rng`` (default the vision's own)."""
        w = self.world
        w.sync_scene()
        c = w.config
        states = w.data
        if c.exposure_s > 0.0:  # the sub-frames: the arm from the physics, the target from its path
            qs, targets = w.exposure_state(w.EXPOSURE_SUBFRAMES)
            states = (w.subframe_data(q, p) for q, p in zip(qs, targets))  # one scratch state, in turn
        return self.renderer.gray(states, self.rng if rng is None else rng, k1=c.distortion_k1)

    def calibration_points(self, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Landmarks and calibration marks found in both images of a fresh frame, (K, 2) each
        [px], with the pixel noise (as :meth:`RenderVision.calibration_points`)."""
        rng = self.rng if rng is None else rng
        gl, gr = self.render(rng)
        rl, rr = self._calib[0].track(gl), self._calib[1].track(gr)
        ok = rl.ok & rr.ok
        return _with_noise(rl.uv[ok], self.noise_px, rng), _with_noise(rr.uv[ok], self.noise_px, rng)

    def measure(self) -> TrackedFeatures:
        """Render and track both images (the target first, then the landmarks)."""
        gl, gr = self.images = self.render()
        uv_l, ok_l = self.left.track(gl)
        uv_r, ok_r = self.right.track(gr)
        noisy = lambda uv: _with_noise(uv, self.noise_px, self.rng)  # left first, as the kinematic vision
        return tracked_features(noisy(uv_l), ok_l, noisy(uv_r), ok_r)

    def close(self) -> None:
        self.renderer.close()
