"""The plant of real hardware between the controller's command and the joints (world side).

A real arm does not do ``q += clip(u) dt``: its joint-velocity interface low-passes or
rate-limits the command, the command arrives a camera-to-command delay after the image it
was computed from (a delay in seconds, which falls between ticks), and image pairs are
sometimes lost. This module models those effects exactly over a tick; the controller never
sees them. Defaults (:data:`PLANT_PRESETS` ``"ideal"``) reproduce the ideal world.

The joint-velocity drive, per joint (``u`` the commanded, ``w`` the actual joint velocity):

.. math::

    \\dot q = w, \\qquad \\dot w = \\operatorname{sat}_{a_{max}}\\!\\big((u - w) / \\tau\\big)

a first-order lag of time constant ``tau`` whose rate of change is bounded by
``a_max``: far from the command the velocity ramps at ``a_max``, within
``a_max tau`` of it the lag takes over (``tau = 0``: a pure rate limit, the command reached
at ``a_max``; ``a_max = inf``: a pure lag; both: the ideal drive ``w = u``). For a command
held constant over a piece of length ``h`` this has a closed form (:func:`drive_response`),
so the plant integrates piecewise between command switches, exactly.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..interface import JointLimits
from .config import PLANT_PRESETS, PlantConfig

#: switch times within this of a tick boundary [s] fall on it: a delay of N ticks then
#: equals the whole-tick pipeline bit for bit, whatever the rounding of ``t + N dt``
SWITCH_EPS_S = 1e-9


#: the plant's settings and presets are the world's (``avs_viz.world.config``)
__all__ = [
    "PLANT_PRESETS",
    "PlantConfig",
    "JointPlant",
    "PlantStep",
    "drive_response",
    "exposure_times",
    "frame_dropped",
    "SWITCH_EPS_S",
]


# ---------------------------------------------------------------------------- drive
def drive_response(u: np.ndarray, w0: np.ndarray, h: float, tau: float, a_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint velocity and displacement after ``h`` [s] of a constant command (closed form).

    Solves ``dw/dt = sat_a((u - w) / tau)``, ``w(0) = w0``, ``dq/dt = w`` exactly. With
    ``e0 = u - w0``, the velocity first ramps at ``a_max`` towards ``u`` for

    .. math::

        t_r = \\min\\big(h, \\max(0, (|e_0| - a_{max} \\tau) / a_{max})\\big)

    (until the lag's own rate ``|u - w| / tau`` falls to ``a_max``), then follows the lag:
    ``w(t) = u - e_1 e^{-(t - t_r)/\\tau}`` with ``e_1 = u - w(t_r)``. The displacement is
    ``w0 t_r + sign(e0) a_max t_r^2 / 2 + u h_2 + e_1 tau expm1(-h_2 / tau)``, ``h_2 = h - t_r``.
    ``tau = 0`` and ``a_max = inf`` give ``(u, u h)`` exactly (the ideal drive).

    Args:
        u: commanded joint velocities, held over the piece, (n,) [rad/s].
        w0: joint velocities at its start, (n,) [rad/s].
        h: length of the piece [s].
        tau: lag time constant [s] (0: none).
        a_max: acceleration bound [rad/s^2] (``inf``: none).

    Returns:
        ``(w, dq)``: joint velocities at the end (n,) [rad/s] and displacement (n,) [rad].
    """
    u = np.asarray(u, dtype=float)
    if tau == 0.0 and math.isinf(a_max):
        return u.copy(), u * h
    w0 = np.asarray(w0, dtype=float)
    e0 = u - w0  # (n,)
    if math.isinf(a_max):
        t_r = np.zeros_like(e0)
        w_r, d_r = w0, np.zeros_like(e0)
    else:
        s = np.sign(e0)
        t_r = np.minimum(np.maximum((np.abs(e0) - a_max * tau) / a_max, 0.0), h)  # (n,) [s] time at the bound
        w_r = w0 + s * a_max * t_r
        d_r = w0 * t_r + 0.5 * s * a_max * t_r**2
    h2 = h - t_r  # (n,) [s] time on the lag
    if tau == 0.0:  # pure rate limit: the command is held once reached
        reached = h2 > 0.0
        return np.where(reached, u, w_r), d_r + u * h2
    e1 = u - w_r
    decay = np.expm1(-h2 / tau)  # e^{-h2/tau} - 1, accurate for short pieces
    return w_r - e1 * decay, d_r + u * h2 + e1 * tau * decay


