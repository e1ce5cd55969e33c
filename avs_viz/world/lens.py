"""Radial lens distortion on normalised image coordinates (world side: the controller is not told).

OpenCV's model with ``distCoeffs = (k1, 0, 0, 0)``: a point at normalised coordinates
``x = (X/Z, Y/Z)`` is imaged at

.. math::

    x_d = x \\,(1 + k_1 r^2), \\qquad r^2 = x^\\top x

then at pixels ``u = f x_d + c``. ``k1 < 0`` is barrel distortion (the image shrinks
towards the edges), ``k1 > 0`` pincushion. For ``k1 < 0`` the map folds back at
``r = 1 / sqrt(-3 k1)`` (:func:`fold_radius`); a camera whose image reaches beyond it is
not a lens: :func:`check_distortion` says so.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError

__all__ = ["check_distortion", "distort", "distort_px", "fold_radius", "undistort", "undistort_px"]


def fold_radius(k1: float) -> float:
    """Normalised radius where the radial lens ``r (1 + k1 r^2)`` stops increasing: ``1 / sqrt(-3 k1)``
    for ``k1 < 0``, ``inf`` otherwise."""
    return 1.0 / math.sqrt(-3.0 * k1) if k1 < 0 else math.inf


def check_distortion(k1: float, r_max: float) -> None:
    """Raise :class:`ConfigError` unless the lens is monotone out to normalised radius ``r_max``
    (e.g. the image corner, ``hypot(w/2, h/2) / f``)."""
    if r_max >= fold_radius(k1):
        raise ConfigError(
            f"distortion k1 = {k1:g} folds the image back at r = {fold_radius(k1):.3f} "
            f"(the image reaches r = {r_max:.3f}); use k1 >= {-1.0 / (3.0 * r_max**2):.3f}"
        )


def distort(xy: np.ndarray, k1: float) -> np.ndarray:
    """Distorted normalised coordinates ``x (1 + k1 r^2)``, (..., 2) of (..., 2)."""
    xy = np.asarray(xy, dtype=float)
    r2 = np.einsum("...i,...i->...", xy, xy)
    return xy * (1.0 + k1 * r2)[..., None]


def undistort(xy_d: np.ndarray, k1: float, iterations: int = 60) -> np.ndarray:
    """Inverse of :func:`distort`, (..., 2) of (..., 2): the ``x`` with ``x (1 + k1 r^2) = x_d``.

    The radius solves the cubic ``k1 r^3 + r - r_d = 0`` on the lens's monotone branch
    (``r < fold_radius(k1)``); Newton's method from ``r = r_d`` converges monotonically
    there (the cubic is convex for ``k1 > 0`` and concave for ``k1 < 0`` on ``r > 0``).
    A distorted radius beyond the fold's image ``(2/3) fold_radius(k1)`` has no preimage: NaN.
    """
    xy_d = np.asarray(xy_d, dtype=float)
    if k1 == 0.0:
        return xy_d.copy()
    r_d = np.sqrt(np.einsum("...i,...i->...", xy_d, xy_d))
    r_fold = fold_radius(k1)
    bad = r_d > (2.0 / 3.0) * r_fold
    r = np.where(bad, 0.0, r_d)
    for _ in range(iterations):
        step = (k1 * r**3 + r - np.where(bad, 0.0, r_d)) / (3.0 * k1 * r**2 + 1.0)
        r = r - step
        if not np.any(np.abs(step) > 1e-15 * np.maximum(r, 1.0)):
            break
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(r_d > 0.0, r / r_d, 1.0)
    scale = np.where(bad, np.nan, scale)
    return xy_d * scale[..., None]


def distort_px(uv: np.ndarray, f: float, c: np.ndarray, k1: float) -> np.ndarray:
    """Pixels ``(..., 2)`` of a pinhole camera (focal ``f`` [px], principal point ``c`` (2,) [px])
    moved to where the distorting lens images them; ``k1 = 0`` returns a copy, unchanged."""
    uv = np.asarray(uv, dtype=float)
    if k1 == 0.0:
        return uv.copy()
    return distort((uv - c) / f, k1) * f + c


def undistort_px(uv_d: np.ndarray, f: float, c: np.ndarray, k1: float) -> np.ndarray:
    """Inverse of :func:`distort_px` (NaN beyond the fold's image)."""
    uv_d = np.asarray(uv_d, dtype=float)
    if k1 == 0.0:
        return uv_d.copy()
    return undistort((uv_d - c) / f, k1) * f + c
