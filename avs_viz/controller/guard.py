"""The last word on a command: no non-finite or out-of-limit joint velocity leaves the controller.

The published method asks only to "clamp joint velocities and keep joints inside their
limits" (METHOD Sec. 6): with ``guard`` off that is what :class:`Guard` does, each joint
clipped to its velocity limit and stopped at its position limit. With it on (the default) a
fast command is scaled as a whole to a fraction ``u_max`` of the limits, keeping its
direction in joint space (and so in the image), and a joint is stopped a margin before its
limit, the margin growing with what the joint covers across the latency.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..interface import JointLimits
from .checks import all_finite
from .config import ControllerConfig

__all__ = ["Guard", "GuardResult"]

#: the margin before a position limit [rad] the guard keeps besides what the latency covers
LIMIT_MARGIN_RAD = 0.02


class GuardResult(NamedTuple):
    """What the guard let through."""

    u: np.ndarray  # (n,) the command [rad/s]
    clipped: int  # 1: scaled, or a joint stopped at a limit
    notice: str = ""  # why it intervened beyond that ("": no notice)


class Guard:
    """The joint-velocity guard for the robot's published ``limits`` (:meth:`__call__`).

    Args:
        limits: lower and upper joint positions [rad], velocity limits [rad/s], (n,) each.
    """

    def __init__(self, limits: JointLimits):
        self.limits = limits
        self.n = len(limits.lower)
        self._for: ControllerConfig | None = None  # the settings the bounds below are for
        self._bounds: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def __call__(self, c: ControllerConfig, theta: np.ndarray, u) -> GuardResult:
        """The command ``u`` (n,) [rad/s] at the joints ``theta`` (n,) [rad], within the limits.

        A non-finite command, or one of the wrong shape, becomes zero. With ``c.guard``: a
        command faster than ``u_max`` times a joint's velocity limit :math:`\\dot\\theta_{i,max}`
        is scaled down, all joints by one factor :math:`1 / \\max_i(|u_i| / (u_{max}
        \\dot\\theta_{i,max}))`; a joint within :math:`0.02 + u_{max} \\dot\\theta_{i,max} T (N + 1)`
        [rad] of a limit (``N`` latency ticks) is not driven further into it. Without: each
        :math:`u_i` clipped to :math:`\\pm\\dot\\theta_{i,max}` on its own, and a joint at or
        beyond a limit not driven further.
        """
        u = np.asarray(u, dtype=float)
        if u.shape != (self.n,) or not all_finite(u):
            return GuardResult(np.zeros(self.n), 0, "non-finite command suppressed")
        if not c.guard:
            return self._clamp(theta, u)
        if self._for is not c:
            lim = self.limits
            vmax = c.u_max * np.asarray(lim.velocity)  # (n,) [rad/s]
            margin = LIMIT_MARGIN_RAD + vmax * c.dt * (c.latency_ticks + 1)  # (n,) [rad]
            self._for = c
            self._bounds = (1.0 / vmax, lim.upper - margin, lim.lower + margin)
        inv_vmax, hi, lo = self._bounds
        scale = (np.abs(u) * inv_vmax).max()
        clipped = scale > 1.0
        if clipped:
            u = u / scale
        above, below = theta >= hi, theta <= lo
        if (above | below).any():  # a joint within its margin: stop it if driven further in
            stop = (above & (u > 0)) | (below & (u < 0))
            if stop.any():
                u = np.where(stop, 0.0, u)
                clipped = True
        return GuardResult(u, int(clipped))

    def _clamp(self, theta: np.ndarray, u: np.ndarray) -> GuardResult:
        """The plain joint clamp: each joint to its velocity limit, none further past a position limit."""
        lim = self.limits
        vel = np.asarray(lim.velocity, dtype=float)
        out = np.clip(u, -vel, vel)
        stop = ((theta >= lim.upper) & (out > 0)) | ((theta <= lim.lower) & (out < 0))
        out = np.where(stop, 0.0, out)
        return GuardResult(out, int(bool((out != u).any())))