@dataclass(frozen=True)
class PlantStep:
    """What one tick of the plant did.

    Attributes:
        q: joint angles at the end of the tick, within the limits, (n,) [rad].
        w: joint velocities at the end, (n,) [rad/s] (0 on a joint stopped at a limit).
        excess_rad: how far the drive's motion would have taken a joint past its limit
            before the clamp [rad] (0 inside): the largest over the tick's pieces; with the
            ideal drive, the motion of the command as given, before its speed clip (the
            world's fault report, ``World.last_step``).
        speed_frac: the largest ``max_i |u_i| / v_i`` of the commands in force during the
            tick, as given (above 1: the drive clipped it to the velocity limit).
        finite: every command in force had the arm's shape and finite values (a bad one
            is replaced by zero velocity: the joints hold).
        switches: commands that took effect during the tick.
        q_at: joint angles at the times asked for (``advance(..., at=...)``), (K, n) [rad];
            ``None`` when none were asked for.
    """

    q: np.ndarray
    w: np.ndarray
    excess_rad: float
    speed_frac: float
    finite: bool
    switches: int
    q_at: np.ndarray | None = None


@dataclass(frozen=True)
class _Command:
    t_eff: float  # [s] when it takes effect
    u: np.ndarray  # (n,) clipped to the velocity limits [rad/s]
    speed_frac: float
    finite: bool
    u_raw: np.ndarray | None = None  # (n,) as given (finite), before the clip [rad/s]


