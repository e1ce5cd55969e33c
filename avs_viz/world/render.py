"""OpenCV renderer of one camera image of the simulated scene (world side: knows the truth).

The scene is a set of planar square markers (landmarks, calibration marks, the target) in
front of a large textured background plane. Each camera image is built from

1. one ``cv2.warpPerspective`` of a cluttered background texture through the
   plane-induced homography ``H = K [R r_x, R r_y, R p + t] A`` (pixels not covered get a
   plain colour),
2. one small ``cv2.warpPerspective`` per visible marker into its bounding box only, far to
   near (painter's order), from the smallest level of a mip pyramid at least as large as
   the marker on screen (so bilinear sampling minifies by less than 2; the levels are
   pre-blurred against aliasing). ``BORDER_TRANSPARENT`` makes the warp composite in place
   with the bilinearly warped coverage of the texture square as alpha: anti-aliased edges,
   exactly the premultiplied-alpha blend with a warped mask (checked in the tests),
3. Gaussian sensor noise taken from a pre-computed noise bank (:mod:`~avs_viz.world.noise`) at an offset drawn from the
   caller's ``numpy.random.Generator`` (deterministic for a seed, ~0.1 ms per image).

The geometry of both (the plane's homography and mip level, each marker's box, level and
homography) is computed for all cameras of a tick in two vectorised numpy passes
(:func:`background_geometry` and :func:`marker_geometry`); only the warps are per image.

Pixel convention (the one of OpenCV and of :meth:`PinholeCamera.project`): the pixel with
integer indices ``(u, v)`` has its centre at image coordinates ``(u, v)``. A texture of
``S x S`` pixels covers ``[-0.5, S - 0.5]^2`` and its centre is at ``((S-1)/2, (S-1)/2)``.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from ..errors import ConfigError
from .camera import PinholeCamera
from .homography import background_geometry, marker_geometry, texture_to_plane
from .lens import undistort_px
from .markers import BackgroundPlane, Marker
from .noise import NoiseBank
from .textures import MarkerTextures, clutter_texture

_NEAR = 0.01  # [m] markers with a corner closer than this to the camera plane are skipped


def _disjoint(rects, width: int, height: int) -> list[tuple[int, int, int, int]]:
    """Rectangles ``(x0, y0, x1, y1)`` clipped to the image and merged until none overlap
    (overlapping ones become their bounding box): every pixel of the input is covered once."""
    out: list[list[int]] = []
    for x0, y0, x1, y1 in rects:
        r = [max(int(x0), 0), max(int(y0), 0), min(int(x1), width), min(int(y1), height)]
        if r[2] <= r[0] or r[3] <= r[1]:
            continue
        merged = True
        while merged:
            merged = False
            for o in out:
                if r[0] < o[2] and o[0] < r[2] and r[1] < o[3] and o[1] < r[3]:
                    out.remove(o)
                    r = [min(r[0], o[0]), min(r[1], o[1]), max(r[2], o[2]), max(r[3], o[3])]
                    merged = True
                    break
        out.append(r)
    return [tuple(r) for r in out]


def _gray_readonly(bgr: np.ndarray) -> np.ndarray:
    g = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    g.setflags(write=False)
    return g


class SceneRenderer:
    """Renders the image of one pinhole camera (BGR uint8, or grey uint8 with ``gray=True``).

    Args:
        camera: intrinsics and image size.
        background_plane: the cluttered plane behind the scene (a :class:`BackgroundPlane`
            or a tuple ``(point, normal, up, width_m, height_m)``); ``None``: plain colour.
        seed: seeds the textures and the noise bank.
        image_noise_gray: standard deviation of the additive Gaussian noise [grey levels],
            independent per pixel (the same in the three channels of a colour image, so
            its grey image carries exactly this noise), rounded to integers.
        texture_dir: optional folder of marker PNGs (see :class:`MarkerTextures`).
        plain_color: BGR of pixels that no surface covers.
        background_size: (width, height) [px] of the background texture.
        background_downscale: 1, 2 or 4: the background is warped at ``1/downscale`` of the
            image resolution and enlarged bilinearly (a defocused background, ~40 % cheaper
            at 2); markers are always drawn at full resolution.
        noise_frames: noise bank length in frames; the bank offset drawn per image is
            uniform over ``noise_frames - 1`` frames' worth of samples.
        gray: render single-channel grey images (``cv2.COLOR_BGR2GRAY`` of the colour
            textures), what a template tracker works on: a third of the pixels to warp and
            to add noise to, and no conversion afterwards.
    """

    def __init__(
        self,
        camera: PinholeCamera,
        background_plane: BackgroundPlane | tuple | None = None,
        seed: int = 0,
        image_noise_gray: float = 2.0,
        texture_dir: str | Path | None = None,
        plain_color: tuple[int, int, int] = (95, 100, 105),
        background_size: tuple[int, int] = (2048, 1536),
        background_downscale: int = 1,
        noise_frames: int = 4,
        gray: bool = False,
    ):
        #: the sensor noise (:class:`~avs_viz.world.noise.NoiseBank`)
        self.noise = NoiseBank((camera.width, camera.height), 1 if gray else 3, image_noise_gray, seed, noise_frames)
        if background_downscale not in (1, 2, 4):
            raise ConfigError(f"background_downscale must be 1, 2 or 4, got {background_downscale}")
        if camera.width % background_downscale or camera.height % background_downscale:
            raise ConfigError("the image size must be divisible by background_downscale")
        if background_plane is not None and not isinstance(background_plane, BackgroundPlane):
            background_plane = BackgroundPlane(*background_plane)
        self.camera = camera
        self.background_plane = background_plane
        self.seed = int(seed)
        self.image_noise_gray = float(image_noise_gray)
        self.gray = bool(gray)
        self._channels = 1 if self.gray else 3
        plain = tuple(int(c) for c in plain_color)
        if self.gray:
            plain = (int(cv2.cvtColor(np.array([[plain]], np.uint8), cv2.COLOR_BGR2GRAY)[0, 0]),)
        self.plain_color = plain
        self.background_downscale = int(background_downscale)
        self.textures = MarkerTextures(seed=seed, texture_dir=texture_dir)
        self._K = camera.K
        self._size = (int(camera.width), int(camera.height))
        self._bg_levels = (
            ()
            if background_plane is None
            else clutter_texture(int(background_size[0]), int(background_size[1]), self.seed)
        )
        if self.gray:
            self._bg_levels = tuple(_gray_readonly(lv) for lv in self._bg_levels)
        self._gray_textures: dict[tuple[str, int], list[np.ndarray]] = {}
        self._marker_cache: tuple = ((), None)
        self._bg_consts: tuple | None = None  # (plane, its frame, its corners, D K, A, rhs, level maps L)

    # -- public -----------------------------------------------------------------------

    def render(
        self,
        T_world_cam: np.ndarray,
        markers: Sequence[Marker] = (),
        rng: np.random.Generator | None = None,
        *,
        noise_offset: int | None = None,
    ) -> np.ndarray:
        """Render the camera image.

        Args:
            T_world_cam: camera pose in the world (4, 4).
            markers: the markers to draw. Markers with a corner nearer than 1 cm to the
                camera plane (or behind it), seen from their back, or wholly outside the
                image are skipped; the others are drawn far to near, clipped to the image.
                Passing the same marker objects again reuses their stacked geometry.
            rng: when given (and ``image_noise_gray > 0``), sensor noise is added, drawn
                from it; ``None`` gives the noise-free image.
            noise_offset: the noise drawn beforehand (:meth:`draw_noise`) instead of from
                ``rng``: images rendered on several threads then get the noise they would
                get one after another.

        Returns:
            A new (H, W, 3) uint8 BGR image, (H, W) grey with ``gray=True``.
        """
        view = self.views([T_world_cam], markers)[0]
        if noise_offset is None and rng is not None:
            noise_offset = self.draw_noise(rng)
        return self.draw(view, noise_offset)

    def views(
        self, T_world_cams: Sequence[np.ndarray], markers: Sequence[Marker] = (), moved: tuple | None = None
    ) -> list[tuple]:
        """What :meth:`draw` needs for each camera pose, the markers' geometry computed for
        all cameras at once; it also builds the state drawing shares (the markers' stacked
        geometry and textures, the noise bank), so that draws on several threads only read
        it. A pose that is not a finite (4, 4) matrix raises :class:`ConfigError`.

        ``moved``: ``(i, centres)``, marker ``i`` seen by each camera with its centre at that
        camera's row of ``centres`` (k, 3) [m] (the moving target at each sub-frame of an
        exposure: the views of all sub-frames in one pass, as :meth:`Marker.moved_to` would give)."""
        try:
            T_wc = np.asarray(T_world_cams, dtype=float)
        except (TypeError, ValueError):
            T_wc = np.empty(0)  # ragged or not numbers
        if T_wc.ndim != 3 or T_wc.shape[1:] != (4, 4):
            raise ConfigError("camera poses must be a sequence of (4, 4) matrices")
        if not np.isfinite(T_wc).all():
            raise ConfigError("camera poses must be finite")
        R_cw = T_wc[:, :3, :3].transpose(0, 2, 1)  # (k, 3, 3): world to camera, R^T
        t_cw = (-R_cw @ T_wc[:, :3, 3:])[..., 0]  # (k, 3) [m]: -R^T t
        warps = self._marker_warps(R_cw, t_cw, markers, moved) if len(markers) else [[] for _ in T_wc]
        backgrounds = self._backgrounds(R_cw, t_cw)
        if self.image_noise_gray > 0:
            self.noise.bank()
        return [(R_cw[i], t_cw[i], warps[i], backgrounds[i]) for i in range(len(T_wc))]

    def draw(self, view: tuple, noise_offset: int | None = None, windows=None) -> np.ndarray:
        """The image of one of :meth:`views`, with the sensor noise at ``noise_offset``
        (:meth:`draw_noise`; ``None``: noise-free).

        ``windows``: rectangles ``(x0, y0, x1, y1)`` [px] (e.g. a tracker's search windows):
        only the background and noise inside them are drawn; the rest of the image is left
        plain, with the markers drawn on it. ``None``: the whole image. Inside the windows
        the image is the whole image's: the noise bank is indexed by absolute pixel, and each
        window's background is warped through the homography shifted to its origin, which
        OpenCV inverts with a different rounding: rare pixels of steeply slanted views can
        differ by one grey level (none did in the simulated runs). With the background plane
        partly behind the camera the whole background is drawn: near its horizon the shifted
        homographies are ill-conditioned, and a window could differ by tens of grey levels.
        """
        _, _, warps, background = view
        rects = None
        # Windows only where the shifted homographies are well-conditioned: not at full
        # downscale, and not with the plane partly behind the camera (its horizon crosses
        # the image, where windowed and whole warps can differ by many grey levels).
        if windows is not None and self.background_downscale == 1 and not (background is not None and background[2]):
            rects = _disjoint(windows, *self._size)
        img = self._draw_background(background, rects)
        self._draw_warps(img, warps)
        if noise_offset is not None:
            self.noise.add_at(img, noise_offset, rects)
        return img

    def exposed(
        self, views: Sequence[tuple], k1: float = 0.0, noise_offset: int | None = None, windows=None
    ) -> np.ndarray:
        """The image a camera takes over an exposure and through its lens: the images of
        ``views`` (the scene at the exposure's sub-frame times, :func:`~avs_viz.world.plant.exposure_times`)
        averaged (motion blur: a point moving at ``v`` [px/s] smears over ``v`` times the
        exposure), then distorted by the lens (:meth:`distort`), then the sensor noise at
        ``noise_offset`` (the sensor's, after the optics). Cost: one draw per view and a remap.

        ``windows``: as in :meth:`draw`, only these rectangles ``(x0, y0, x1, y1)`` [px] of the
        result are wanted, and only they are made (:meth:`_exposed_windows`): each view is drawn
        (the background in each rectangle, then every marker meeting one, whole) inside the pinhole
        rectangles the lens maps onto them (:meth:`lens_sources`), the views are averaged there, and
        each window is remapped through its own part of the lens's inverse map; the rest of the
        image is left plain. This is the same image model, not an approximation of it: every
        sub-frame is drawn, and inside the windows the image is the whole image's up to the
        rounding of the background's shifted homographies (see :meth:`draw`; checked open-loop in
        the tests, where none differed). ``None``: the whole image."""
        rects = None if windows is None else _disjoint(windows, *self._size)
        if rects is not None and self._windowable(views):
            img = self._exposed_windows(views, k1, rects)
        else:  # the whole image (with the plane partly behind a camera, its whole background)
            src = None if rects is None else self.lens_sources(rects, k1)
            img = self._mean([self.draw(v, None, src) for v in views])
            img = self.distort(img, k1)
        if noise_offset is not None:
            self.noise.add_at(img, noise_offset, rects)
        return img

    def _windowable(self, views: Sequence[tuple]) -> bool:
        """Whether windows of ``views`` can be drawn on their own: as in :meth:`draw`, not at a
        background downscale and not with the background plane partly behind the camera."""
        return self.background_downscale == 1 and not any(v[3] is not None and v[3][2] for v in views)

    def _exposed_windows(self, views: Sequence[tuple], k1: float, rects: list) -> np.ndarray:
        """:meth:`exposed` inside the disjoint ``rects`` only: every view drawn in the pinhole
        rectangles the lens images onto them (:meth:`_draw_views_in`, one pass for all views), their
        mean there (:meth:`_stack_mean`), and per rectangle a ``cv2.remap`` through the lens's inverse
        map restricted to its pixels (the whole image's map, sliced: each output pixel reads the same
        taps as in the whole image)."""
        src = list(rects) if k1 == 0.0 else self._lens_sources(rects, k1)  # rects: disjoint, clipped
        stack = self._draw_views_in(views, src)  # (V, H, W[, 3]), defined inside src only
        if k1 == 0.0:
            return self._stack_mean(stack, src, self._plain())
        # the remap reads the pinhole image inside src only: no need to fill the rest
        pinhole = self._stack_mean(stack, src, np.empty_like(stack[0]))
        map_x, map_y = self._lens_map(k1)
        out = self._plain()
        plain = self.plain_color
        for x0, y0, x1, y1 in rects:
            cv2.remap(
                pinhole,
                map_x[y0:y1, x0:x1],
                map_y[y0:y1, x0:x1],
                cv2.INTER_LINEAR,
                out[y0:y1, x0:x1],
                cv2.BORDER_CONSTANT,
                plain,
            )
        return out

    def _draw_views_in(self, views: Sequence[tuple], rects: list) -> np.ndarray:
        """Each of :meth:`views` drawn inside ``rects`` (which may overlap) into a new stack
        (V, H, W[, 3]) uint8 whose pixels outside ``rects`` are undefined: per view, the background
        in each rectangle (the homography shifted to its origin), then, far to near, each marker
        whose box meets a rectangle, whole (the whole image's warp, in place): inside the
        rectangles every pixel is composited as in the whole image.

        Which markers meet which rectangles is one vectorised test for all views; only the warps
        are per view, rectangle and marker."""
        V = len(views)
        W, H = self._size
        out = np.empty((V, H, W) if self._channels == 1 else (V, H, W, 3), np.uint8)
        if not rects:
            return out
        R = np.array(rects, dtype=int)  # (m, 4)
        rect_l = R.tolist()
        flat = [w for v in views for w in v[2]]  # every view's warps, view by view, far to near
        drawn: list[list[tuple]] = [[] for _ in views]
        if flat:
            box = np.array([w[3] for w in flat], dtype=int)  # (n, 4)
            lo = np.maximum(R[:, None, :2], box[None, :, :2])  # (m, n, 2)
            meets = (lo < np.minimum(R[:, None, 2:], box[None, :, 2:])).all(axis=2).any(axis=0)  # (n,)
            view_of = np.repeat(np.arange(V), [len(v[2]) for v in views]).tolist()
            for j in np.flatnonzero(meets).tolist():  # far to near within each view
                drawn[view_of[j]].append(flat[j])
        warp, inter = cv2.warpPerspective, cv2.INTER_LINEAR
        transparent, constant = cv2.BORDER_TRANSPARENT, cv2.BORDER_CONSTANT
        plain = self.plain_color
        for v, view in enumerate(views):
            img, background = out[v], view[3]
            if background is not None:
                tex_bg, HL = self._bg_levels[background[0]], background[1]
                bg_h = np.repeat(HL[None], len(R), axis=0)  # [[1, 0, -x0], [0, 1, -y0], [0, 0, 1]] @ HL
                bg_h[:, :2] -= R[:, :2, None] * HL[2]
                for (x0, y0, x1, y1), Hs in zip(rect_l, bg_h):
                    warp(tex_bg, Hs, (x1 - x0, y1 - y0), img[y0:y1, x0:x1], inter, constant, plain)
            else:
                for x0, y0, x1, y1 in rect_l:
                    img[y0:y1, x0:x1] = plain
            for texture, Hm, roi_size, (xa, ya, xb, yb) in drawn[v]:
                warp(texture, Hm, roi_size, img[ya:yb, xa:xb], inter, transparent)
        return out

    @staticmethod
    def _stack_mean(stack: np.ndarray, rects: list, out: np.ndarray) -> np.ndarray:
        """The mean of the images of ``stack`` (V, H, W[, 3]) inside ``rects`` (which may overlap),
        rounded half up, in integers, written into ``out`` (returned); ``out`` is unchanged elsewhere."""
        n = len(stack)
        if n == 1:
            for x0, y0, x1, y1 in rects:
                out[y0:y1, x0:x1] = stack[0, y0:y1, x0:x1]
            return out
        add = np.add.reduce
        for x0, y0, x1, y1 in rects:
            acc = add(stack[:, y0:y1, x0:x1], axis=0, dtype=np.uint16)
            acc += n // 2
            acc //= n
            out[y0:y1, x0:x1] = acc
        return out

    @staticmethod
    def _mean(imgs: list[np.ndarray]) -> np.ndarray:
        """The mean of the whole images ``imgs`` (one each sub-frame), rounded half up, in
        integers (a new image; the one image itself if there is one)."""
        if len(imgs) == 1:
            return imgs[0]
        n = len(imgs)
        acc = imgs[0].astype(np.uint16)
        for im in imgs[1:]:
            acc += im
        acc += n // 2
        acc //= n
        return acc.astype(np.uint8)

    def lens_sources(self, windows, k1: float) -> list[tuple[int, int, int, int]]:
        """The pinhole-image rectangles ``(x0, y0, x1, y1)`` [px], clipped to the image, that a
        radial lens ``k1`` images onto ``windows`` (clipped to the image): what the bilinear remap
        of the windows' pixels reads, from the lens's inverse map (:meth:`_lens_map`) over each
        window, a pixel wider each side (``cv2.remap`` rounds the map to 1/32 px before taking its
        two taps per axis); ``k1 = 0``: the windows themselves.

        Where the map's ``x`` grows along every row and its ``y`` down every column (a lens with
        no fold over the image, checked once per ``k1``), a window's extremes lie on its edges:
        the least ``x`` on its left column, the greatest on its right one, the same for ``y`` on
        its top and bottom rows; these are read for all windows at once (the same bounds as over
        the whole window's pixels)."""
        W, H = self._size
        if k1 == 0.0:
            return [tuple(w) for w in windows]
        return self._lens_sources(_disjoint(windows, W, H), k1)

    def _lens_sources(self, wins: list, k1: float) -> list[tuple[int, int, int, int]]:
        """:meth:`lens_sources` of ``wins``, already disjoint and clipped to the image, ``k1 != 0``."""
        if not wins:
            return []
        W, H = self._size
        map_x, map_y = self._lens_map(k1)
        w = np.array(wins)  # (m, 4)
        if self._lens_monotone:
            x0, y0, x1, y1 = w.T
            steps = np.arange(max(int((w[:, 2:] - w[:, :2]).max()), 1))  # (L,)
            rows = np.minimum(y0[:, None] + steps, y1[:, None] - 1)  # (m, L) each window's rows (repeating its last)
            cols = np.minimum(x0[:, None] + steps, x1[:, None] - 1)  # (m, L) its columns
            lo_x, hi_x = map_x[rows, x0[:, None]].min(axis=1), map_x[rows, x1[:, None] - 1].max(axis=1)
            lo_y, hi_y = map_y[y0[:, None], cols].min(axis=1), map_y[y1[:, None] - 1, cols].max(axis=1)
        else:
            ext = [
                (mx.min(), mx.max(), my.min(), my.max())
                for mx, my in ((map_x[b0:b1, a0:a1], map_y[b0:b1, a0:a1]) for a0, b0, a1, b1 in wins)
            ]
            lo_x, hi_x, lo_y, hi_y = np.array(ext, dtype=float).T
        a0 = np.maximum(np.floor(lo_x).astype(int) - 1, 0)
        a1 = np.minimum(np.ceil(hi_x).astype(int) + 2, W)
        b0 = np.maximum(np.floor(lo_y).astype(int) - 1, 0)
        b1 = np.minimum(np.ceil(hi_y).astype(int) + 2, H)
        keep = (a1 > a0) & (b1 > b0)
        return [tuple(r) for r in np.stack([a0, b0, a1, b1], axis=1)[keep].tolist()]

    def _lens_map(self, k1: float) -> tuple[np.ndarray, np.ndarray]:
        """The lens's inverse map, (H, W) float32 each: the pinhole pixel ``(x, y)`` that
        :func:`~avs_viz.world.lens.undistort_px` gives for each distorted pixel (-10, off the
        image, beyond the lens's fold); cached for the last ``k1``, with ``_lens_monotone``:
        whether the map has no fold, its ``x`` non-decreasing along the rows and its ``y`` down
        the columns (:meth:`lens_sources` then reads window edges only)."""
        cached = getattr(self, "_lens_maps", None)
        if cached is None or cached[0] != k1:
            W, H = self._size
            grid = np.stack(np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float)), axis=-1)  # (H, W, 2)
            K = self._K
            src = undistort_px(grid, float(K[0, 0]), np.array([K[0, 2], K[1, 2]]), k1)
            folded = ~np.isfinite(src).all(axis=-1)
            src = np.where(np.isfinite(src), src, -10.0).astype(np.float32)
            map_x, map_y = np.ascontiguousarray(src[..., 0]), np.ascontiguousarray(src[..., 1])
            self._lens_monotone = bool(
                not folded.any() and (np.diff(map_x, axis=1) >= 0).all() and (np.diff(map_y, axis=0) >= 0).all()
            )
            cached = self._lens_maps = (k1, map_x, map_y)
        return cached[1], cached[2]

    def distort(self, img: np.ndarray, k1: float) -> np.ndarray:
        """The pinhole image ``img`` seen through a radial lens ``k1`` (:mod:`avs_viz.world.lens`):
        ``cv2.remap`` with the maps of :meth:`_lens_map` (each distorted pixel reads the pinhole
        pixel the lens images there; bilinear; beyond the lens's fold or the image: the plain
        colour). ``k1 = 0``: ``img`` itself."""
        if k1 == 0.0:
            return img
        map_x, map_y = self._lens_map(k1)
        return cv2.remap(
            img, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=self.plain_color
        )

    def draw_noise(self, rng: np.random.Generator) -> int:
        """Draw one image's sensor noise from ``rng`` (an offset into the noise bank)."""
        return self.noise.draw(rng)

    def add_noise(self, img: np.ndarray, rng: np.random.Generator) -> None:
        """Add the sensor noise to ``img`` in place; the bank offset is drawn from ``rng``."""
        self.noise.add(img, rng)

    # -- background -------------------------------------------------------------------

    def _plain(self) -> np.ndarray:
        W, H = self._size
        img = np.empty((H, W, 3) if self._channels == 3 else (H, W), np.uint8)
        img[:] = self.plain_color
        return img

    def _render_background(self, R_cw: np.ndarray, t_cw: np.ndarray, rects: list | None = None) -> np.ndarray:
        """The background of one camera (``R_cw`` (3, 3), ``t_cw`` (3,)), in ``rects`` only if given."""
        return self._draw_background(self._backgrounds(np.asarray(R_cw)[None], np.asarray(t_cw)[None])[0], rects)

    def _backgrounds(self, R_cw: np.ndarray, t_cw: np.ndarray) -> list[tuple | None]:
        """Per camera, how the background plane is drawn, ``(level, H (3, 3), behind, n_c,
        p_c)``, or None where it is not seen (see :func:`background_geometry`)."""
        bp = self.background_plane
        if bp is None:
            return [None] * len(R_cw)
        consts = self._bg_consts
        if consts is None or consts[0] is not bp:
            k = self.background_downscale
            # image at 1/k resolution: x_k = (x + 0.5)/k - 0.5
            D = np.array([[1.0 / k, 0.0, 0.5 / k - 0.5], [0.0, 1.0 / k, 0.5 / k - 0.5], [0.0, 0.0, 1.0]])
            h0, w0 = self._bg_levels[0].shape[:2]
            L = np.zeros((len(self._bg_levels), 3, 3))  # level px -> level-0 px: x_0 = (x_l + 0.5) s - 0.5
            for L_l, lv in zip(L, self._bg_levels):
                s = np.array([w0 / lv.shape[1], h0 / lv.shape[0]])
                L_l[[0, 1], [0, 1]], L_l[:2, 2], L_l[2, 2] = s, 0.5 * (s - 1.0), 1.0
            half_axes = np.stack([0.5 * bp.width * bp.right_axis, 0.5 * bp.height * bp.down_axis])  # (2, 3) [m]
            corners = bp.point + np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) @ half_axes  # (4, 3)
            rhs = D @ np.array([self._K[0, 2], self._K[1, 2], 1.0])
            A = texture_to_plane(bp.width, bp.height, w0, h0)
            frame = np.stack([bp.right_axis, bp.down_axis, bp.point, bp.normal])  # (4, 3)
            consts = self._bg_consts = (bp, frame, corners, D @ self._K, A, rhs, L)
        _, frame, corners, DK, A, rhs, L = consts
        seen, level, HL, behind, p_c, n_c = background_geometry(R_cw, t_cw, frame, corners, DK, A, rhs, L, _NEAR)
        return [(int(level[c]), HL[c], bool(behind[c]), n_c[c], p_c[c]) if seen[c] else None for c in range(len(R_cw))]

    def _draw_background(self, background: tuple | None, rects: list | None = None) -> np.ndarray:
        """The background image of one of :meth:`_backgrounds` (plain where not seen), in
        ``rects`` only if given, each warped through the homography shifted to its origin."""
        if background is None:
            return self._plain()
        level, HL, behind, n_c, p_c = background
        W, H = self._size
        k = self.background_downscale
        tex = self._bg_levels[level]
        if rects is None:
            img = cv2.warpPerspective(
                tex,
                HL,
                (W // k, H // k),
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=self.plain_color,
            )
        else:
            img = self._plain()
            origins = np.array(rects, dtype=float)[:, :2]
            shifted = np.repeat(HL[None], len(rects), axis=0)  # [[1, 0, -x0], [0, 1, -y0], [0, 0, 1]] @ HL
            shifted[:, :2] -= origins[:, :, None] * HL[2]
            for (x0, y0, x1, y1), Hs in zip(rects, shifted):
                cv2.warpPerspective(
                    tex,
                    Hs,
                    (x1 - x0, y1 - y0),
                    img[y0:y1, x0:x1],
                    flags=cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT,
                    borderValue=self.plain_color,
                )
        if k > 1:
            img = cv2.resize(img, (W, H), interpolation=cv2.INTER_LINEAR)
        if behind:
            self._mask_behind(img, n_c, p_c)
        return img

    def _mask_behind(self, img: np.ndarray, n_c: np.ndarray, p_c: np.ndarray) -> None:
        """Paint plain the pixels whose ray meets the (partly behind) plane behind the camera.

        The ray ``X = lam K^-1 (u, v, 1)`` meets ``n_c . X = n_c . p_c`` (< 0: the camera is
        on the front side) at ``lam > 0`` iff ``n_c . K^-1 (u, v, 1) < 0``: a half-plane.
        """
        W, H = self._size
        g = np.linalg.inv(self._K).T @ n_c  # g . (u, v, 1) = n_c . K^-1 (u, v, 1)
        rect = np.array([[-0.5, -0.5], [W - 0.5, -0.5], [W - 0.5, H - 0.5], [-0.5, H - 0.5]])
        vals = rect @ g[:2] + g[2]
        bad = []  # the half-plane g . x >= 0 (ray meets the plane behind), clipped to the image
        for i in range(4):
            a, b = rect[i], rect[(i + 1) % 4]
            va, vb = vals[i], vals[(i + 1) % 4]
            if va >= 0:
                bad.append(a)
            if (va >= 0) != (vb >= 0):
                bad.append(a + (b - a) * va / (va - vb))
        if len(bad) >= 3:
            cv2.fillPoly(img, [np.round(np.array(bad)).astype(np.int32)], self.plain_color)

    # -- markers ----------------------------------------------------------------------

    def _stacked(self, markers: Sequence[Marker]) -> tuple:
        """Geometry of ``markers`` stacked into arrays, cached while the same objects come:
        ``points`` (M, 8, 3) (right, down and normal axes, centre, then the four corners [m],
        what :func:`marker_geometry` rotates in one product), sizes (M,) [m], textures."""
        cached, data = self._marker_cache
        if data is not None and len(cached) == len(markers):
            same = list(map(operator.is_, cached, markers))
            if all(same):
                return data
            changed = [i for i, s in enumerate(same) if not s]
            if len(changed) <= 2:
                # the usual tick: the static marks again, only the moving target is new
                points, size, tex = data[0].copy(), data[1].copy(), list(data[2])
                for i in changed:
                    m = markers[i]
                    points[i, :4], points[i, 4:], size[i] = m._frame, m.corners, m.size
                    tex[i] = self._texture_levels(m.kind, m.index)
                data = (points, size, tex)
                self._marker_cache = (tuple(markers), data)
                return data
        points = np.stack([np.concatenate([m._frame, m.corners]) for m in markers])  # (M, 8, 3)
        size = np.array([m.size for m in markers])
        tex = [self._texture_levels(m.kind, m.index) for m in markers]
        data = (points, size, tex)
        self._marker_cache = (tuple(markers), data)
        return data

    def _texture_levels(self, kind: str, index: int) -> list[np.ndarray]:
        """A marker's mip levels in the renderer's channels."""
        if not self.gray:
            return self.textures.levels(kind, index)
        key = (kind, int(index))
        lv = self._gray_textures.get(key)
        if lv is None:
            lv = self._gray_textures[key] = [_gray_readonly(t) for t in self.textures.levels(kind, index)]
        return lv

    def _draw_markers(self, img: np.ndarray, R_cw: np.ndarray, t_cw: np.ndarray, markers: Sequence[Marker]) -> None:
        self._draw_warps(img, self._marker_warps(R_cw[None], t_cw[None], markers)[0])

    def _marker_warps(
        self, R_cw: np.ndarray, t_cw: np.ndarray, markers: Sequence[Marker], moved: tuple | None = None
    ) -> list[list[tuple]]:
        """For each of k cameras (``R_cw`` (k, 3, 3), ``t_cw`` (k, 3)), the warps that draw
        ``markers``, far to near: ``(texture level, H (3, 3), ROI size, ROI box)``.

        One vectorised pass over all cameras and markers (:func:`marker_geometry`); only the
        far-to-near order and the lists are built here."""
        W, H = self._size
        points, size, tex = self._stacked(markers)
        if moved is not None:  # marker i's centre (and so its corners) per camera
            i, centres = moved
            centres = np.asarray(centres, dtype=float).reshape(len(R_cw), 3)
            points = np.repeat(points[None], len(R_cw), axis=0)  # (k, M, 8, 3)
            points[:, i, 3] = centres
            points[:, i, 4:] = centres[:, None] + markers[i]._offsets
        keep, box, li, Hm, depth = marker_geometry(
            R_cw, t_cw, points, size, self._K, W, H, self.textures._sizes_f, _NEAR
        )
        out = []
        for c in range(len(R_cw)):
            idx = np.flatnonzero(keep[c])
            order = idx[(-depth[c, idx]).argsort()].tolist()  # far first
            li_c, box_c, Hm_c = li[c].tolist(), box[c].tolist(), Hm[c]
            out.append(
                [
                    (tex[j][li_c[j]], Hm_c[j], (box_c[j][2] - box_c[j][0], box_c[j][3] - box_c[j][1]), box_c[j])
                    for j in order
                ]
            )
        return out

    @staticmethod
    def _draw_warps(img: np.ndarray, warps: list[tuple]) -> None:
        warp, inter, transparent = cv2.warpPerspective, cv2.INTER_LINEAR, cv2.BORDER_TRANSPARENT
        for texture, Hm, roi_size, (xa, ya, xb, yb) in warps:
            # BORDER_TRANSPARENT with bilinear sampling takes the destination's own value for
            # the taps that fall outside the texture, so each output pixel becomes
            # alpha * texture + (1 - alpha) * roi with alpha the bilinear coverage of the
            # texture square: the premultiplied-alpha composite with a bilinearly warped mask
            # (anti-aliased edges), done in place by a single call.
            warp(texture, Hm, roi_size, img[ya:yb, xa:xb], inter, transparent)
