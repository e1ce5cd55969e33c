"""The contracts between the world, the run loop and the controller, owned by no side.

The vision front end reports :class:`TrackedFeatures` (pixels only); with the measured
joint values and time they make the :class:`Observation` the controller receives;
:class:`JointLimits` is the robot's spec sheet. :class:`World` is what the run loop
(:class:`~avs_viz.sim.Simulation`) talks to: an arm with two cameras that takes joint
commands and gives back what its sensors saw. :class:`Truth` is what only a simulated
world can add (true projections, the true Jacobian, where the target is), for the metrics
and the demo's drawing; a real arm has none. Nothing here holds the world's truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from .errors import ConfigError


@dataclass(frozen=True)
class TrackedFeatures:
    """What the vision front end reports for one pair of images.

    Attributes:
        target_left, target_right: tracked target centre in each image, (2,) [px].
        target_ok: the tracker has the target in both images.
        landmarks_left, landmarks_right: tracked landmarks, (L, 2) [px].
        landmarks_ok: per landmark, tracked in both images, (L,).
    """

    target_left: np.ndarray
    target_right: np.ndarray
    target_ok: bool
    landmarks_left: np.ndarray
    landmarks_right: np.ndarray
    landmarks_ok: np.ndarray

    @cached_property
    def x_o(self) -> np.ndarray:
        """Target feature ``[x1, y1, x2, y2]`` [px] (read-only)."""
        x = np.concatenate([self.target_left, self.target_right])
        x.setflags(write=False)
        return x


@dataclass(frozen=True, kw_only=True)
class Observation(TrackedFeatures):
    """What the controller receives each tick: tracked features, joint values and time;
    copies, never views of world state.

    Attributes:
        t: time [s].
        theta: measured joint values, (n,) [rad].
    """

    t: float
    theta: np.ndarray


@dataclass(frozen=True)
class JointLimits:
    """The robot's published joint limits (a spec sheet, not its kinematics)."""

    lower: np.ndarray  # (n,) [rad]
    upper: np.ndarray  # (n,) [rad]
    velocity: np.ndarray  # (n,) [rad/s]

    def __post_init__(self):
        lo, hi, v = (np.asarray(a, dtype=float) for a in (self.lower, self.upper, self.velocity))
        if not (lo.shape == hi.shape == v.shape and lo.ndim == 1):
            raise ConfigError("joint limits must be three arrays of the same length")
        if not (np.all(hi > lo) and np.all(v > 0)):
            raise ConfigError("joint limits need upper > lower and positive velocity limits")


class StepCheck(NamedTuple):
    """What the drives had to correct of the commands in force over the last step, measured
    on the commands as given (before the drives' clamps); a real arm's driver reports it.

    Attributes:
        finite: the commands had the arm's shape and only finite values (else they were
            ignored: the joints held).
        speed_frac: ``max_i |u_i| / v_i``, the command's speed as a fraction of the joint's
            velocity limit; above 1 the drive clipped it.
        excess_rad: how far ``theta + u T`` would have left the joint limits [rad]; 0 when
            inside, above 0 when the drive stopped a joint at its limit.
    """

    finite: bool = True
    speed_frac: float = 0.0
    excess_rad: float = 0.0


@runtime_checkable
class Truth(Protocol):
    """What a simulated world knows and a real one does not: read by the metrics and the
    demo's drawing, never by the controller. Its methods return copies; ``q`` is the world's
    own array (read it, never write it).

    A world without it (``World.truth is None``) runs the same; its run reports no error
    metrics (``null``). The demo draws a truth that also has the kinematic world's drawing
    hooks (``arm``, ``camera``, ``static_markers()``, ``scene_markers()``, ``target_marker()``,
    ``background_plane()``: :class:`avs_viz.world.world.World`); headless runs need only these.
    """

    @property
    def q(self) -> np.ndarray:
        """The true joint values now, (n,) [rad]."""
        ...

    #: the joint values at the start, (n,) [rad] (the posture metric: ``posture_offset_rad``)
    q0: np.ndarray

    def target_position(self) -> np.ndarray:
        """The target's true position now, (3,) [m] (world frame)."""
        ...

    def true_features(self, points: np.ndarray) -> np.ndarray:
        """Where world points (K, 3) [m] project now: ``[x1, y1, x2, y2]`` [px] each, (K, 4);
        the target's position gives the true feature ``x_o``, its position a tick ago the
        true VSTIF ``x'`` (eq. 14)."""
        ...

    def true_jacobian(self) -> np.ndarray:
        """The true image Jacobian ``dx_o/dtheta`` now, the target held still, (4, n) [px/rad]."""
        ...

    def camera_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """``(T_world_cam_left, T_world_cam_right)`` now, (4, 4) each (OpenCV camera axes)."""
        ...


