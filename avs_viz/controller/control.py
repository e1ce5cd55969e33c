"""The adaptive binocular visual-servoing controller (paper Sec. 4, eq. 29).

The controller sees an :class:`Observation` (tracked pixels and joint values) and nothing
else: no arm model, no intrinsics, no baseline, no hand-eye pose, no target path. Its
knowledge is the :class:`~avs_viz.config.ControllerConfig`, the robot's published joint
limits and, once, the pixel positions of marks seen by both cameras for rectification.

Per tick ``k`` (extended mode):

1. the landmarks and the target are rectified (:mod:`.stereo`), the transition fitted to the
   qualified landmarks (:mod:`.landmarks`, :mod:`.vstif`), the VSTIF ``x'_o(k)`` predicted
   (eqs. 21-25) and the observed change split into self-motion
   ``dx'_o = x'_o(k) - x_o(k-1)`` (eq. 26) and target motion ``dx'_ro = x_o(k) - x'_o(k)``
   (eq. 27);
2. the Jacobian estimate is updated with ``(dtheta, dx'_o)`` (eq. 6, :mod:`.jacobian`);
3. the target's image motion is tracked by a constant-velocity Kalman filter on the
   accumulated ``dx'_ro`` (:mod:`.target_motion`; the raw finite difference carries the
   pixel noise);
4. the feature is predicted across the latency (own pending commands, target motion) and
   ``u = J^+ (K (x_od - x_pred) - v_ro)`` (eq. 29, :func:`servo_command`) with a damped
   pseudo-inverse (:func:`damped_pinv`), plus a null-space pull towards the start posture;
5. the guard clamps the command to the joint speed and position limits.

Conventional mode: the estimator gets the whole observed change and ``v_ro = 0``.

Dynamic-Broyden mode (:mod:`.dynamic_broyden`, no landmarks, no rectification, no VSTIF):
the joint estimate ``[J | v]`` gets the whole observed change, the joint step and the time
between the two observations (``dx = J dtheta + v dt``), and its ``v`` is fed forward and
predicted across the latency as extended mode does with its filter's velocity. Everything
else (latency prediction, damping, null-space term, guard, the target-lost path) is shared,
so a comparison with extended mode measures the landmarks.

Only an extended tracking tick needs the rectifier: :meth:`AVSController.calibrate` may come
at any time before the first one (the exploration and the other modes run without it).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from ..errors import AVSError, ConfigError
from ..interface import JointLimits, Observation
from ..settings import live_fields
from .checks import all_finite
from .config import ControllerConfig
from .dynamic_broyden import DynamicBroyden, DynamicEstimator, DynamicRLS, make_dynamic_estimator
from .jacobian import (
    BroydenJacobian,
    JacobianEstimator,
    RLSJacobian,
    exploration_moves,
    jacobian_from_exploration,
    make_estimator,
)
from .landmarks import LandmarkQualifier
from .predictor import DriveModel
from .stereo import StereoRectifier
from .target_motion import AdaptiveTargetFilter, IMMTargetFilter, TargetMotionFilter
from .vstif import VSTIFSplit, split_rectified

__all__ = ["AVSController", "ControllerStatus", "TargetMotionFilter", "damped_pinv", "servo_command"]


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


class AVSController:
    """Adaptive visual servoing, conventional, extended (paper eq. 29) or dynamic-Broyden.

    Args:
        config: gains, mode, model, filter settings.
        limits: the robot's published joint limits.
        image_size: ``(width, height)`` [px]; sets the default ``x_od`` (image centres).
    """

    def __init__(self, config: ControllerConfig, limits: JointLimits, image_size: tuple[int, int]):
        self.config = config
        self.limits = limits
        self.n = len(limits.lower)
        self.m = 4
        self.image_size = image_size
        self.rectifier: StereoRectifier | None = None
        self.estimator: JacobianEstimator | None = None
        if config.ff_model == "imm":
            self.filter = IMMTargetFilter(
                self.m,
                config.dt,
                config.ff_meas_noise_px,
                config.ff_accel_px_s2,
                config.ff_jerk_px_s3,
                p_switch=config.ff_imm_switch,
                gate=config.ff_restart_gate,
            )
        elif config.ff_model == "ca":
            self.filter = AdaptiveTargetFilter(
                self.m, config.dt, config.ff_meas_noise_px, config.ff_jerk_px_s3, config.ff_maneuver_gate
            )
        else:
            self.filter = TargetMotionFilter(
                self.m, config.dt, config.ff_meas_noise_px, config.ff_accel_px_s2, config.ff_maneuver_gate
            )
        self.drive = self._make_drive(config)
        self._restart()

    def _make_drive(self, c: ControllerConfig) -> DriveModel:
        """The drive model of ``c``: ``drive_lags`` ticks, at least one more than the told latency."""
        return DriveModel(
            self.n, c.dt, max(c.drive_lags, c.latency_ticks + 1), c.latency_ticks, c.drive_forget, c.drive_prior
        )

    # ------------------------------------------------------------------ set-up
    @property
    def x_od(self) -> np.ndarray:
        """The desired feature ``[x1, y1, x2, y2]`` [px]: ``config.x_od``, else the image centres."""
        if self.config.x_od is not None:
            return np.asarray(self.config.x_od, dtype=float)
        w, h = self.image_size
        return np.array([w / 2.0, h / 2.0, w / 2.0, h / 2.0])

    def calibrate(self, pts_left: np.ndarray, pts_right: np.ndarray, max_residual_px: float = 3.0) -> StereoRectifier:
        """Rectification from >= 8 marks seen by both cameras (paper Sec. 2.3); any time before
        the first extended tracking tick (exploration and the other modes do not need it).

        Raises ``RectificationError`` on degenerate or failed calibration (a row residual
        above ``max_residual_px`` included); the controller keeps no half-built state then.
        """
        rect = StereoRectifier.from_correspondences(
            pts_left, pts_right, image_size=self.image_size, max_residual_px=max_residual_px
        )
        self.rectifier = rect
        self._rect_cache = None
        return rect

    def calibrate_views(self, views, max_distance_px: float = 3.0) -> StereoRectifier:
        """Rectification from the marks seen at several poses of the rigid rig, pooled: one
        fundamental matrix fitted robustly over all of them (:meth:`StereoRectifier.from_views`,
        LMedS, affine fallback); the robust form of :meth:`calibrate`, at the same times.

        Args:
            views: ``[(pts_left, pts_right), ...]``, the marks seen by both cameras at each
                pose, (N_i, 2) each [px].
            max_distance_px: largest accepted median distance of the marks to their epipolar
                lines [px].

        Raises ``RectificationError`` when the pool does not calibrate; the controller keeps
        no half-built state then (a rectifier it had stays).
        """
        rect = StereoRectifier.from_views(views, image_size=self.image_size, max_distance_px=max_distance_px)
        self.rectifier = rect
        self._rect_cache = None
        return rect

    @property
    def rejected(self) -> np.ndarray | None:
        """(L,) landmarks rejected as not stationary (``None`` before the first observation)."""
        return None if self.landmarks is None else self.landmarks.rejected

    def _restart(self) -> None:
        self.phase = "explore"
        self._moves = np.tile(exploration_moves(self.n, self.config.explore_step), (self.config.explore_cycles, 1))
        self._move_i = self._flush = 0  # the next exploration move; flush ticks done after the moves
        self._cycles = self.config.explore_cycles  # exploration cycles planned so far
        self._explore_data: list[tuple[np.ndarray, np.ndarray]] = []
        self._prev: Observation | None = None
        self._pending: deque[np.ndarray] = deque(maxlen=max(self.config.latency_ticks, 1))
        for _ in range(self.config.latency_ticks):
            self._pending.append(np.zeros(self.n))
        self.theta_home: np.ndarray | None = None
        self._coast = 0
        self._fallback = False
        self.landmarks: LandmarkQualifier | None = None  # built for the first observation's landmarks
        self._rect_cache: tuple | None = None
        self._guard_for = None
        self.filter.reset()
        self.drive.reset()
        self.status = ControllerStatus(
            "explore",
            self.config.mode,
            self.config.model,
            np.zeros((self.m, self.n)),
            None,
            np.zeros(self.m),
            np.zeros(self.n),
            0,
            u_raw=np.zeros(self.n),
        )

    def reset(self) -> None:
        """Forget the Jacobian estimate and explore again, as a restart would."""
        self.estimator = None
        self._restart()

    #: settings :meth:`set_params` changes on a running controller (the ``live`` ones of ControllerConfig)
    LIVE_SETTINGS = live_fields(ControllerConfig)

    def set_params(self, **changes) -> None:
        """Change settings live (gain, rho, mode, model, ...); validated before anything changes.

        Settings that shape the state built at start-up (filter, estimator, exploration,
        ``dt``) are refused: they take a new controller.
        """
        fixed = set(changes) - set(self.LIVE_SETTINGS)
        if fixed:
            raise ConfigError(f"cannot change {', '.join(sorted(fixed))} on a running controller")
        new = replace(self.config, **changes)
        if new.mode == "extended" and self.phase == "track" and self.rectifier is None:
            raise AVSError("extended mode needs the rectification: call calibrate() with the stereo marks first")
        n_lat = new.latency_ticks
        old_mode = self.config.mode
        self.config = new
        if self.estimator is not None and (old_mode == "dynamic-broyden") != (new.mode == "dynamic-broyden"):
            # into or out of the joint [J | v] estimate: start it from the current J, v = 0
            self.estimator = self._make_estimator(self.estimator.J)
        if isinstance(self.estimator, (RLSJacobian, DynamicRLS)):
            self.estimator.rho = new.rho
        if isinstance(self.estimator, (BroydenJacobian, DynamicBroyden)):
            self.estimator.alpha = new.broyden_alpha
        if n_lat + 1 > self.drive.M:  # the told latency outgrew the model: a longer one, from the told pipeline
            self.drive = self._make_drive(new)
        elif n_lat != self.drive.b0.argmax():
            self.drive.set_told(n_lat)
        if n_lat != len(self._pending):
            # keep the newest commands in flight, as the pipeline outside does
            old = list(self._pending)
            self._pending = deque(([np.zeros(self.n)] * n_lat + old)[-n_lat:] if n_lat else [], maxlen=max(n_lat, 1))
        if "mode" in changes or "model" in changes:
            self.filter.reset()

    @property
    def J(self) -> np.ndarray | None:
        return None if self.estimator is None else self.estimator.J.copy()

    def _make_estimator(self, J0: np.ndarray) -> JacobianEstimator | DynamicEstimator:
        """The mode's estimator from ``J0``: of ``J`` (conventional, extended) or of ``[J | v]``
        with ``v = 0`` (dynamic-broyden); ``config.estimator`` picks RLS or Broyden."""
        if self.config.mode == "dynamic-broyden":
            return make_dynamic_estimator(self.config, J0)
        return make_estimator(self.config, J0)

    # ------------------------------------------------------------------ loop
    def step(self, obs: Observation) -> np.ndarray:
        """One control tick: observation in, joint-velocity command out [rad/s], (n,)."""
        if self.rectifier is None and self.phase == "track" and self.config.mode == "extended":
            raise AVSError(
                "controller not calibrated: extended mode needs calibrate() with the stereo marks before it tracks"
            )
        self._check(obs)
        if self.landmarks is None or self.landmarks.n != len(obs.landmarks_ok):
            self.landmarks = LandmarkQualifier(len(obs.landmarks_ok))
        if self.config.drive_id:
            self.drive.observe(obs.theta, obs.t)
        if self.phase == "explore":
            u = self._explore(obs)
        else:
            u = self._track(obs)
        self.status.u_raw = np.array(u, dtype=float)
        u = self._guard(obs.theta, u)
        if self.config.latency_ticks > 0:
            self._pending.append(u.copy())
        self.drive.commanded(u)
        self._prev = obs
        self.status.u = u.copy()
        return u

    def _check(self, obs: Observation) -> None:
        """Refuse an observation whose arrays do not fit together, before any state changes
        (numpy would broadcast some misfits into a silently wrong answer)."""
        L = obs.landmarks_ok.shape[0] if isinstance(obs.landmarks_ok, np.ndarray) else -1
        shapes = (
            (obs.landmarks_left, (L, 2), np.float64),
            (obs.landmarks_right, (L, 2), np.float64),
            (obs.landmarks_ok, (L,), np.bool_),
            (obs.target_left, (2,), np.float64),
            (obs.target_right, (2,), np.float64),
            (obs.theta, (self.n,), np.float64),
        )
        for a, shape, dtype in shapes:
            if not (isinstance(a, np.ndarray) and a.shape == shape and a.dtype == dtype):
                raise AVSError(
                    "observation arrays must be float64 landmarks_left and landmarks_right (L, 2), bool "
                    f"landmarks_ok (L,), float64 target_left and target_right (2,) and theta ({self.n},); got "
                    + ", ".join(
                        f"{getattr(a, 'dtype', type(a).__name__)} {getattr(a, 'shape', '')}" for a, _, _ in shapes
                    )
                )

    def _explore(self, obs: Observation) -> np.ndarray:
        """Exploratory joint moves with the target still; J0 by least squares (METHOD Sec. 5)."""
        if obs.target_ok and np.isfinite(obs.x_o).all():
            self._explore_data.append((obs.theta.copy(), obs.x_o.copy()))
        if self._move_i < len(self._moves):
            self._move_i += 1
            return self._moves[self._move_i - 1] / self.config.dt
        if self._flush < self.config.latency_ticks + 2:
            self._flush += 1
            return np.zeros(self.n)  # let the pipeline flush
        # the target is still: every pose seen is x_o = x_0 + J (theta - theta_0) + noise, so the
        # poses' deviations from their mean give J with each image's noise once (the changes
        # from tick to tick would carry it twice, and a lagging drive makes them small)
        th = np.array([t for t, _ in self._explore_data]).reshape(-1, self.n)
        xs = np.array([x for _, x in self._explore_data]).reshape(-1, self.m)
        J0 = None
        if len(th) > self.n:
            try:
                J0, rel_se = jacobian_from_exploration(th - th.mean(axis=0), xs - xs.mean(axis=0), with_error=True)
            except ValueError:
                J0 = None
        if J0 is None:
            self._restart()
            self.status.notice = "exploration failed (target not tracked); exploring again"
            return np.zeros(self.n)
        c = self.config
        if rel_se > c.explore_rel_se and self._cycles < c.explore_max_cycles:
            # the images are too noisy for the steps taken: another cycle before J0 is trusted,
            # its steps twice as long and each held for EXPLORE_DWELL ticks (a lagging or
            # acceleration-bound drive reaches the pose, and the pose is seen more than once)
            more = exploration_moves(self.n, 2.0 * c.explore_step, hold=self.EXPLORE_DWELL)
            self._moves = np.vstack([self._moves, more])
            self._cycles += 1
            self._flush = 0
            self._move_i += 1
            self.status.notice = f"exploring on: the Jacobian's relative standard error is {rel_se:.2f}"
            return more[0] / c.dt
        self.estimator = self._make_estimator(J0)
        self.phase = "track"
        self.theta_home = obs.theta.copy()
        self.filter.reset()
        self.status.phase = "track"
        self.status.J = J0.copy()
        self.status.notice = (
            f"exploration ended after {self._cycles} cycles with the Jacobian's relative standard error at "
            f"{rel_se:.2f} (asked: {c.explore_rel_se:g})"
            if rel_se > c.explore_rel_se
            else ""
        )
        return np.zeros(self.n)

    #: ticks each step of an exploration cycle past ``explore_cycles`` is held
    EXPLORE_DWELL = 2

    def longest_exploration_ticks(self) -> int:
        """The ticks an exploration takes at most with these settings, if it does not restart:
        ``explore_max_cycles`` cycles, those past ``explore_cycles`` with held steps, each
        followed by the pipeline's flush."""
        c = self.config
        base = len(exploration_moves(self.n, c.explore_step))
        held = len(exploration_moves(self.n, c.explore_step, hold=self.EXPLORE_DWELL))
        extra = c.explore_max_cycles - c.explore_cycles
        return c.explore_cycles * base + extra * held + c.explore_max_cycles * (c.latency_ticks + 2)

    def _track(self, obs: Observation) -> np.ndarray:
        c = self.config
        prev = self._prev
        est = self.estimator
        x_o = obs.x_o
        status = self.status
        status.mode, status.model = c.mode, c.model
        status.x_prime = None
        status.notice = ""
        dynamic = c.mode == "dynamic-broyden"
        if dynamic:
            status.landmarks_used, status.inliers, status.rejected = 0, None, None
            status.fit_residual_px = float("nan")
        if not obs.target_ok or not all_finite(x_o):
            # lost: decay to a stop, freeze the estimate, forget the target's motion
            status.notice = "target lost: slowing to a stop, Jacobian frozen; searching"
            self.filter.reset()
            if dynamic:
                est.forget_velocity()
                status.v_target = est.v
            return 0.5 * self.status.u
        if prev is not None and prev.target_ok and all_finite(prev.x_o):
            dtheta = obs.theta - prev.theta
            if c.mode == "extended":
                split = self._split(prev, obs)
                # judged against the observed change less the target motion the filter expects, not
                # against J dtheta: a Jacobian gone wrong would reject the VSTIFs that correct it
                # (ff_fill keeps the filter taught on rejected ticks; without it, J dtheta as before)
                if c.ff_fill:
                    expected = x_o - prev.x_o - self._v_ff() * (obs.t - prev.t)
                else:
                    expected = est.J @ dtheta
                if split is not None and not self._plausible(split, expected):
                    status.notice = (
                        f"VSTIF from {status.landmarks_used} usable landmarks implausible (geometry too "
                        f"weak): Jacobian frozen this tick, {self._no_vstif_ff}"
                    )
                    split = None
                if split is not None:
                    if not self._fallback:  # a weaker stand-in model does not teach the estimator
                        est.update(dtheta, split.dx_self_epipolar)
                    status.x_prime = split.x_prime.copy()
                    status.fit_residual_px = split.fit_residual_px
                    self.filter.update(split.dx_target)
                    self._coast = 0
                else:
                    # no VSTIF: measure the target's motion by the Jacobian (ff_fill), or coast on
                    # the last estimate for a moment, then drop it
                    self._coast += 1
                    if c.ff_fill:
                        # the target's motion by the Jacobian as taught so far: the filter's path
                        # keeps this tick's motion, and the noise of x_o(k) still cancels in it
                        # against the next tick's split (eq. 27 carries x_o(k) into x'_o(k+1))
                        self.filter.update(x_o - prev.x_o - est.J @ dtheta)
                    elif self._coast > self.COAST_TICKS:
                        self.filter.reset()
                    if not status.notice:
                        status.notice = (
                            f"fewer than 3 usable landmarks: no VSTIF, Jacobian frozen this tick, {self._no_vstif_ff}"
                        )
            elif dynamic:
                est.update(dtheta, x_o - prev.x_o, obs.t - prev.t)  # dx = J dtheta + v dt
            else:
                est.update(dtheta, x_o - prev.x_o)
        v_ro = self._v_ff() if c.mode == "extended" else est.v if dynamic else None
        a_ro = getattr(self.filter, "acceleration", None) if c.mode == "extended" else None
        ahead = self.drive.ahead() if c.drive_id else None
        u, v_ro = servo_command(c, est.J, self.x_od, x_o, obs.theta, v_ro, self._pending, self.theta_home, ahead, a_ro)
        status.v_target = v_ro
        status.J = est.J.copy()
        return u

    def _v_ff(self) -> np.ndarray:
        """The target's image velocity to feed forward [px/s], (m,): the filter's estimate ``v``,
        with ``ff_shrink`` weighed by what the filter knows of it, per coordinate
        :math:`v \\, v^2 / (v^2 + \\sigma_v^2)` (:math:`\\sigma_v^2` the IMM's velocity variance; the
        Wiener weight of a signal of power :math:`v^2` in noise :math:`\\sigma_v^2`): a velocity
        the filter is sure of is fed forward whole, one of the size of its noise mostly not."""
        v = self.filter.velocity
        var = getattr(self.filter, "velocity_variance", None)
        if not self.config.ff_shrink or var is None:
            return v
        v2 = v * v
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.where(v2 > 0, v2 / (v2 + var), 0.0)
        return v * w

    #: ticks the target-motion estimate is kept without a VSTIF before it is dropped (ff_fill off)
    COAST_TICKS = 15

    @property
    def _no_vstif_ff(self) -> str:
        """What a tick without a VSTIF feeds forward, for its notice."""
        return "the target's motion by the Jacobian" if self.config.ff_fill else "coasting on the target's motion"

    @staticmethod
    def _plausible(split: VSTIFSplit, dx_expected: np.ndarray) -> bool:
        """Does the VSTIF's self-motion agree, loosely, with the self-motion expected
        otherwise (the observed change less the target's motion as filtered)?"""
        expected = dx_expected.tolist()
        miss = math.dist(split.dx_self_epipolar.tolist(), expected)
        return math.isfinite(miss) and miss <= 5.0 + 0.5 * math.hypot(*expected)

    def _rectified(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        """Rectified landmarks and target of ``obs``, (L+1, 3) (target last), and which rows
        are usable, (L+1,): tracked and finite (the target's row always: the caller checks
        it). Each observation is rectified once: this tick's result is kept for the next
        tick's ``prev``."""
        cached = self._rect_cache
        if cached is not None and cached[0] is obs:
            return cached[1], cached[2]
        px = np.empty((len(obs.landmarks_ok) + 1, 4))  # [x_l, y_l, x_r, y_r]: landmarks, then the target
        px[:-1, :2] = obs.landmarks_left
        px[:-1, 2:] = obs.landmarks_right
        px[-1] = obs.x_o
        q = self.rectifier.xyd(px)  # a NaN pixel, or one sent to infinity, gives a non-finite row
        ok = np.isfinite(q).all(axis=1)
        ok[:-1] &= obs.landmarks_ok
        ok[-1] = True
        self._rect_cache = (obs, q, ok)
        return q, ok

    def _split(self, prev: Observation, obs: Observation) -> VSTIFSplit | None:
        """The VSTIF split (eqs. 24-27) with the landmarks qualified as references
        (:mod:`~avs_viz.controller.landmarks`); ``None`` without a usable fit.

        With too few landmarks for the configured model the ``paper`` model (3) stands in
        (and the estimator is not taught, see ``_track``); with fewer than 3 there is no
        VSTIF. Per tick this is one rectification (the previous observation's is kept) and
        one transition fit, more only when a landmark is left out or judged.
        """
        c = self.config
        q_prev, ok_prev = self._rectified(prev)
        q_obs, ok_obs = self._rectified(obs)
        status = self.status
        fit = self.landmarks.fit(q_prev, ok_prev, q_obs, ok_obs, c.model, c.landmark_gate_px)
        self._fallback = fit.model != c.model
        if fit.too_few:
            status.landmarks_used = fit.n_usable
            return None
        if self._fallback:
            status.notice = (
                f"only {fit.n_usable} usable landmarks: the {c.model} model falls back to the paper's "
                "3x3 model, Jacobian frozen"
            )
        if fit.target_pred is None:
            return None
        split = split_rectified(self.rectifier, fit.target_pred, q_prev[-1], prev.x_o, obs.x_o, fit.residual_px)
        status.landmarks_used = fit.n_kept
        status.inliers = fit.kept
        status.rejected = self.rejected.copy()
        if not status.notice and self.rejected.any():
            ids = np.flatnonzero(self.rejected)
            status.notice = f"landmark{'s' if len(ids) > 1 else ''} {', '.join(map(str, ids))} rejected: not stationary"
        return split

    def _guard(self, theta: np.ndarray, u: np.ndarray) -> np.ndarray:
        """No non-finite or out-of-limit command ever leaves the controller.

        A command faster than ``u_max`` times a joint's velocity limit is scaled down, all
        joints by one factor (the direction is kept); a joint within the margin of a limit
        (0.02 rad plus the distance it covers across the latency) is not driven further into
        it. ``status.guard_clipped`` is 1 when either happened this tick.
        """
        u = np.asarray(u, dtype=float)
        self.status.guard_clipped = 0
        if u.shape != (self.n,) or not all_finite(u):
            self.status.notice = "non-finite command suppressed"
            return np.zeros(self.n)
        c = self.config
        if self._guard_for is not c:
            lim = self.limits
            vmax = c.u_max * np.asarray(lim.velocity)  # (n,) [rad/s]
            margin = 0.02 + vmax * c.dt * (c.latency_ticks + 1)  # (n,) [rad]
            self._guard_for = c
            self._guard_lims = (1.0 / vmax, lim.upper - margin, lim.lower + margin)
        inv_vmax, hi, lo = self._guard_lims
        scale = (np.abs(u) * inv_vmax).max()
        clipped = scale > 1.0
        if clipped:
            u = u / scale
        stop = ((theta >= hi) & (u > 0)) | ((theta <= lo) & (u < 0))
        if stop.any():
            u = np.where(stop, 0.0, u)
            clipped = True
        self.status.guard_clipped = int(clipped)
        return u


AHEAD_FF = 0.5


def servo_command(
    c: ControllerConfig,
    J: np.ndarray,
    x_od: np.ndarray,
    x_o: np.ndarray,
    theta: np.ndarray,
    v_ro: np.ndarray | None,
    pending,
    theta_home: np.ndarray | None,
    ahead: tuple[np.ndarray, float] | None = None,
    a_ro: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The control law of eq. 29 with latency prediction and a null-space posture term.

    .. math:: u = \\hat J^+ (K (x_{od} - x_{pred}) - \\dot x'_{ro}) + (I - \\hat J^+ \\hat J) w, \\quad
              w = k_n (\\theta_h - \\theta) \\min(1, w_{max} / \\|k_n (\\theta_h - \\theta)\\|_\\infty)

    where :math:`x_{pred} = x_o + \\sum_i \\hat J u_i T + N T \\dot x'_{ro}` is the feature
    predicted to the moment the command takes effect (``u_i`` the ``N`` commands in flight,
    ``N`` = latency ticks), ``K = gain * I``, :math:`\\hat J^+` the damped pseudo-inverse
    (:func:`damped_pinv`) and the posture pull ``w`` bounded to ``w_max = null_speed_max``.
    With the drive identified (``ahead``, :class:`~.predictor.DriveModel`) the told pipeline
    gives way to what the controller measured:
    :math:`x_{pred} = x_o + \\hat J \\Delta\\theta_{ahead} + H \\dot x'_{ro}`, the joint motion
    still to come from the commands in flight and the mean delay ``H`` of the new command's effect.

    Args:
        c: the settings (gain, damping, latency, null gain, dt).
        J: Jacobian estimate, (m, n) [px/rad].
        x_od, x_o: desired and measured feature, (m,) [px].
        theta: joint values, (n,) [rad].
        v_ro: target image velocity [px/s] to feed forward, (m,); ``None`` for conventional AVS.
        pending: the commands issued but not yet applied, oldest first, each (n,) [rad/s].
        theta_home: posture the null-space term pulls towards, (n,) or ``None``.
        ahead: ``(Delta theta_ahead (n,) [rad], H [s])`` from the identified drive, or ``None``:
            the told pipeline (``pending`` and ``latency_ticks``).

    Returns:
        ``(u, v_ro)``: joint velocity (n,) [rad/s] before clamping, and the feed-forward used.
    """
    J = np.asarray(J, dtype=float)
    m, n = J.shape
    v = np.zeros(m) if v_ro is None else np.array(v_ro, dtype=float)
    x_od, x_o, theta = np.asarray(x_od, dtype=float), np.asarray(x_o, dtype=float), np.asarray(theta, dtype=float)
    home = None if theta_home is None else np.asarray(theta_home, dtype=float)
    home_ok = home is None or home.shape == (n,)
    if not (x_od.shape == x_o.shape == v.shape == (m,) and theta.shape == (n,) and home_ok):
        raise ValueError(
            f"servo_command: J {J.shape} needs x_od, x_o, v_ro ({m},) and theta, theta_home ({n},); got "
            f"{x_od.shape}, {x_o.shape}, {v.shape}, {theta.shape}, {None if home is None else home.shape}"
        )
    x_pred = x_o
    if ahead is not None:
        dtheta_ahead, horizon = ahead
        x_pred = x_o + J @ dtheta_ahead + v * horizon
        if a_ro is not None:
            a = np.asarray(a_ro, dtype=float)
            x_pred = x_pred + a * (0.5 * horizon * horizon)
            v = v + a * (horizon + AHEAD_FF * c.dt)
    elif c.latency_ticks > 0:
        in_flight = sum(pending, np.zeros(n))  # sum of the commands in flight, (n,) [rad/s]
        x_pred = x_o + J @ in_flight * c.dt + v * (c.latency_ticks * c.dt)
    J_pinv = damped_pinv(J, c.damping)  # (n, m)
    u = J_pinv @ (c.gain * (x_od - x_pred) - v)
    if c.null_gain > 0 and home is not None:
        w = c.null_gain * (home - theta)  # (n,)
        w_max = np.abs(w).max()
        if w_max > c.null_speed_max:  # a far posture is pulled back at a bounded speed
            w *= c.null_speed_max / w_max
        u += w - J_pinv @ (J @ w)  # (I - J^+ J) w
    return u, v


def damped_pinv(J: np.ndarray, damping: float) -> np.ndarray:
    """Selectively damped pseudo-inverse of ``J`` (m, n) -> (n, m).

    With the SVD :math:`J = \\sum_i \\sigma_i u_i v_i^T` and :math:`\\epsilon = \\mathrm{damping} \\,
    \\sigma_{max}`:

    .. math::

        J^+ = \\sum_i g_i \\, v_i u_i^T, \\quad
        g_i = \\begin{cases} 1/\\sigma_i & \\sigma_i \\ge \\epsilon \\\\
                            \\sigma_i / \\epsilon^2 & \\sigma_i < \\epsilon \\end{cases}

    Singular values at or above ``eps`` are inverted exactly; below it the gain
    ``sigma / (sigma^2 + lambda^2)`` with ``lambda^2 = eps^2 - sigma^2`` falls linearly to
    zero, continuous at ``eps``. Well-conditioned directions keep their exact inverse (the
    feed-forward is not attenuated there); weak ones (the depth direction of a 10 cm stereo
    baseline, the near-duplicate rows ``y1 ~ y2``) are suppressed instead of amplifying
    noise. A singular value below ``1e-15 sigma_max`` (rounding) is a null direction: gain 0.

    For ``m <= n`` and ``damping >= 1e-4`` the same from the ``m x m`` eigendecomposition
    ``J J^T = U diag(sigma^2) U^T``: :math:`J^+ = J^T U \\, \\mathrm{diag}(1 / \\max(\\sigma^2,
    \\epsilon^2)) \\, U^T`, a third of the SVD's cost. Squaring loses nothing that is kept:
    the eigenvalues carry an absolute error of ~1e-16 sigma_max^2, and every kept one is
    at least ``eps^2`` >= 1e-8 sigma_max^2. Where ``J J^T`` would over- or underflow
    (entries beyond ~1e140 or below ~1e-140) the SVD is used. A zero or non-finite ``J``
    gives zeros.
    """
    J = np.asarray(J, dtype=float)
    if J.ndim != 2:
        raise ValueError(f"damped_pinv expects a 2-D matrix, got shape {J.shape}")
    m, n = J.shape
    J_max = np.abs(J).max(initial=0.0)
    if not 0.0 < J_max < math.inf:  # zero, empty or not finite (NaN compares false)
        return np.zeros((n, m))
    if damping >= 1e-4 and m <= n and 1e-140 < J_max < 1e140:
        lam, U = np.linalg.eigh(J @ J.T)  # ascending sigma^2
        return J.T @ ((U / np.maximum(lam, damping * damping * lam[-1])) @ U.T)
    U, sigma, Vt = np.linalg.svd(J, full_matrices=False)
    eps = damping * sigma[0]
    gain = np.zeros_like(sigma)
    live = sigma > 1e-15 * sigma[0]
    gain[live] = 1.0 / sigma[live]
    weak = live & (sigma < eps)
    gain[weak] = sigma[weak] / eps / eps  # (eps * eps would underflow for a tiny J)
    return (Vt.T * gain) @ U.T
