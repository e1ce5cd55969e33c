"""What the controller shows of itself each tick: :class:`ControllerStatus`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ControllerStatus"]


@dataclass
class ControllerStatus:
    """A snapshot of the controller's internals for display and evaluation (copies)."""

    phase: str
    mode: str
    model: str
    J: np.ndarray
    x_prime: np.ndarray | None
    v_target: np.ndarray
    u: np.ndarray
    landmarks_used: int
    notice: str = ""
    inliers: np.ndarray | None = None  # (L,) landmarks the last transition fit used
    rejected: np.ndarray | None = None  # (L,) landmarks rejected as not stationary
    fit_residual_px: float = float("nan")
    u_raw: np.ndarray | None = None  # (n,) the command before the guard [rad/s]
    guard_clipped: int = 0  # 1: the guard scaled the command to the speed clamp or stopped a joint at its limit
