"""MuJoCo's offscreen renderer for the two flange cameras (world side).

``mujoco.Renderer`` returns RGB images with row 0 at the top (it undoes OpenGL's bottom-up
read-back), the pixel ``(u, v)`` centred at image coordinates ``(u, v)`` as OpenCV's, so a
point projected by :func:`~avs_viz.world.mujoco.rig.camera_intrinsics` lands where MuJoCo draws
it (checked in ``tests/test_mujoco_world.py``). The tracker works on grey uint8 images, as the
kinematic renderer's ``gray=True`` gives them (``cv2.COLOR_RGB2GRAY`` of the colour image),
with the same sensor noise: independent Gaussian grey levels, rounded, read from a bank of a
few frames' worth at an offset drawn from the caller's generator (about 0.2 ms an image
instead of 5 ms for fresh draws; deterministic for a seed).

Over an exposure the grey images of the sub-frames (:meth:`StereoRenderer.gray` given several
states) are averaged, rounded half up, as the kinematic renderer's ``exposed`` averages its
views. Through a radial lens (``k1``, :mod:`avs_viz.world.lens`) the pinhole image is remapped
with ``cv2.remap``: each distorted output pixel reads the pinhole pixel the lens images there
(:func:`~avs_viz.world.lens.undistort_px`, one map per ``k1``, bilinear). Barrel distortion
(``k1 < 0``) reads pinhole pixels beyond the image's edges, so MuJoCo then renders a wider
pinhole image (the same focal length and optical axis, a margin on every side) by setting
the OpenGL frustum of MuJoCo's scene camera to it after ``update_scene``; beyond the lens's
fold a pixel is black. The order is the kinematic renderer's: sub-frames averaged, then the
lens, then the sensor noise.
"""

from __future__ import annotations

import cv2
import mujoco
import numpy as np

from ...errors import ConfigError
from ..camera import PinholeCamera
from ..lens import undistort_px


