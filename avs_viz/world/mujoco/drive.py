"""The joint-velocity interface of a real arm, as MuJoCo actuators under the arm's dynamics.

Each joint gets a velocity loop, MuJoCo's ``velocity`` actuator

.. math::

    \\tau_i = \\operatorname{clip}\\big(k_{v,i} (u_i - \\dot q_i) + g_i(q), \\pm \\tau_{max,i}\\big)

with the command ``u`` clipped to the URDF's velocity limit (``ctrlrange``), gravity
compensated through the actuators as an arm's controller does (``gravcomp = 1`` on every
body, ``actuatorgravcomp`` on every joint, so ``g(q)`` counts against the torque limit), and
the torque limited to the URDF's ``effort`` (the joint's ``actfrcrange``). The lag, overshoot
and coupling between joints then come from the arm's rigid-body dynamics, not from a formula.

Gains: ``k_{v,i} = M_{ii}(q_0) / tau`` with ``M`` MuJoCo's joint-space inertia (the links'
URDF inertias plus the assumed rotor inertia ``armature``) at the start posture, so each loop
alone would be a first-order lag of time constant ``tau`` there. The URDF has no rotor inertia;
0.1 kg m^2 is an assumption (a harmonic-drive joint's reflected rotor inertia is of that
order), and it also keeps the loop on the light wrist joints stable at a 1 ms step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from ...errors import ConfigError


@dataclass(frozen=True)
class DriveConfig:
    """Settings of the velocity loops and the physics.

    Attributes:
        tau_s: the loops' time constant at the start posture [s]; 8 ms lies within a real arm's
            velocity interface (1.6 ms libfranka's filter to 16 ms ViSP's, ``docs/hardware.md``).
        armature: rotor inertia added to every joint [kg m^2] (an assumption: the URDF has none).
        physics_dt_s: the physics step [s] wanted; the world takes the nearest step that divides the
            control period into a whole number of steps (1/30 s: 33 steps of 1/990 s).
        integrator: MuJoCo's integrator; ``implicitfast`` treats the loops' damping implicitly.
        contacts: MuJoCo's contacts (off: the arm never touches the scene, and a real arm's
            adjacent links do not collide).
    """

    tau_s: float = 0.008
    armature: float = 0.1
    physics_dt_s: float = 0.001
    integrator: str = "implicitfast"
    contacts: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tau_s) and 1e-4 <= self.tau_s <= 1.0):
            raise ConfigError(f"velocity loop time constant must be in [0.1, 1000] ms, got {self.tau_s * 1e3:g} ms")
        if not (math.isfinite(self.armature) and self.armature >= 0):
            raise ConfigError(f"armature must be >= 0 kg m^2, got {self.armature}")
        if not (math.isfinite(self.physics_dt_s) and 1e-5 <= self.physics_dt_s <= 0.01):
            raise ConfigError(f"physics step must be in [0.01, 10] ms, got {self.physics_dt_s * 1e3:g} ms")
        if self.integrator not in ("implicitfast", "implicit", "Euler", "RK4"):
            raise ConfigError(f"unknown integrator {self.integrator!r}")

    def substeps(self, control_dt: float) -> int:
        """Physics steps per control period ``control_dt`` [s]: the whole number nearest to
        ``control_dt / physics_dt_s`` (at least 1)."""
        return max(1, round(control_dt / self.physics_dt_s))


def add_velocity_drives(spec: mujoco.MjSpec, joints: tuple[str, ...], velocity_limit: np.ndarray, cfg: DriveConfig):
    """Armature, gravity compensation and one velocity actuator per joint, into ``spec``.

    The actuators' gains are placeholders here: :func:`set_gains` sets them on the compiled
    model (they need its inertia at the start posture).
    """
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    for name, v in zip(joints, velocity_limit):
        j = spec.joint(name)
        j.armature = cfg.armature
        j.actgravcomp = True
        if not np.any(j.actfrcrange):
            raise ConfigError(f"joint {name} has no effort limit in the URDF")
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act = spec.add_actuator(name=f"{name}_velocity", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_velocity(kv=1.0)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-float(v), float(v)]


def set_gains(model: mujoco.MjModel, q0: np.ndarray, joint_ids: np.ndarray, tau_s: float) -> np.ndarray:
    """Set every velocity actuator's ``k_v = M_ii(q_0) / tau`` on ``model``; returns ``k_v`` (n,) [N m s/rad].

    ``joint_ids``: the joints (in actuator order); ``M`` includes the armature.
    """
    data = mujoco.MjData(model)
    data.qpos[model.jnt_qposadr[joint_ids]] = q0
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    dof = model.jnt_dofadr[joint_ids]
    kv = M[dof, dof] / tau_s
    model.actuator_gainprm[: len(kv), 0] = kv
    model.actuator_biasprm[: len(kv), 2] = -kv
    return kv
