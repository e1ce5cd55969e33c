"""What a run measured: each tick's record, the running statistics and the run's summary.

:class:`TickRecord` (truth and estimate side by side, for plots and traces), :class:`RunStats`
(running means of the tracking phase: memory flat however long the run), :class:`RunResult`
(the summary; ``to_json()`` gives the documented keys of a run's ``--json``) and
:func:`format_summary` (its text). The metrics compare against the world's truth and are never
fed back (:mod:`avs_viz.sim` runs the loop).
"""

from __future__ import annotations

import math
import os
from array import array
from collections import deque
from dataclasses import asdict, dataclass, field

import numpy as np

from .jsonout import plain


# ---------------------------------------------------------------------------- run
@dataclass
class TickRecord:
    """What happened in one tick (truth and estimate side by side, for plots)."""

    t: float
    phase: str
    error_px: float  # |x_o - x_od| left image, true projection
    x_true: np.ndarray  # (4,)
    x_meas: np.ndarray  # (4,)
    x_prime: np.ndarray | None  # predicted VSTIF (4,)
    x_prime_true: np.ndarray  # true VSTIF (4,)
    vstif_error_px: float
    jacobian_rel_error: float
    target_ok: bool
    u: np.ndarray
    tick_s: float
    notice: str = ""  # what the controller told the user this tick
    theta: np.ndarray | None = None  # measured joints, (n,) [rad]
    # the commands that moved the arm this tick (in force in the plant), before the
    # world's clamps: how far theta + u T would have left the joint limits [rad] (0 inside)
    # and its speed as a fraction of the velocity limit (above 1: the world clipped it)
    limit_excess_rad: float = 0.0
    speed_frac: float = 0.0
    guard_clipped: int = 0  # 1 when the controller's guard scaled or stopped its command this tick
    u_raw: np.ndarray | None = None  # the controller's command before its guard, (n,) [rad/s]
    dropped: bool = False  # the image pair was lost: no measurement, no controller step (u is NaN)


@dataclass
class RunResult:
    """Summary of a run; ``to_json()`` gives the documented keys."""

    mode: str
    speed_mm_s: float
    model: str
    vision: str
    path: str
    landmarks: int
    latency: int
    noise_px: float
    seed: int
    duration_s: float
    mean_error_px: float
    max_error_px: float
    lost: bool
    lost_ticks: int
    steps: int
    vstif_error_px: float
    jacobian_rel_error: float
    tracker_error_px: float
    calibration_residual_px: float
    exploration_ticks: int
    wall_s: float
    realtime_factor: float
    tick_ms_mean: float = float("nan")
    tick_ms_first_min: float = float("nan")  # mean tick time over the first minute of tracking
    tick_ms_last_min: float = float("nan")  # ... and over the last minute
    rss_mb_start: float = float("nan")  # resident memory when the run was built
    rss_mb_end: float = float("nan")  # ... and at its end
    past_limit_ticks: int = 0  # ticks whose command would have moved a joint past its limit (the world stopped it)
    over_speed_ticks: int = 0  # ticks whose command was above a joint's velocity limit (the world clipped it)
    guard_clipped_ticks: int = 0  # ticks the controller's guard scaled or stopped its command
    # the plant of real hardware (docs/hardware.md); null: none (accel_limit, target_accel: inf)
    plant: str = "ideal"  # the preset the settings came from
    servo_lag_ms: float = 0.0  # joint-velocity lag time constant [ms]
    accel_limit: float = float("inf")  # joint acceleration bound [rad/s^2]; null: none
    plant_delay_ms: float = float("nan")  # the true camera-to-command delay [ms] (given, or latency x period)
    exposure_ms: float = 0.0  # [ms]
    distortion_k1: float = 0.0
    target_accel: float = float("inf")  # the line's reversals [m/s^2]; null: instant
    frame_drop: float = 0.0  # probability of losing an image pair
    frames_dropped: int = 0  # image pairs lost in the tracking phase
    # the calibration (docs/calibration.md): poses pooled into the rectification in use (0: none;
    # calibration_residual_px is then null) and the tracking ticks an extended run spent as
    # conventional AVS waiting for a calibration that succeeds
    calibration_views: int = 0
    uncalibrated_ticks: int = 0
    #: the time from the first tick until the error's 1 s mean stays within 1.5 times the mean over
    #: the run's last half [s] (``RunStats.startup_s``; with ``moving_start`` the exploration counts)
    startup_s: float = float("nan")
    #: the world the run happened in (``world.engine``: kinematic, mujoco) and MuJoCo's version there
    world: str = "kinematic"
    mujoco_version: str | None = None
    #: every resolved setting of the run under its path (``avs_viz.config.config_dict``)
    config: dict = field(default_factory=dict)
    # the start-up (docs/calibration.md): a run that got to its summary started (a run that
    # raised, e.g. a refused calibration, is a study row with ``started`` false and no other
    # metric); the posture offset is the largest joint's distance from the start posture at
    # the end of the run [rad], from the world's joints (an evaluation figure, as the error is)
    started: bool = True
    posture_offset_rad: float = float("nan")

    def to_json(self) -> dict:
        """The documented keys, as strict JSON values: ``None`` (``null``) where a number does
        not apply (e.g. the VSTIF error of a conventional run), never NaN or infinity."""
        return plain(asdict(self))


