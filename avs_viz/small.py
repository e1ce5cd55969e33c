"""Helpers for the short lists of a tick, where numpy's per-call overhead, not the
arithmetic, is the cost."""

from __future__ import annotations


def median(values: list[float]) -> float:
    """The median of a short list of floats (as ``np.median``, without its overhead)."""
    v = sorted(values)
    h = len(v) // 2
    return v[h] if len(v) % 2 else (v[h - 1] + v[h]) / 2
