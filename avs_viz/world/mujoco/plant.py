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
    """

    q: np.ndarray
    w: np.ndarray
    excess_rad: float
    speed_frac: float
    finite: bool
    switches: int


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

    def advance(self, t0: float, dt: float) -> MujocoStep:
        """Step the physics over ``[t0, t0 + dt]`` [s] (``substeps`` steps), switching commands
        at the step nearest to each one's time."""
        m, d, q_adr = self.model, self.data, self.qpos_adr
        h = dt / self.substeps
        q_start = d.qpos[q_adr].copy()
        in_force = [self.queue.active]
        switches = 0
        for k in range(self.substeps):
            got = self.queue.due(t0 + (k + 0.5) * h)  # nearest step boundary: within h/2 of the switch
            if got:
                switches += len(got)
                in_force.extend(got)
            d.ctrl[: self.n] = self.queue.active.u
            mujoco.mj_step(m, d)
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
        )
