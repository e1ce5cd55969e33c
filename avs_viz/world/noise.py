"""A camera's sensor noise: a bank of Gaussian samples computed once, added at an offset
drawn per image (world side).

Drawing a whole image's worth of normal samples every frame costs more than rendering it;
a bank of ``frames`` images' worth, read from an offset drawn from the caller's generator,
is deterministic for a seed and about 0.1 ms per image. Each sample is rounded to whole
grey levels and split into its positive and negative parts, so two saturating ``uint8``
operations add it exactly.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..errors import ConfigError


class NoiseBank:
    """Rounded ``N(0, sigma^2)`` noise [grey levels] for images of one size.

    Args:
        size: ``(width, height)`` of the images [px].
        channels: 3 (colour: the same noise in the three channels of a pixel, so its grey
            image carries exactly ``sigma``) or 1 (grey).
        sigma: standard deviation [grey levels]; 0: no noise.
        seed: seeds the bank.
        frames: the bank's length in images; the offset drawn per image is uniform over
            ``frames - 1`` images' worth of samples.
    """

    def __init__(self, size: tuple[int, int], channels: int, sigma: float, seed: int, frames: int = 4):
        if not (np.isfinite(sigma) and sigma >= 0):
            raise ConfigError(f"image_noise_gray must be >= 0, got {sigma}")
        if frames < 2:
            raise ConfigError(f"noise_frames must be >= 2, got {frames}")
        self.size = (int(size[0]), int(size[1]))
        self.channels = int(channels)
        self.sigma = float(sigma)
        self.seed = int(seed)
        self.frames = int(frames)
        self._bank: tuple[np.ndarray, np.ndarray] | None = None

    def bank(self) -> tuple[np.ndarray, np.ndarray]:
        """Positive and negative parts (flat uint8) of the rounded samples, each repeated for
        the 3 channels of a colour image (built on first use)."""
        if self._bank is None:
            W, H = self.size
            z = np.random.default_rng([self.seed, 99991]).standard_normal(self.frames * W * H, dtype=np.float32)
            z = np.rint(z * np.float32(self.sigma))
            np.clip(z, -255, 255, out=z)
            if self.channels == 3:
                z = np.repeat(z, 3)
            self._bank = (np.maximum(z, 0).astype(np.uint8), np.maximum(-z, 0).astype(np.uint8))
        return self._bank

    def draw(self, rng: np.random.Generator) -> int:
        """Draw one whole image's noise from ``rng``: an offset into the bank (0 without noise)."""
        if self.sigma <= 0:
            return 0
        W, H = self.size
        return self.offset(rng, self.channels * W * H)

    def offset(self, rng: np.random.Generator, n: int) -> int:
        """An offset into the bank for an image of ``n`` elements, drawn from ``rng``: whole
        pixels, so each channel of a pixel gets the same noise."""
        c = self.channels
        return c * int(rng.integers(0, (self.bank()[0].size - n) // c + 1))

    def add(self, img: np.ndarray, rng: np.random.Generator) -> None:
        """Add the noise to ``img`` in place, at an offset drawn from ``rng``."""
        if self.sigma <= 0:
            return
        pos, _ = self.bank()
        c = self.channels
        if img.size > pos.size or img.shape[2:] != ((3,) if c == 3 else ()):
            kind = "BGR" if c == 3 else "grey"
            raise ConfigError(f"expected a {kind} image at most the camera's size, got {img.shape}")
        self.add_at(img, self.offset(rng, img.size))

    def add_at(self, img: np.ndarray, off: int, rects: list | None = None) -> None:
        """Add the noise at bank offset ``off`` to ``img`` in place (only inside ``rects``
        ``(x0, y0, x1, y1)``, disjoint, when given)."""
        if self.sigma <= 0:
            return
        pos, neg = self.bank()
        n = img.size
        shape = img.shape
        p, q = pos[off : off + n].reshape(shape), neg[off : off + n].reshape(shape)
        # Per element only one of pos/neg is non-zero, so two saturating uint8 ops are exact.
        whole = [(slice(None), slice(None))]
        for sl in whole if rects is None else [(slice(y0, y1), slice(x0, x1)) for x0, y0, x1, y1 in rects]:
            roi = img[sl]
            cv2.add(roi, p[sl], dst=roi)
            cv2.subtract(roi, q[sl], dst=roi)
