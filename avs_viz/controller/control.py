"""The adaptive binocular visual-servoing controller (paper Sec. 4, eq. 29).

The controller sees an :class:`Observation` (tracked pixels and joint values) and nothing
else: no arm model, no intrinsics, no baseline, no hand-eye pose, no target path. Its
knowledge is the :class:`~avs_viz.config.ControllerConfig`, the robot's published joint
limits and, once, the pixel positions of marks seen by both cameras for rectification.

Per tick :class:`AVSController` puts the parts together:

1. exploring (:mod:`.exploration`), small joint moves until the initial Jacobian is fitted
   (the target's own motion fitted beside it); then, tracking,
2. the mode (:mod:`.modes`, ``config.mode``) teaches the estimate and says what to feed
   forward: conventional AVS the whole observed change and nothing, extended AVS the VSTIF's
   self-motion (eqs. 21-26) and the target's filtered image motion (eq. 27,
   :mod:`.target_motion`), dynamic Broyden ``[J | v]`` and its ``v``;
3. the control law (:mod:`.law`, eq. 29): ``u = J^+ (K (x_od - x_pred) - v_ro)`` with a damped
   pseudo-inverse, the feature predicted across the latency (by the identified drive,
   :mod:`.predictor`, or the told pipeline), plus a null-space pull towards the start posture;
4. the guard (:mod:`.guard`) clamps the command to the joint speed and position limits.

Only a tracking tick of a mode that needs it (extended) needs the rectifier:
:meth:`AVSController.calibrate` may come at any time before the first one (the exploration
and the other modes run without it).
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace

import numpy as np

from ..errors import AVSError, ConfigError
from ..interface import JointLimits, Observation
from ..settings import live_fields
from .checks import all_finite
from .config import ControllerConfig
from .dynamic_broyden import DynamicBroyden, DynamicEstimator, DynamicRLS
from .exploration import Exploration, longest_exploration_ticks
from .guard import Guard
from .jacobian import BroydenJacobian, JacobianEstimator, RLSJacobian
from .landmarks import LandmarkQualifier
from .law import damped_pinv, servo_command
from .modes import Mode, mode_class
from .modes.extended import ExtendedMode
from .predictor import DriveModel
from .status import ControllerStatus
from .stereo import StereoRectifier
from .target_motion import TargetMotionFilter, make_target_filter
from .vstif import VSTIFSplit

__all__ = ["AVSController", "ControllerStatus", "TargetMotionFilter", "damped_pinv", "servo_command"]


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
        self._x_od_for: tuple | None = None  # (config.x_od, image_size) that _x_od is for
        self.rectifier: StereoRectifier | None = None
        self.estimator: JacobianEstimator | None = None
        self.filter = make_target_filter(self.m, config)
        self.drive = self._make_drive(config)
        self.guard = Guard(limits)
        self._restart()

    def _make_drive(self, c: ControllerConfig) -> DriveModel:
        """The drive model of ``c``: ``drive_lags`` ticks, at least one more than the told latency."""
        return DriveModel(
            self.n, c.dt, max(c.drive_lags, c.latency_ticks + 1), c.latency_ticks, c.drive_forget, c.drive_prior
        )

    # ------------------------------------------------------------------ set-up
    @property
    def x_od(self) -> np.ndarray:
        """The desired feature ``[x1, y1, x2, y2]`` [px]: ``config.x_od``, else the image centres
        (read-only; kept while the settings and the image size stay)."""
        key = (self.config.x_od, self.image_size)
        if self._x_od_for != key:
            if self.config.x_od is not None:
                x_od = np.array(self.config.x_od, dtype=float)
            else:
                w, h = self.image_size
                x_od = np.array([w / 2.0, h / 2.0, w / 2.0, h / 2.0])
            x_od.setflags(write=False)
            self._x_od_for, self._x_od = key, x_od
        return self._x_od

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
        return rect

    @property
    def rejected(self) -> np.ndarray | None:
        """(L,) landmarks rejected as not stationary (``None`` before the first observation)."""
        return None if self.landmarks is None else self.landmarks.rejected

    def _restart(self) -> None:
        self.phase = "explore"
        self.exploration = Exploration(self.n, self.m, self.config)
        self._modes: dict[str, Mode] = {}  # each mode used since the start, with its state
        self._prev: Observation | None = None
        self._prev_seen = False  # was the target seen (tracked, finite) in _prev?
        self._pending: deque[np.ndarray] = deque(maxlen=max(self.config.latency_ticks, 1))
        for _ in range(self.config.latency_ticks):
            self._pending.append(np.zeros(self.n))
        self.theta_home: np.ndarray | None = None
        self.landmarks: LandmarkQualifier | None = None  # built for the first observation's landmarks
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

    @property
    def mode(self) -> Mode:
        """The mode ``config.mode`` names (:mod:`.modes`), with its state since the start."""
        return self._mode_named(self.config.mode)

    def _mode_named(self, name: str) -> Mode:
        """The mode ``name``, built on first use; a mode switched away from and back keeps its
        state (a restart forgets every mode's)."""
        mode = self._modes.get(name)
        if mode is None:
            mode = self._modes[name] = mode_class(name)(self)
        return mode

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
        if mode_class(new.mode).needs_rectifier and self.phase == "track" and self.rectifier is None:
            raise AVSError(f"{new.mode} mode needs the rectification: call calibrate() with the stereo marks first")
        n_lat = new.latency_ticks
        old_mode = self.mode
        self.config = new
        if self.estimator is not None and old_mode.estimate != self.mode.estimate:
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
        """The mode's estimator from ``J0`` (:meth:`.modes.Mode.make_estimator`)."""
        return self.mode.make_estimator(self.config, J0)

    # ------------------------------------------------------------------ loop
    def step(self, obs: Observation) -> np.ndarray:
        """One control tick: observation in, joint-velocity command out [rad/s], (n,)."""
        if self.rectifier is None and self.phase == "track" and self.mode.needs_rectifier:
            raise AVSError(
                f"controller not calibrated: {self.config.mode} mode needs calibrate() with the stereo marks "
                "before it tracks"
            )
        self._check(obs)
        if self.landmarks is None or self.landmarks.n != len(obs.landmarks_ok):
            self.landmarks = LandmarkQualifier(len(obs.landmarks_ok))
        if self.config.drive_id:
            self.drive.observe(obs.theta, obs.t)
        seen = obs.target_ok and all_finite(obs.x_o)  # once per observation: next tick's prev too
        if self.phase == "explore":
            u = self._explore(obs)
        else:
            u = self._track(obs, seen)
        self.status.u_raw = np.array(u, dtype=float)
        u = self._guard(obs.theta, u)
        if self.config.latency_ticks > 0:
            self._pending.append(u.copy())
        self.drive.commanded(u)
        self._prev, self._prev_seen = obs, seen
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
        """A tick of the exploration (:class:`.exploration.Exploration`); at its end, tracking
        starts from its ``J0``; if it failed, it starts again."""
        tick = self.exploration.step(obs, self.config)
        if tick.failed:
            self._restart()
            self.status.notice = "exploration failed (target not tracked); exploring again"
            return tick.u
        if tick.notice is not None:
            self.status.notice = tick.notice
        if tick.J0 is not None:
            self.estimator = self._make_estimator(tick.J0)
            self.phase = "track"
            self.theta_home = obs.theta.copy()
            self.filter.reset()
            self.status.phase = "track"
            self.status.J = tick.J0.copy()
        return tick.u

    def longest_exploration_ticks(self) -> int:
        """The ticks an exploration takes at most with these settings, if it does not restart
        (:func:`.exploration.longest_exploration_ticks`)."""
        return longest_exploration_ticks(self.n, self.config)

    @property
    def _cycles(self) -> int:
        """Exploration cycles planned so far."""
        return self.exploration.cycles

    def _track(self, obs: Observation, seen: bool) -> np.ndarray:
        """A tracking tick (``seen``: the target tracked, its feature finite): the mode learns
        from the step and says what to feed forward, and eq. 29 (:func:`.law.servo_command`) commands."""
        c = self.config
        prev = self._prev
        est = self.estimator
        x_o = obs.x_o
        status = self.status
        status.mode, status.model = c.mode, c.model
        status.x_prime = None
        status.notice = ""
        mode = self.mode
        mode.begin_tick()
        if not seen:
            # lost: decay to a stop, freeze the estimate, forget the target's motion
            status.notice = "target lost: slowing to a stop, Jacobian frozen; searching"
            self.filter.reset()
            mode.target_lost()
            return 0.5 * self.status.u
        if self._prev_seen:
            mode.learn(prev, obs)
        v_ro, a_ro = mode.feed_forward()
        ahead = self.drive.ahead() if c.drive_id else None
        u, v_ro = servo_command(c, est.J, self.x_od, x_o, obs.theta, v_ro, self._pending, self.theta_home, ahead, a_ro)
        status.v_target = v_ro
        status.J = est.J.copy()
        return u

    def _guard(self, theta: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The guard (:class:`.guard.Guard`) on ``u``; ``status.guard_clipped`` is 1 when it
        scaled the command or stopped a joint this tick."""
        u, clipped, notice = self.guard(self.config, theta, u)
        self.status.guard_clipped = clipped
        if notice:
            self.status.notice = notice
        return u

    # ------------------------------------------------------------------ extended mode's parts, by their old names
    def _split(self, prev: Observation, obs: Observation) -> VSTIFSplit | None:
        """The VSTIF split of ``prev`` -> ``obs`` (:meth:`.modes.extended.ExtendedMode.split`)."""
        return self._extended.split(prev, obs)

    def _rectified(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        """``obs`` rectified (:meth:`.modes.extended.ExtendedMode.rectified`)."""
        return self._extended.rectified(obs)

    @property
    def _rect_cache(self) -> tuple | None:
        return self._extended.rect_cache

    def _v_ff(self) -> np.ndarray:
        """Extended mode's feed-forward velocity (:meth:`.modes.extended.ExtendedMode.v_ff`)."""
        return self._extended.v_ff()

    @property
    def _extended(self) -> ExtendedMode:
        return self._mode_named("extended")