class StereoRenderer:
    """Images of the left and right MuJoCo cameras.

    Args:
        model: the compiled scene (its offscreen buffer at least ``width x height``).
        camera_ids: the two cameras' ids.
        width, height: image size [px].
        image_noise_gray: standard deviation of the sensor noise [grey levels] (0: none).
        seed: seeds the noise bank.
        noise_frames: the bank's length in frames (>= 2).
        camera: the cameras' pinhole model (the truth's, read back from the model): the lens's
            maps need it; ``None``: no lens distortion can be asked for.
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
        camera: PinholeCamera | None = None,
    ):
        if not (np.isfinite(image_noise_gray) and image_noise_gray >= 0):
            raise ConfigError(f"image_noise_gray must be >= 0, got {image_noise_gray}")
        self.camera_ids = tuple(int(i) for i in camera_ids)
        if noise_frames < 2:
            raise ConfigError(f"noise_frames must be >= 2, got {noise_frames}")
        self.image_noise_gray = float(image_noise_gray)
        self.model, self.size, self.camera = model, (int(width), int(height)), camera
        self._renderer = mujoco.Renderer(model, height, width)
        self._lens: tuple | None = None  # (k1, map_x, map_y, margin (mx, my), renderer or None)
        self._bank: tuple[np.ndarray, np.ndarray] | None = None
        if self.image_noise_gray > 0:
            z = np.random.default_rng([seed, 99991]).standard_normal(noise_frames * width * height, dtype=np.float32)
            z = np.clip(np.rint(z * np.float32(self.image_noise_gray)), -255, 255)
            self._bank = (np.maximum(z, 0).astype(np.uint8), np.maximum(-z, 0).astype(np.uint8))

    def rgb(self, data: mujoco.MjData, camera_id: int) -> np.ndarray:
        """The colour image (H, W, 3) uint8 RGB of one camera, a new array (a pinhole image)."""
        r = self._renderer
        r.update_scene(data, camera=camera_id)
        return r.render().copy()

    def _lens_for(self, k1: float) -> tuple:
        """The remap of lens ``k1`` (cached for the last ``k1``): ``(k1, map_x, map_y, margin,
        renderer)``, the maps in the coordinates of the (wider, by ``margin`` px on each side)
        pinhole image ``renderer`` draws (``None``: the plain renderer, no margin)."""
        if self._lens is not None and self._lens[0] == k1:
            return self._lens
        if self.camera is None:
            raise ConfigError("lens distortion needs the cameras' pinhole model")
        cam, (W, H) = self.camera, self.size
        c = np.asarray(cam._fcc[3], dtype=float)
        grid = np.stack(np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float)), axis=-1)  # (H, W, 2)
        src = undistort_px(grid, cam.f, c, k1)  # the pinhole pixel each distorted pixel reads
        ok = np.isfinite(src).all(axis=-1)
        margin = (0, 0)
        if ok.any():
            lo, hi = src[ok].min(axis=0), src[ok].max(axis=0)
            margin = tuple(int(max(0.0, np.ceil(-lo[i]), np.ceil(hi[i] - (W, H)[i] + 1))) + 2 for i in range(2))
            if max(margin) <= 2:
                margin = (0, 0)
        src = np.where(ok[..., None], src + np.array(margin, dtype=float), -10.0).astype(np.float32)
        old = self._lens
        if old is not None and old[4] is not None:
            old[4].close()
        wide = None
        if margin != (0, 0):
            Wp, Hp = W + 2 * margin[0], H + 2 * margin[1]
            g = self.model.vis.global_
            g.offwidth, g.offheight = max(g.offwidth, Wp), max(g.offheight, Hp)  # read when a renderer is made
            wide = mujoco.Renderer(self.model, Hp, Wp)
        self._lens = (k1, np.ascontiguousarray(src[..., 0]), np.ascontiguousarray(src[..., 1]), margin, wide)
        return self._lens

    def _wide_rgb(self, data: mujoco.MjData, camera_id: int, lens: tuple) -> np.ndarray:
        """The pinhole image of one camera with ``lens``'s margin on every side: MuJoCo's scene
        camera's frustum widened to it (the same focal length and principal point), (H', W', 3)."""
        r, (mx, my) = lens[4], lens[3]
        if r is None:
            return self.rgb(data, camera_id)
        r.update_scene(data, camera=camera_id)
        cam, (W, H) = self.camera, self.size
        f, cx, cy = cam.f, cam._fcc[1] + mx, cam._fcc[2] + my
        Wp, Hp = W + 2 * mx, H + 2 * my
        for gl in r.scene.camera:  # OpenGL's frustum at the near plane, pixel centres at integers
            n = gl.frustum_near
            gl.frustum_center = n * ((Wp - 1) / 2.0 - cx) / f
            gl.frustum_width = n * (Wp / 2.0) / f
            gl.frustum_top = n * (cy + 0.5) / f
            gl.frustum_bottom = -n * (Hp - 0.5 - cy) / f
        return r.render().copy()

    def gray(self, data, rng: np.random.Generator | None = None, k1: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Grey images (H, W) uint8 of both cameras; sensor noise drawn from ``rng`` (``None``: none).

        ``data``: one MuJoCo state, or an iterable of the states of an exposure's sub-frames (taken
        one at a time, both cameras rendered from each before the next: they may be one scratch
        state set in turn), their grey images averaged (rounded half up). ``k1``: the lens's
        radial distortion (0: none)."""
        lens = None if k1 == 0.0 else self._lens_for(k1)
        acc: list | None = None
        n = 0
        for d in [data] if isinstance(data, mujoco.MjData) else data:
            subs = [
                cv2.cvtColor(self.rgb(d, cam) if lens is None else self._wide_rgb(d, cam, lens), cv2.COLOR_RGB2GRAY)
                for cam in self.camera_ids
            ]
            if acc is None:
                acc = subs
            else:  # the sum, in integers
                if n == 1:
                    acc = [a.astype(np.uint16) for a in acc]
                for a, g in zip(acc, subs):
                    a += g
            n += 1
        if acc is None:
            raise ConfigError("no state to render")
        out = []
        for g in acc:
            if n > 1:  # the mean, rounded half up (as the kinematic renderer's)
                g += n // 2
                g //= n
                g = g.astype(np.uint8)
            if lens is not None:
                g = cv2.remap(g, lens[1], lens[2], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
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
        """Free the GL contexts."""
        if self._lens is not None and self._lens[4] is not None:
            self._lens[4].close()
        self._lens = None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
