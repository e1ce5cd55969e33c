"""The camera-to-command delay: a time-stamped queue of joint-velocity commands.

The same semantics as :class:`~avs_viz.world.plant.JointPlant`'s queue: a command computed
from the image taken at ``t_image`` takes effect at ``t_image + delay``; until then the
previous one stays in force (zero-order hold; zero velocity before the first). A command of
the wrong shape or with a non-finite value becomes zero velocity (the joints hold) and is
flagged; one above a joint's velocity limit is clipped to it. A newer command due no later
than a queued one supersedes it (a delay shortened between ticks).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError
from ...interface import JointLimits


@dataclass(frozen=True)
class Command:
    """A queued command.

    Attributes:
        t_eff: when it takes effect [s].
        u: the command clipped to the velocity limits, (n,) [rad/s].
        u_raw: as given (zeros when not finite), (n,) [rad/s].
        speed_frac: ``max_i |u_i| / v_i`` as given.
        finite: the command had the arm's shape and finite values.
    """

    t_eff: float
    u: np.ndarray
    u_raw: np.ndarray
    speed_frac: float
    finite: bool


class CommandQueue:
    """Commands waiting for their time, and the one in force.

    Args:
        limits: the arm's joint limits (the velocity limits clip the commands).
        delay_s: the true camera-to-command delay [s].
    """

    #: switch times within this of each other are equal [s]
    EPS_S = 1e-9

    def __init__(self, limits: JointLimits, delay_s: float):
        self.limits = limits
        self.n = len(limits.lower)
        self._queue: deque[Command] = deque()
        zero = np.zeros(self.n)
        self.active = Command(-math.inf, zero, zero, 0.0, True)
        self.delay_s = 0.0
        self.set_delay(delay_s)

    def set_delay(self, delay_s: float) -> None:
        d = float(delay_s)
        if not (math.isfinite(d) and 0.0 <= d <= 1.0):
            raise ConfigError(f"plant delay must be in [0, 1000] ms, got {d * 1e3:g} ms")
        self.delay_s = d

    @property
    def pending(self) -> int:
        return len(self._queue)

    def command(self, u: np.ndarray, t_image: float) -> float:
        """Queue a command computed from the image taken at ``t_image`` [s]; returns its switch time [s]."""
        u = np.asarray(u, dtype=float)
        finite = u.shape == (self.n,) and bool(np.isfinite(u).all())
        if not finite:
            u = np.zeros(self.n)
        v = self.limits.velocity
        speed = float((np.abs(u) / v).max()) if self.n else 0.0
        t_eff = float(t_image) + self.delay_s
        while self._queue and self._queue[-1].t_eff >= t_eff - self.EPS_S:
            self._queue.pop()
        self._queue.append(Command(t_eff, np.clip(u, -v, v), u.copy(), speed, finite))
        return t_eff

    def due(self, t: float) -> list[Command]:
        """Make the commands due by ``t`` [s] take effect (the last becomes :attr:`active`); returns them."""
        out = []
        while self._queue and self._queue[0].t_eff <= t + self.EPS_S:
            self.active = self._queue.popleft()
            out.append(self.active)
        return out
