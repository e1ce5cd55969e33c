"""The velocity loops' step response, measured on MuJoCo's arm (world side, for docs and tests).

From rest at a posture, one joint's command steps to ``amplitude`` (the others held at zero)
and MuJoCo's physics runs at its own step. Measured on that joint's velocity ``w(t)``: the 63 %
rise time (the time constant of a first-order lag; linear between physics steps), the
overshoot ``max w / amplitude - 1``, the velocity at the end relative to the command, and the
coupling: the largest speed the step drives on the other joints, relative to the command.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class StepResponse:
    """One joint's response to a velocity step.

    Attributes:
        joint: the joint's index (0-based, base to flange).
        amplitude: the step [rad/s].
        rise63_s: time to 63 % of the step [s].
        overshoot: ``max w / amplitude - 1``, 0 when ``w`` never passes the command.
        final: ``w / amplitude`` at the end of the run.
        coupling: ``max |w_k| / amplitude`` over the other joints ``k``.
        peak_torque: the largest torque the actuator applied to the joint [N m], gravity
            compensation included, after the joint's torque limit.
    """

    joint: int
    amplitude: float
    rise63_s: float
    overshoot: float
    final: float
    coupling: float
    peak_torque: float


def step_response(
    model: mujoco.MjModel,
    qpos_adr: np.ndarray,
    dof_adr: np.ndarray,
    q0: np.ndarray,
    joint: int,
    amplitude: float = 0.2,
    duration: float = 0.1,
) -> StepResponse:
    """Step joint ``joint``'s velocity command to ``amplitude`` [rad/s] from rest at ``q0`` (n,)
    [rad] for ``duration`` [s]; the model's own state is not touched (a fresh ``MjData``)."""
    d = mujoco.MjData(model)
    d.qpos[qpos_adr] = q0
    mujoco.mj_forward(model, d)
    n = len(qpos_adr)
    steps = max(2, round(duration / model.opt.timestep))
    w = np.zeros((steps + 1, n))
    torque = 0.0
    d.ctrl[:n] = 0.0
    d.ctrl[joint] = amplitude
    for k in range(steps):
        mujoco.mj_step(model, d)
        w[k + 1] = d.qvel[dof_adr]
        torque = max(torque, abs(float(d.qfrc_actuator[dof_adr[joint]])))
    r = w[:, joint] / amplitude
    t = np.arange(steps + 1) * model.opt.timestep
    i = int(np.argmax(r >= 0.63))
    rise = np.nan if r[i] < 0.63 else float(np.interp(0.63, r[i - 1 : i + 1], t[i - 1 : i + 1]))
    others = np.delete(w, joint, axis=1)
    return StepResponse(
        joint,
        float(amplitude),
        rise,
        max(0.0, float(r.max() - 1.0)),
        float(r[-1]),
        float(np.abs(others).max() / abs(amplitude)),
        torque,
    )
