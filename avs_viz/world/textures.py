"""The scene's textures: procedural marker textures with their mip pyramids, and the
cluttered background (world side).

Deterministic for a seed: each marker's texture codes its kind and index in 8 sectors
(:class:`MarkerTextures`, or PNG files written by :func:`export_textures`), and the
background is random shapes over smooth gradients (:func:`clutter_texture`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from ..errors import ConfigError
from .markers import KIND_COLORS, MARKER_KINDS

_BLACK = (20, 20, 20)
_WHITE = (240, 240, 240)
_MASTER_SIZE = 512  # textures are drawn at this size, then area-averaged to the mip levels


def _code_bits(kind: str, index: int, seed: int) -> np.ndarray:
    """8 sector bits, unique per (kind, index) for index < 254, never all equal."""
    kind_id = MARKER_KINDS.index(kind)
    perm = np.random.default_rng([seed, 7919, kind_id]).permutation(np.arange(1, 255))
    code = int(perm[index % perm.size])
    return np.array([(code >> b) & 1 for b in range(8)], dtype=bool)


def _draw_marker_master(kind: str, index: int, seed: int) -> np.ndarray:
    """Marker texture at ``_MASTER_SIZE`` px, BGR uint8.

    From the centre out: a disc of the kind colour, a black ring, a white ring, an annulus of
    8 black/white sectors coding the index, the kind colour, a black square border. The
    pattern is symmetric about the exact centre ``((S-1)/2, (S-1)/2)``, up to the sectors.
    """
    S = _MASTER_SIZE
    col = KIND_COLORS[kind]
    img = np.empty((S, S, 3), np.uint8)
    img[:] = _BLACK
    b = round(0.06 * S)
    img[b : S - b, b : S - b] = col
    shift = 4
    c = round((S - 1) / 2.0 * (1 << shift))
    centre = (c, c)

    def disc(radius_frac: float, colour: tuple[int, int, int]) -> None:
        cv2.circle(img, centre, round(radius_frac * S * (1 << shift)), colour, -1, cv2.LINE_AA, shift)

    bits = _code_bits(kind, index, seed)
    r_code = round(0.36 * S * (1 << shift))
    for k, bit in enumerate(bits):
        cv2.ellipse(
            img,
            centre,
            (r_code, r_code),
            0.0,
            45.0 * k,
            45.0 * (k + 1),
            _WHITE if bit else _BLACK,
            -1,
            cv2.LINE_AA,
            shift,
        )
    disc(0.25, _WHITE)
    disc(0.18, _BLACK)
    disc(0.10, col)
    return img


def _mip_levels(master: np.ndarray, sizes: Sequence[int], blur: float) -> list[np.ndarray]:
    """Area-averaged BGR levels (opaque), each blurred by a Gaussian of ``blur`` texels.

    INTER_AREA keeps the centred pixel mapping ``x_l = (x_0 + 0.5) S_l / S_0 - 0.5`` that
    the homographies assume. The blur stands for the pixel's area integration and the lens
    PSF: without it, bilinear sampling at a minification in [1, 2) aliases, and the
    rendered pattern moves unevenly with sub-pixel shifts (up to ~0.2 px tracking error on
    a 23 px marker; ~0.08 px with ``blur=0.8``). The symmetric kernel does not move the
    pattern's centre. Reflection at the texture border keeps the black frame black.
    """
    out = []
    for s in sizes:
        lvl = master if master.shape[0] == s else cv2.resize(master, (s, s), interpolation=cv2.INTER_AREA)
        if blur > 0:
            lvl = cv2.GaussianBlur(lvl, (0, 0), blur, borderType=cv2.BORDER_REFLECT)
        lvl = np.ascontiguousarray(lvl)
        lvl.setflags(write=False)
        out.append(lvl)
    return out


class MarkerTextures:
    """Procedural, deterministic marker textures with a mip pyramid, per (kind, index).

    Args:
        seed: picks the index codes; equal seeds give equal textures.
        texture_dir: optional folder with ``{kind}_{index:03d}.png`` (as written by
            :func:`export_textures`); a file found there replaces the procedural texture.
        sizes: mip level sizes [px], largest first.
        blur: Gaussian blur of every level [texels] (anti-aliasing and lens PSF).
    """

    def __init__(
        self,
        seed: int = 0,
        texture_dir: str | Path | None = None,
        sizes: Sequence[int] = (128, 64, 32, 16),
        blur: float = 0.8,
    ):
        sizes = tuple(int(s) for s in sizes)
        if not sizes or any(s < 4 for s in sizes) or list(sizes) != sorted(sizes, reverse=True):
            raise ConfigError(f"texture sizes must be >= 4 px and decreasing, got {sizes}")
        if not (np.isfinite(blur) and blur >= 0):
            raise ConfigError(f"texture blur must be >= 0 [texels], got {blur}")
        self.seed = int(seed)
        self.sizes = sizes
        self.blur = float(blur)
        self.texture_dir = None if texture_dir is None else Path(texture_dir)
        self._cache: dict[tuple[str, int], list[np.ndarray]] = {}
        self._sizes_f = np.asarray(sizes, dtype=float)

    def master(self, kind: str, index: int) -> np.ndarray:
        """Full-resolution BGR texture."""
        if kind not in MARKER_KINDS:
            raise ConfigError(f"marker kind must be one of {MARKER_KINDS}, got {kind!r}")
        if self.texture_dir is not None:
            path = self.texture_dir / f"{kind}_{index:03d}.png"
            if path.is_file():
                img = cv2.imread(str(path), cv2.IMREAD_COLOR)
                if img is None or img.shape[0] != img.shape[1]:
                    raise ConfigError(f"{path} is not a square colour image")
                return img
        return _draw_marker_master(kind, index, self.seed)

    def levels(self, kind: str, index: int) -> list[np.ndarray]:
        """Mip pyramid, sizes ``self.sizes``: (S, S, 3) uint8 BGR, read-only."""
        key = (kind, int(index))
        lv = self._cache.get(key)
        if lv is None:
            lv = _mip_levels(self.master(kind, index), self.sizes, self.blur)
            self._cache[key] = lv
        return lv

    def level_for(self, size_px: float) -> int:
        """Index of the smallest level at least ``size_px`` wide (else the largest): the
        level the renderer samples for a marker whose longest edge is ``size_px`` on screen."""
        return max(int(np.searchsorted(-self._sizes_f, -float(size_px), side="right")) - 1, 0)

    @staticmethod
    def center_color(kind: str) -> np.ndarray:
        """BGR colour of the central disc, (3,) uint8."""
        return np.array(KIND_COLORS[kind], dtype=np.uint8)


def export_textures(
    directory: str | Path, seed: int = 0, counts: dict[str, int] | None = None, size: int = 128
) -> list[Path]:
    """Write marker textures as PNG files ``{kind}_{index:03d}.png`` (``size`` px).

    The default counts (12 landmarks, 8 calibration marks, 1 target) at 128 px take ~80 KB.
    """
    counts = {"landmark": 12, "calibration": 8, "target": 1} if counts is None else counts
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for kind, n in counts.items():
        for i in range(n):
            img = cv2.resize(_draw_marker_master(kind, i, seed), (size, size), interpolation=cv2.INTER_AREA)
            p = directory / f"{kind}_{i:03d}.png"
            cv2.imwrite(str(p), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
            paths.append(p)
    return paths


@functools.lru_cache(maxsize=4)
def clutter_texture(width: int = 2048, height: int = 1536, seed: int = 0) -> tuple[np.ndarray, ...]:
    """Cluttered background texture and its area-averaged mip levels (BGR uint8, read-only).

    Smooth colour gradients overlaid with random rectangles, circles, lines and blobs of
    muted colours, lightly blurred. About 0.1 s to build; cached.
    """
    rng = np.random.default_rng([seed, 4242])
    low = (rng.uniform(80, 170, size=(6, 8, 1)) + rng.uniform(-20, 20, size=(6, 8, 3))).astype(np.float32)
    img = cv2.resize(low, (width, height), interpolation=cv2.INTER_CUBIC)
    img = np.clip(img, 0, 255).astype(np.uint8)
    scale = max(width, height)

    def colour() -> tuple[int, int, int]:
        grey = rng.uniform(30, 220)
        c = grey + rng.uniform(-30, 30, size=3)
        return tuple(int(v) for v in np.clip(c, 0, 255))

    n_shapes = int(700 * width * height / (2048 * 1536))
    for _ in range(n_shapes):
        s = float(np.exp(rng.uniform(np.log(0.004), np.log(0.12)))) * scale
        x, y = rng.uniform(0, width), rng.uniform(0, height)
        kind = rng.integers(0, 5)
        thick = -1 if rng.random() < 0.6 else int(rng.integers(2, 9))
        if kind == 0:
            w, h = s * rng.uniform(0.3, 1.5), s * rng.uniform(0.3, 1.5)
            cv2.rectangle(img, (int(x), int(y)), (int(x + w), int(y + h)), colour(), thick, cv2.LINE_AA)
        elif kind == 1:
            cv2.circle(img, (int(x), int(y)), max(int(s / 2), 2), colour(), thick, cv2.LINE_AA)
        elif kind == 2:
            a = rng.uniform(0, np.pi)
            p2 = (int(x + s * np.cos(a)), int(y + s * np.sin(a)))
            cv2.line(img, (int(x), int(y)), p2, colour(), int(rng.integers(2, 10)), cv2.LINE_AA)
        elif kind == 3:
            axes = (max(int(s * rng.uniform(0.2, 0.8)), 2), max(int(s * rng.uniform(0.2, 0.8)), 2))
            cv2.ellipse(img, (int(x), int(y)), axes, float(rng.uniform(0, 180)), 0, 360, colour(), -1, cv2.LINE_AA)
        else:
            k = int(rng.integers(3, 7))
            ang = np.sort(rng.uniform(0, 2 * np.pi, k))
            rad = s * rng.uniform(0.3, 0.7, k)
            pts = np.stack([x + rad * np.cos(ang), y + rad * np.sin(ang)], axis=1).astype(np.int32)
            cv2.fillPoly(img, [pts], colour(), cv2.LINE_AA)
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    levels = [img]
    while min(levels[-1].shape[:2]) >= 128:
        prev = levels[-1]
        levels.append(cv2.resize(prev, (prev.shape[1] // 2, prev.shape[0] // 2), interpolation=cv2.INTER_AREA))
    for lv in levels:
        lv.setflags(write=False)
    return tuple(levels)
