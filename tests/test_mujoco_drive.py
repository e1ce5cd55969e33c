"""The MuJoCo arm's velocity loops: measured step response against docs/mujoco.md, limits.

The step response is measured again on the compiled model and compared with the table the
docs give (rise within 0.1 ms, overshoot within 0.5 percentage points, final within 0.002,
coupling within 0.01, peak torque within 0.2 N m), and every joint's rise lies within a real arm's velocity interface
(1.6-16 ms, docs/hardware.md).
"""

from pathlib import Path

import numpy as np
import pytest

import avs_viz.world.mujoco  # noqa: F401  (picks the offscreen GL backend before MuJoCo is imported)

mujoco = pytest.importorskip("mujoco")

from avs_viz.config import WorldConfig  # noqa: E402
from avs_viz.errors import ConfigError  # noqa: E402
from avs_viz.world.mujoco.drive import DriveConfig  # noqa: E402
from avs_viz.world.mujoco.response import step_response  # noqa: E402
from avs_viz.world.mujoco.world import MujocoWorld  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs" / "mujoco.md"


def documented() -> dict[str, list[tuple[float, ...]]]:
    """The step-response table of docs/mujoco.md: per arm, per joint (k_v, rise [ms],
    overshoot [%], final, coupling, peak torque [N m])."""
    rows: dict[str, list[tuple[float, ...]]] = {}
    for line in DOCS.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 8 and cells[0] in ("panda", "ur5") and cells[1].isdigit():
            rows.setdefault(cells[0], []).append(tuple(float(c) for c in cells[2:]))
    return rows


@pytest.mark.parametrize("arm", ["panda", "ur5"])
def test_the_step_response_is_what_the_docs_say(arm):
    table = documented()[arm]
    w = MujocoWorld(WorldConfig(arm=arm), np.random.default_rng(0))
    s = w.scene
    assert len(table) == w.n_joints
    for j, (kv, rise_ms, overshoot_pc, final, coupling, torque) in enumerate(table):
        r = step_response(w.model, s.qpos_adr, s.dof_adr, w.q0, j, 0.2, 0.1)
        assert s.kv[j] == pytest.approx(kv, abs=0.05)
        assert r.rise63_s * 1e3 == pytest.approx(rise_ms, abs=0.1)
        assert r.overshoot * 100 == pytest.approx(overshoot_pc, abs=0.5)
        assert r.final == pytest.approx(final, abs=0.002)
        assert r.coupling == pytest.approx(coupling, abs=0.01)
        assert r.peak_torque == pytest.approx(torque, abs=0.2)
        assert 1.6e-3 <= r.rise63_s <= 16e-3


def test_the_control_period_is_a_whole_number_of_physics_steps():
    w = MujocoWorld(WorldConfig(), np.random.default_rng(0))
    assert w.scene.substeps == 33
    assert w.physics_dt * w.scene.substeps == pytest.approx(1.0 / 30.0, abs=1e-15)
    assert w.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert np.all(w.model.dof_armature[w.scene.dof_adr] == 0.1)


def test_a_large_step_saturates_at_the_urdf_effort():
    """Joint 2 of the panda (87 N m) asked for its velocity limit at once: the applied torque
    (gravity compensation included) stops at the effort, and the rise is slower."""
    w = MujocoWorld(WorldConfig(), np.random.default_rng(0))
    s = w.scene
    small = step_response(w.model, s.qpos_adr, s.dof_adr, w.q0, 1, 0.2, 0.1)
    big = step_response(w.model, s.qpos_adr, s.dof_adr, w.q0, 1, 2.0, 0.1)
    assert big.peak_torque == pytest.approx(87.0, abs=1e-6)
    assert big.rise63_s > 1.5 * small.rise63_s


def test_drive_settings_are_checked():
    for bad in (dict(tau_s=0.0), dict(armature=-1.0), dict(physics_dt_s=0.1), dict(integrator="leapfrog")):
        with pytest.raises(ConfigError):
            DriveConfig(**bad)
    assert DriveConfig(physics_dt_s=0.002).substeps(1.0 / 30.0) == 17
