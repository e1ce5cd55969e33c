"""Helpers for the small arrays of a control tick, where numpy's per-call overhead, not
the arithmetic, is the cost."""

from __future__ import annotations

import numpy as np

try:  # the LAPACK gufunc behind np.linalg.eigh, without its ~5 us of argument checks
    from numpy.linalg import _umath_linalg as _ul

    _eigh_lo = _ul.eigh_lo
except (ImportError, AttributeError):  # pragma: no cover - other numpy layouts
    _eigh_lo = None


def eigh_small(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.linalg.eigh(A)`` of a finite real symmetric (k, k) float64 matrix (same LAPACK call)."""
    if _eigh_lo is not None:
        with np.errstate(all="ignore"):
            lam, V = _eigh_lo(A, signature="d->dd")
        if np.isfinite(lam[0]):
            return lam, V
    return np.linalg.eigh(A)  # raises LinAlgError as numpy does


def median(values: list[float]) -> float:
    """The median of a short list of floats (as ``np.median``, without its overhead)."""
    v = sorted(values)
    h = len(v) // 2
    return v[h] if len(v) % 2 else (v[h - 1] + v[h]) / 2