class JointPlant:
    """The joint-velocity drives between the controller's commands and the joints.

    Commands join a time-stamped queue: :meth:`command` with the time ``t_image`` of the
    image the command was computed from makes it take effect at ``t_image + delay_s``.
    :meth:`advance` integrates a tick piecewise: the command in force until the switch
    time, the new one after it (switch times within :data:`SWITCH_EPS_S` of a tick
    boundary fall on it). Before the first command, and after a lost image pair when no
    new command comes, the last command stays in force (zero-order hold; at the start:
    zero velocity, as the whole-tick pipeline's initial zeros).

    With ``delay_s = N dt`` and one command per tick this equals the whole-tick pipeline
    (a ``deque`` of ``N`` commands, the oldest moving the arm over the next tick) bit for bit.

    Args:
        config: the plant's settings (its ``delay_s`` is not read: pass the true delay).
        limits: joint limits and velocity limits (the drives clip the command to them).
        delay_s: the true camera-to-command delay [s] (:meth:`PlantConfig.delay`).
        w0: joint velocities at the start, (n,) [rad/s]; default zero.
    """

    def __init__(self, config: PlantConfig, limits: JointLimits, delay_s: float, w0: np.ndarray | None = None):
        self.limits = limits
        n = len(limits.lower)
        self.n = n
        self._neg_v = -limits.velocity
        self.w = np.zeros(n) if w0 is None else np.array(w0, dtype=float)
        if self.w.shape != (n,) or not np.isfinite(self.w).all():
            raise ConfigError(f"initial joint velocities must be {n} finite numbers, got {w0!r}")
        self._queue: deque[_Command] = deque()
        self._active = _Command(-math.inf, np.zeros(n), 0.0, True)
        self.retune(config, delay_s)

    def retune(self, config: PlantConfig, delay_s: float) -> None:
        """New drive settings and delay between ticks. Queued commands keep their switch
        times; later ones use the new delay (when it shrank, a newer command supersedes
        queued ones due at or after its own switch time)."""
        d = float(delay_s)
        if not 0.0 <= d <= 1.0:
            raise ConfigError(f"plant delay must be in [0, 1000] ms, got {d * 1e3:g} ms")
        self.config = config
        self.delay_s = d

    @property
    def pending(self) -> int:
        """Commands queued that have not yet taken effect."""
        return len(self._queue)

    @property
    def u_active(self) -> np.ndarray:
        """The command in force now (clipped), (n,) [rad/s]."""
        return self._active.u.copy()

    def command(self, u: np.ndarray, t_image: float) -> float:
        """Queue a command computed from the image taken at ``t_image`` [s]; returns its switch time [s].

        A command of the wrong shape or with a non-finite value is queued as zero velocity
        (the joints hold) and flagged; one above a joint's velocity limit is clipped to it.
        """
        u = np.asarray(u, dtype=float)
        finite = u.shape == (self.n,) and bool(np.isfinite(u).all())
        if not finite:
            u = np.zeros(self.n)
        v = self.limits.velocity
        speed = float((np.abs(u) / v).max()) if self.n else 0.0
        t_eff = float(t_image) + self.delay_s
        while self._queue and self._queue[-1].t_eff >= t_eff - SWITCH_EPS_S:
            self._queue.pop()  # superseded: a shorter delay delivers the newer command first
        self._queue.append(
            _Command(t_eff, np.maximum(np.minimum(u, v), self._neg_v), speed, finite, u if speed > 1.0 else None)
        )
        return t_eff

    def advance(self, q: np.ndarray, t0: float, dt: float, at: np.ndarray | None = None) -> PlantStep:
        """Integrate the drives over ``[t0, t0 + dt]`` from joints ``q`` (n,) [rad]; exact
        for the piecewise-constant command. Clamps at the joint limits after each piece (a
        joint stopped at a limit has zero velocity).

        ``at``: times [s] within the tick at which the joints are also wanted (e.g. the
        exposure of the image taken at ``t0 + dt``, :func:`exposure_times`), (K,); they are
        evaluated from the same closed form and do not change the integration.
        """
        q = np.asarray(q, dtype=float)
        t1 = t0 + dt
        t = t0
        samples = None if at is None else np.asarray(at, dtype=float).reshape(-1)
        q_at = None if samples is None else np.empty((len(samples), self.n))
        speed, finite, switches, excess = 0.0, True, 0, 0.0
        while self._queue and self._queue[0].t_eff < t1 - SWITCH_EPS_S:
            nxt = self._queue.popleft()
            s = nxt.t_eff if nxt.t_eff > t + SWITCH_EPS_S else t
            if s > t:  # the command in force until the switch
                if samples is not None:
                    self._sample(q, t, s, t == t0, samples, q_at)
                q, ex = self._piece(q, s - t)
                excess, t = max(excess, ex), s
                speed, finite = max(speed, self._active.speed_frac), finite and self._active.finite
            self._active = nxt
            switches += 1
        if samples is not None:
            self._sample(q, t, None, t == t0, samples, q_at)
        q, ex = self._piece(q, dt if t == t0 else t1 - t)
        act = self._active
        excess, speed, finite = max(excess, ex), max(speed, act.speed_frac), finite and act.finite
        return PlantStep(q, self.w.copy(), excess, speed, finite, switches, q_at)

    def _sample(
        self, q: np.ndarray, t: float, t_end: float | None, first: bool, samples: np.ndarray, out: np.ndarray
    ) -> None:
        """Joints at the sample times that fall in the piece ``[t, t_end)`` starting from ``q``, into
        ``out`` (the first piece also takes times before it, at its start; the last, ``t_end = None``,
        those after it)."""
        c, lo, hi = self.config, self.limits.lower, self.limits.upper
        mask = np.ones(len(samples), dtype=bool) if first else samples >= t
        if t_end is not None:
            mask &= samples < t_end
        for k in np.flatnonzero(mask):
            _, dq = drive_response(
                self._active.u, self.w, max(0.0, float(samples[k]) - t), c.servo_tau_s, c.accel_limit
            )
            out[k] = np.minimum(np.maximum(q + dq, lo), hi)

    def _piece(self, q: np.ndarray, h: float) -> tuple[np.ndarray, float]:
        """Joints after ``h`` [s] of the active command, clamped; and the excess past a limit [rad]."""
        c = self.config
        w, dq = drive_response(self._active.u, self.w, h, c.servo_tau_s, c.accel_limit)
        q_free = q + dq  # (n,) where the drive would take the joints
        lo, hi = self.limits.lower, self.limits.upper
        # the ideal drive's excess is measured on the command as given (before its speed clip), as
        # the world's fault report always has; with a lag or a bound, on the drive's own motion
        q_raw = q_free if self._active.u_raw is None or not c.ideal_drive else q + self._active.u_raw * h
        excess = max(0.0, float((q_raw - hi).max()), float((lo - q_raw).max())) if self.n else 0.0
        q_new = np.minimum(np.maximum(q_free, lo), hi)  # np.clip's values, with less overhead
        if excess > 0.0:
            w = np.where(q_new != q_free, 0.0, w)
        self.w = w
        return q_new, excess


# ---------------------------------------------------------------------------- camera timing
def frame_dropped(rng: np.random.Generator, p: float) -> bool:
    """Is this image pair lost? A Bernoulli(``p``) draw from ``rng``.

    One uniform draw per image pair whatever ``p`` (also 0), so a run's drops depend on the
    generator alone, and the drops at a smaller ``p`` are a subset of those at a larger one
    with the same generator state.
    """
    return bool(rng.random() < p)


def exposure_times(t: float, exposure_s: float, samples: int) -> np.ndarray:
    """Times [s] at which to sample the scene for an image taken at ``t`` with exposure
    ``exposure_s``: the midpoints of ``samples`` equal parts of ``[t - exposure_s, t]``
    (averaging renders at them approximates the motion blur), (samples,). With no exposure: ``[t]``."""
    if exposure_s <= 0.0 or samples <= 1:
        return np.array([t - 0.5 * exposure_s])
    return t - exposure_s + (np.arange(samples) + 0.5) * (exposure_s / samples)