def _rss_mb() -> float:
    """Resident memory of this process [MB] (Linux /proc; NaN elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return float("nan")


class _Mean:
    __slots__ = ("n", "sum", "max")

    def __init__(self):
        self.n, self.sum, self.max = 0, 0.0, float("nan")

    def add(self, v: float) -> None:
        if v == v and abs(v) != float("inf"):
            self.n += 1
            self.sum += v
            self.max = v if not self.max >= v else self.max

    @property
    def mean(self) -> float:
        return self.sum / self.n if self.n else float("nan")


class RunStats:
    """Running statistics of the tracking phase: memory stays flat however long the run."""

    def __init__(self, window_ticks: int = 1800):
        self.err, self.vstif, self.jac, self.tracker, self.tick = _Mean(), _Mean(), _Mean(), _Mean(), _Mean()
        self.steps = 0
        self.lost_ticks = 0
        self.past_limit_ticks = 0
        self.over_speed_ticks = 0
        self.guard_clipped_ticks = 0
        self.frames_dropped = 0
        self.tick_first: list[float] = []
        self.tick_last: deque[float] = deque(maxlen=window_ticks)
        self._window = window_ticks
        #: the left-image error of every tick from the first (exploration included) [px]; NaN
        #: without truth (4 bytes a tick: 70 kB an hour)
        self.errors = array("f")

    def startup_s(self, dt: float, window_s: float = 1.0, ratio: float = 1.5) -> float:
        """The time from the run's first tick until the error's ``window_s`` moving mean stays
        within ``ratio`` times the steady mean (the mean over the run's last half) [s]; NaN
        without truth or for a run shorter than two windows."""
        e = np.asarray(self.errors, dtype=float)
        k = max(int(round(window_s / dt)), 1)
        if len(e) < 2 * k or not np.isfinite(e).all():
            return float("nan")
        steady = float(e[len(e) // 2 :].mean())
        moving = np.convolve(e, np.ones(k) / k, mode="valid")  # moving[i]: ticks i .. i + k - 1
        above = np.flatnonzero(moving > ratio * steady)
        first_ok = 0 if above.size == 0 else int(above[-1]) + 1  # the first window start that stays within
        return (first_ok + k) * dt if first_ok < len(moving) else float("nan")

    def add(self, rec: TickRecord, settled: bool) -> None:
        self.steps += 1
        self.tick.add(rec.tick_s)
        if len(self.tick_first) < self._window:
            self.tick_first.append(rec.tick_s)
        self.tick_last.append(rec.tick_s)
        self.past_limit_ticks += rec.limit_excess_rad > 0.0
        self.over_speed_ticks += rec.speed_frac > 1.0
        self.guard_clipped_ticks += rec.guard_clipped
        self.frames_dropped += rec.dropped
        if not rec.target_ok:
            self.lost_ticks += 1
        elif np.isfinite(rec.x_meas[:2]).all():
            self.tracker.add(float(np.hypot(*(rec.x_meas[:2] - rec.x_true[:2]))))
        if settled:
            self.err.add(rec.error_px)
            self.vstif.add(rec.vstif_error_px)
            self.jac.add(rec.jacobian_rel_error)


def _num(v: float, fmt: str) -> str:
    """``v`` formatted, or ``n/a`` where it does not apply (NaN: e.g. the VSTIF of a conventional run)."""
    return format(v, fmt) if math.isfinite(v) else "n/a"


def format_summary(r: RunResult) -> str:
    """A run's summary in four lines of text (the headless command line's output)."""
    lines = [
        f"{r.mode} AVS, {r.model} model, {r.landmarks} landmarks, {r.vision} vision, "
        f"{r.path} path at {r.speed_mm_s:g} mm/s, latency {r.latency}, seed {r.seed}",
        f"  mean error {_num(r.mean_error_px, '.2f')} px, max {_num(r.max_error_px, '.2f')} px "
        "(left image, after settling)" + ("  TARGET LOST" if r.lost else ""),
        f"  VSTIF error {_num(r.vstif_error_px, '.3f')} px, Jacobian rel. error {_num(r.jacobian_rel_error, '.3f')}, "
        f"tracker error {_num(r.tracker_error_px, '.3f')} px",
        f"  {r.steps} steps in {r.wall_s:.2f} s wall ({r.realtime_factor:.1f}x real time)",
    ]
    return "\n".join(lines)
