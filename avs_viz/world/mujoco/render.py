"""MuJoCo's offscreen renderer for the two flange cameras (world side).

``mujoco.Renderer`` returns RGB images with row 0 at the top (it undoes OpenGL's bottom-up
read-back), the pixel ``(u, v)`` centred at image coordinates ``(u, v)`` as OpenCV's, so a
point projected by :func:`~avs_viz.world.mujoco.rig.camera_intrinsics` lands where MuJoCo draws
it (checked in ``tests/test_mujoco_world.py``). The tracker works on grey uint8 images, as the
kinematic renderer's ``gray=True`` gives them (``cv2.COLOR_RGB2GRAY`` of the colour image),
with the same sensor noise: independent Gaussian grey levels, rounded, read from a bank of a
few frames' worth at an offset drawn from the caller's generator (about 0.2 ms an image
instead of 5 ms for fresh draws; deterministic for a seed).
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
        seed: seeds the noise bank.
        noise_frames: the bank's length in frames (>= 2).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        camera_ids,
        width: int,
        height: int,
        image_noise_gray: float = 0.0,
        seed: int = 0,
        noise_frames: int = 4,
    ):
        if not (np.isfinite(image_noise_gray) and image_noise_gray >= 0):
            raise ConfigError(f"image_noise_gray must be >= 0, got {image_noise_gray}")
        self.camera_ids = tuple(int(i) for i in camera_ids)
        if noise_frames < 2:
            raise ConfigError(f"noise_frames must be >= 2, got {noise_frames}")
        self.image_noise_gray = float(image_noise_gray)
        self._renderer = mujoco.Renderer(model, height, width)
        self._bank: tuple[np.ndarray, np.ndarray] | None = None
        if self.image_noise_gray > 0:
            z = np.random.default_rng([seed, 99991]).standard_normal(noise_frames * width * height, dtype=np.float32)
            z = np.clip(np.rint(z * np.float32(self.image_noise_gray)), -255, 255)
            self._bank = (np.maximum(z, 0).astype(np.uint8), np.maximum(-z, 0).astype(np.uint8))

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
            if rng is not None and self._bank is not None:
                self.add_noise(g, rng)
            out.append(g)
        return out[0], out[1]

    def add_noise(self, img: np.ndarray, rng: np.random.Generator) -> None:
        """Add the sensor noise to a grey image in place, from the bank at an offset drawn from ``rng``
        (one of the positive and negative parts is zero per pixel: two saturating adds are exact)."""
        pos, neg = self._bank
        n = img.size
        off = int(rng.integers(0, pos.size - n + 1))
        cv2.add(img, pos[off : off + n].reshape(img.shape), dst=img)
        cv2.subtract(img, neg[off : off + n].reshape(img.shape), dst=img)

    def close(self) -> None:
        """Free the GL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
