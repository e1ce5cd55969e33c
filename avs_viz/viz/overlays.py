"""The camera images the demo shows: both views rendered at half size, with the tracking overlays.

Geometric vision has no images, and render vision's tracker works on full-size grey ones;
the display gets colour renders of the same views at the shown (half) resolution, about 4x
cheaper than full size. What is drawn as *tracked* (the target box, the landmarks, the
predicted VSTIF) comes from the measurements and the controller; the true VSTIF is labelled
as truth. No viser here: :class:`CameraImages` returns RGB arrays.

In the MuJoCo world (render vision) the images shown are MuJoCo's own, the ones the tracker
saw (``sim.world.images()``: whole frames, copied between ticks on the control thread, which
owns MuJoCo's GL context), shrunk to half size; with geometric vision MuJoCo renders nothing
and the project's renderer draws the view at MuJoCo's camera poses.

Drawing is split in two so that it can run off the control thread: :meth:`CameraImages.snapshot`
copies, between ticks, what a frame needs (camera poses, markers, the overlays' points);
:meth:`CameraImages.draw` renders and draws from that copy alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..world.camera import PinholeCamera
from ..world.render import SceneRenderer

_GREEN, _CYAN, _ORANGE, _RED, _GREY = (60, 220, 60), (230, 220, 40), (40, 150, 255), (40, 40, 235), (150, 150, 150)
_YELLOW, _LOST, _MAGENTA, _WHITE = (0, 230, 255), (40, 40, 255), (230, 40, 230), (255, 255, 255)  # BGR


@dataclass(frozen=True)
class Frame:
    """What one pair of images shows, copied between ticks (the simulation moves on meanwhile).

    Pixel coordinates are of the full-size images ``[x_l, y_l, x_r, y_r]`` [px].
    """

    T_world_cam: tuple[np.ndarray, np.ndarray]  # (4, 4) each
    markers: tuple  # markers in view (occluded ones left out, the moving one moved)
    x_od: np.ndarray  # (4,) desired feature
    landmarks: tuple[np.ndarray, np.ndarray] | None  # measured landmarks, (n, 2) per image
    landmarks_ok: np.ndarray | None  # (n,) tracked
    rejected: np.ndarray | None  # (n,) rejected as not stationary
    left_out: np.ndarray | None  # (n,) left out of this tick's transition fit (extended mode)
    x_meas: np.ndarray | None  # (4,) tracked target
    x_prime: np.ndarray | None  # (4,) predicted VSTIF
    x_prime_true: np.ndarray | None  # (4,) true VSTIF (truth)
    target_ok: bool
    box_half_px: float  # half side of the nominal target box, full-size [px]
    images: tuple[np.ndarray, np.ndarray] | None = None  # the world's own images (MuJoCo's), full-size


def _finite(uv) -> bool:
    return uv is not None and bool(np.all(np.isfinite(uv)))


class CameraImages:
    """Half-size RGB images of both cameras with the tracking overlays.

    Args:
        camera: the full-size camera model (the shown images are half its size).
        background: the world's background plane.
        seed: the renderer's texture seed.
        image_noise_gray: sensor noise [grey levels].
    """

    def __init__(self, camera: PinholeCamera, background, seed: int, image_noise_gray: float):
        self.size = (camera.width // 2, camera.height // 2)  # shown size (w, h)
        self.k = self.size[0] / camera.width
        half = PinholeCamera(
            f=camera.f / 2,
            width=self.size[0],
            height=self.size[1],
            cx=None if camera.cx is None else (camera.cx + 0.5) / 2 - 0.5,
            cy=None if camera.cy is None else (camera.cy + 0.5) / 2 - 0.5,
        )
        self._renderer = SceneRenderer(
            half, background, seed=seed, image_noise_gray=image_noise_gray, background_size=(1024, 768)
        )
        self._rng = np.random.default_rng([seed, 4242])
        self._static: tuple = (None, [])

    def snapshot(self, sim, rec) -> Frame:
        """Copy what the next pair of images shows from simulation ``sim`` and its last tick ``rec``."""
        w, ctrl, m = sim.world.truth, sim.controller, sim.last_observation
        if self._static[0] is not w:  # the same marker objects each time: the renderer caches their geometry
            self._static = (w, list(w.static_markers()))
        lm = ok = rejected = left_out = None
        if m is not None:
            lm = (np.array(m.landmarks_left, dtype=float), np.array(m.landmarks_right, dtype=float))
            ok = np.array(m.landmarks_ok, dtype=bool)
            st = ctrl.status
            n = len(ok)
            rejected = np.zeros(n, bool) if st.rejected is None else np.array(st.rejected[:n], dtype=bool)
            left_out = np.zeros(n, bool)
            if st.inliers is not None and ctrl.config.mode == "extended":
                inl = np.asarray(st.inliers, dtype=bool)[:n]
                left_out[: len(inl)] = ~inl
        wc = sim.run_config.world  # nominal target size on screen, from the configuration
        images = sim.world.images() if wc.engine == "mujoco" else None  # copies, taken on this thread
        return Frame(
            T_world_cam=w.camera_poses(),
            markers=tuple(w.scene_markers(self._static[1])),
            x_od=np.array(ctrl.x_od, dtype=float),
            landmarks=lm,
            landmarks_ok=ok,
            rejected=rejected,
            left_out=left_out,
            x_meas=None if rec is None else np.array(rec.x_meas, dtype=float),
            x_prime=None if rec is None or rec.x_prime is None else np.array(rec.x_prime, dtype=float),
            x_prime_true=None if rec is None else np.array(rec.x_prime_true, dtype=float),
            target_ok=True if rec is None else bool(rec.target_ok),
            box_half_px=0.5 * wc.focal_px * wc.target_size / wc.target_distance,
            images=images,
        )

    def draw(self, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        """Render both views of ``frame`` (or take the world's own images) and draw its
        overlays; two RGB images, (h, w, 3) uint8."""
        if frame.images is not None:
            return tuple(
                self._overlay(self._shown(im), frame, side, source="MuJoCo") for side, im in enumerate(frame.images)
            )
        return tuple(
            self._overlay(self._renderer.render(T, frame.markers, self._rng), frame, side)
            for side, T in enumerate(frame.T_world_cam)
        )

    def _shown(self, im: np.ndarray) -> np.ndarray:
        """A full-size image of the world (grey or RGB) as a BGR image of the shown size."""
        bgr = cv2.cvtColor(im, cv2.COLOR_GRAY2BGR) if im.ndim == 2 else cv2.cvtColor(im, cv2.COLOR_RGB2BGR)
        return cv2.resize(bgr, self.size, interpolation=cv2.INTER_AREA)

    def _overlay(self, img: np.ndarray, f: Frame, side: int, source: str = "") -> np.ndarray:
        """The overlays of camera ``side`` (0 left, 1 right) on its (BGR) render; returns RGB.
        ``source``: who made the image, written beside the camera's name."""
        k, i = self.k, 2 * side
        out = img.copy() if img.shape[1] == self.size[0] else cv2.resize(img, self.size, interpolation=cv2.INTER_AREA)
        aa = cv2.LINE_AA

        def pt(uv) -> tuple[int, int]:
            return int(round(k * uv[0])), int(round(k * uv[1]))

        cv2.drawMarker(out, pt(f.x_od[i : i + 2]), _GREEN, cv2.MARKER_CROSS, 18, 1, aa)  # desired x_od
        if f.landmarks is not None:  # tracked landmarks (measured)
            for uv, ok, rej, lo in zip(f.landmarks[side], f.landmarks_ok, f.rejected, f.left_out):
                if not _finite(uv):
                    continue
                if rej:  # rejected as not stationary
                    cv2.drawMarker(out, pt(uv), _RED, cv2.MARKER_TILTED_CROSS, 12, 2, aa)
                elif not ok:  # lost
                    cv2.drawMarker(out, pt(uv), _GREY, cv2.MARKER_TILTED_CROSS, 8, 1, aa)
                else:  # in this fit (cyan) or left out of it (orange)
                    cv2.circle(out, pt(uv), 5, _ORANGE if lo else _CYAN, 1, aa)
        if f.x_prime_true is not None and _finite(f.x_prime_true[i : i + 2]):  # true VSTIF (truth): white plus
            cv2.drawMarker(out, pt(f.x_prime_true[i : i + 2]), _WHITE, cv2.MARKER_CROSS, 8, 1, aa)
        if f.x_prime is not None and _finite(f.x_prime[i : i + 2]):  # predicted VSTIF: magenta ring
            cv2.circle(out, pt(f.x_prime[i : i + 2]), 7, _MAGENTA, 2, aa)
        if f.x_meas is not None and _finite(f.x_meas[i : i + 2]):  # tracked box: yellow, red when lost
            c, half = pt(f.x_meas[i : i + 2]), max(4, int(round(k * f.box_half_px)) + 3)
            cv2.rectangle(
                out, (c[0] - half, c[1] - half), (c[0] + half, c[1] + half), _YELLOW if f.target_ok else _LOST, 2, aa
            )
        if not f.target_ok:
            cv2.putText(out, "TARGET LOST", (8, out.shape[0] - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.6, _LOST, 2, aa)
        name = ("left", "right")[side] + (f" ({source})" if source else "")
        cv2.putText(out, name, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, _WHITE, 1, aa)
        return cv2.cvtColor(out, cv2.COLOR_BGR2RGB)