@runtime_checkable
class World(Protocol):
    """An arm with two cameras, as the run loop sees it: joint commands and time in, what the
    sensors saw out. Connect your own arm and cameras by implementing it
    (``docs/design.md``, "Connecting your own arm and cameras").

    One tick of :class:`~avs_viz.sim.Simulation`, in this order::

        obs = world.sense()              # None: the image pair was lost
        u = controller.step(obs)         # (skipped when obs is None)
        marks = world.calibration_marks()  # while the controller calibrates
        world.command(u, obs.t)          # queued: takes effect the world's delay after t
        world.step()                     # the world moves on by dt
        world.last_step                  # what the drives corrected
        world.start_target()             # once, when the controller starts tracking

    Attributes:
        dt: the period of a tick [s] (the cameras' frame period).
        n_joints: the arm's joints.
        image_size: ``(width, height)`` of both images [px].
        t: the world's clock [s]: the time the next :meth:`sense` is taken at.
        t_track: time since :meth:`start_target` [s] (0 before).
        last_step: the :class:`StepCheck` of the last :meth:`step`.
        truth: the :class:`Truth` of a simulated world; ``None`` for a real one.
    """

    dt: float

    @property
    def n_joints(self) -> int: ...

    @property
    def image_size(self) -> tuple[int, int]: ...

    @property
    def t(self) -> float: ...

    @property
    def t_track(self) -> float: ...

    @property
    def last_step(self) -> StepCheck: ...

    @property
    def truth(self) -> Truth | None: ...

    def joint_limits(self) -> JointLimits:
        """The arm's published joint limits (a spec sheet, given to the controller)."""
        ...

    def sense(self) -> Observation | None:
        """Take the image pair now and track it: the :class:`Observation` (copies, never views
        of the world's state), or ``None`` when the pair was lost (a frame drop: no pixels,
        no joint values this tick)."""
        ...

    def calibration_marks(self) -> tuple[np.ndarray, np.ndarray]:
        """The marks (landmarks, calibration marks) found in both images at the current pose:
        ``(pts_left, pts_right)``, (K, 2) each [px], row ``k`` the same mark; pooled by the run
        into the rectification (``docs/calibration.md``). Called at the start pose first,
        then at poses the run chooses."""
        ...

    def command(self, u: np.ndarray, t_image: float) -> None:
        """Queue the joint-velocity command ``u`` (n,) [rad/s] computed from the image taken at
        ``t_image`` [s]: it takes effect the world's camera-to-command delay after that image
        (the delay queue of a real arm's driver), and holds until the next one does."""
        ...

    def step(self) -> None:
        """Advance by ``dt``: the joints move under the commands in force (clamped by the
        drives, see :attr:`last_step`), the target moves once started."""
        ...

    def start_target(self) -> None:
        """Tracking begins: the target starts along its path (a real target ignores it)."""
        ...

    def apply(self, config: Any) -> None:
        """Take new world settings between ticks (the demo's live changes: path, speed,
        noise, plant, frame drops, ...): ``config`` is the run's whole, validated
        :class:`~avs_viz.config.WorldConfig` (this module knows no configuration, hence
        ``Any``). A world takes what it models and ignores the rest; it raises
        ``ConfigError`` and changes nothing when a change cannot be made now."""
        ...

    def images(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Copies of the last image pair the cameras took, ``None`` when the world has none
        (geometric vision projects instead of rendering)."""
        ...

    def close(self) -> None:
        """Release the world's threads and devices (safe to call twice)."""
        ...
