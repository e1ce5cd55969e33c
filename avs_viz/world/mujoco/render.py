"""MuJoCo's offscreen renderer for the two flange cameras (world side).

``mujoco.Renderer`` returns RGB images with row 0 at the top (it undoes OpenGL's bottom-up
read-back), the pixel ``(u, v)`` centred at image coordinates ``(u, v)`` as OpenCV's, so a
point projected by :func:`~avs_viz.world.mujoco.rig.camera_intrinsics` lands where MuJoCo draws
it (checked in ``tests/test_mujoco_world.py``). The tracker works on grey uint8 images, as the
kinematic renderer's ``gray=True`` gives them (``cv2.COLOR_RGB2GRAY`` of the colour image),
with the same kind of sensor noise: independent Gaussian grey levels, rounded.
"""

from __future__ import annotations

import cv2
import mujoco
import numpy as np

from ...errors import ConfigError


class StereoRenderer:
    """Images of the left and right MuJoCo cameras.

    Args:
        model: the compiled scene (its offscreen buffer at least ``width x height``).
        camera_ids: the two cameras' ids.
        width, height: image size [px].
        image_noise_gray: standard deviation of the sensor noise [grey levels] (0: none).
    """

    def __init__(self, model: mujoco.MjModel, camera_ids, width: int, height: int, image_noise_gray: float = 0.0):
        if not (np.isfinite(image_noise_gray) and image_noise_gray >= 0):
            raise ConfigError(f"image_noise_gray must be >= 0, got {image_noise_gray}")
        self.camera_ids = tuple(int(i) for i in camera_ids)
        self.image_noise_gray = float(image_noise_gray)
        self._renderer = mujoco.Renderer(model, height, width)

    def rgb(self, data: mujoco.MjData, camera_id: int) -> np.ndarray:
        """The colour image (H, W, 3) uint8 RGB of one camera, a new array."""
        r = self._renderer
        r.update_scene(data, camera=camera_id)
        return r.render().copy()

    def gray(self, data: mujoco.MjData, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Grey images (H, W) uint8 of both cameras; sensor noise drawn from ``rng`` (``None``: none)."""
        out = []
        for cam in self.camera_ids:
            g = cv2.cvtColor(self.rgb(data, cam), cv2.COLOR_RGB2GRAY)
            if rng is not None and self.image_noise_gray > 0:
                noise = rng.standard_normal(g.shape, dtype=np.float32) * np.float32(self.image_noise_gray)
                g = np.clip(np.rint(g + noise), 0, 255).astype(np.uint8)
            out.append(g)
        return out[0], out[1]

    def close(self) -> None:
        """Free the GL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
