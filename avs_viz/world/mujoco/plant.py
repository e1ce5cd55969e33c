"""The arm's joint-velocity interface in MuJoCo over a control period (world side).

:class:`MujocoPlant` offers what the run loop asks of :class:`~avs_viz.world.plant.JointPlant`
(``command(u, t_image)``, ``delay_s``, ``retune``) and moves the MuJoCo arm: each physics step
(``model.opt.timestep``, a whole number of them per control period) the command in force is the
velocity loops' set point (:mod:`avs_viz.world.mujoco.drive`), and a queued command takes
effect at the physics step nearest to its switch time (within half a step, about 0.5 ms).
The joints' lag, overshoot and coupling are MuJoCo's dynamics of the arm under those loops.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ...interface import JointLimits
from .delay import CommandQueue


@dataclass(frozen=True)
class MujocoStep:
    """What one control period of the plant did.

    Attributes:
        q: joints at its end, (n,) [rad].
        w: joint velocities at its end, (n,) [rad/s].
        excess_rad: how far ``q + u dt`` of a command in force (as given) would have left the
            joint limits [rad] (0 inside): MuJoCo's limit constraints stop the joints there.
        speed_frac: the largest ``max_i |u_i| / v_i`` of the commands in force, as given.
        finite: every command in force was finite and of the arm's shape.
        switches: commands that took effect during the period.
        q_at: joints at the times asked for (``advance(..., at=...)``), (K, n) [rad], linear
            between physics steps (before the period: its start); ``None`` when none were asked for.
    """

    q: np.ndarray
    w: np.ndarray
    excess_rad: float
    speed_frac: float
    finite: bool
    switches: int
    q_at: np.ndarray | None = None


class MujocoPlant:
    """Delayed joint-velocity commands driving a MuJoCo arm.

    Args:
        model, data: the compiled scene and its state (the plant steps ``data``).
        qpos_adr, dof_adr: the arm joints' addresses in ``qpos`` / ``qvel``, (n,).
        limits: the arm's joint and velocity limits.
        delay_s: the true camera-to-command delay [s].
        substeps: physics steps per control period.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        qpos_adr: np.ndarray,
        dof_adr: np.ndarray,
        limits: JointLimits,
        delay_s: float,
        substeps: int,
    ):
        self.model, self.data = model, data
        self.qpos_adr, self.dof_adr = np.asarray(qpos_adr), np.asarray(dof_adr)
        self.limits = limits
        self.n = len(limits.lower)
        self.substeps = int(substeps)
        self.queue = CommandQueue(limits, delay_s)
        self.config = None

    @property
    def delay_s(self) -> float:
        return self.queue.delay_s

    @property
    def pending(self) -> int:
        return self.queue.pending

    @property
    def u_active(self) -> np.ndarray:
        return self.queue.active.u.copy()

    def retune(self, config, delay_s: float) -> None:
        """A new delay between ticks (the kinematic plant's lag and acceleration settings have
        no meaning here: MuJoCo's dynamics make the lag; ``config`` is kept for reference)."""
        self.config = config
        self.queue.set_delay(delay_s)

    def command(self, u: np.ndarray, t_image: float) -> float:
        """Queue a command computed from the image taken at ``t_image`` [s]; returns its switch time [s]."""
        return self.queue.command(u, t_image)

    def advance(self, t0: float, dt: float, at: np.ndarray | None = None) -> MujocoStep:
        """Step the physics over ``[t0, t0 + dt]`` [s] (``substeps`` steps), switching commands
        at the step nearest to each one's time.

        ``at``: times [s] at which the joints are also wanted (the exposure of the image taken at
        ``t0 + dt``), (K,): the joints recorded at every physics step, interpolated linearly
        between them (a step is about 1 ms); times before ``t0`` get the joints at ``t0``."""
        m, d, q_adr = self.model, self.data, self.qpos_adr
        h = dt / self.substeps
        q_start = d.qpos[q_adr].copy()
        q_steps = None if at is None else np.empty((self.substeps + 1, self.n))  # (S + 1, n)
        if q_steps is not None:
            q_steps[0] = q_start
        in_force = [self.queue.active]
        switches = 0
        for k in range(self.substeps):
            got = self.queue.due(t0 + (k + 0.5) * h)  # nearest step boundary: within h/2 of the switch
            if got:
                switches += len(got)
                in_force.extend(got)
            d.ctrl[: self.n] = self.queue.active.u
            mujoco.mj_step(m, d)
            if q_steps is not None:
                q_steps[k + 1] = d.qpos[q_adr]
        lo, hi = self.limits.lower, self.limits.upper
        excess = 0.0
        for c in in_force:
            q_raw = q_start + c.u_raw * dt
            excess = max(excess, float((q_raw - hi).max()), float((lo - q_raw).max()))
        return MujocoStep(
            d.qpos[q_adr].copy(),
            d.qvel[self.dof_adr].copy(),
            max(excess, 0.0),
            max(c.speed_frac for c in in_force),
            all(c.finite for c in in_force),
            switches,
            None if at is None else _interpolate(q_steps, t0, h, np.asarray(at, dtype=float).reshape(-1)),
        )


def _interpolate(q_steps: np.ndarray, t0: float, h: float, times: np.ndarray) -> np.ndarray:
    """Joints at ``times`` (K,) [s] from ``q_steps`` (S + 1, n), the joints at ``t0 + k h``,
    linearly between steps, held at the ends; (K, n)."""
    x = np.clip((times - t0) / h, 0.0, len(q_steps) - 1.0)
    i = np.minimum(np.floor(x).astype(int), len(q_steps) - 2)
    a = (x - i)[:, None]
    return (1.0 - a) * q_steps[i] + a * q_steps[i + 1]
