"""The README's Python examples run as printed (so the API they show is the real one)."""

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_the_simulation_example_runs_and_reports_its_errors(capsys):
    code = _python_blocks()[0]
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)
    out = capsys.readouterr().out
    assert "extended: mean" in out
    assert ns["result"].mode == "extended" and np.isfinite(ns["result"].mean_error_px)
    assert len(ns["errors"]) == len(ns["sim"].records) > 0


def test_the_controller_example_takes_pixels_from_any_source():
    """The second example's names are filled from a simulated world's sensors (as a user's
    own robot and tracker would give them); the controller returns one command per joint."""
    from avs_viz.config import RunConfig
    from avs_viz.sim import Simulation

    sim = Simulation(RunConfig(duration=2.0, seed=0).with_(vision="geometric"))
    limits = sim.world.joint_limits()
    marks_left, marks_right = sim.world.calibration_marks()
    obs = sim.observe()
    ns = dict(
        lower=limits.lower,
        upper=limits.upper,
        velocity=limits.velocity,
        marks_left=marks_left,
        marks_right=marks_right,
        t=obs.t,
        theta=obs.theta,
        tl=obs.target_left,
        tr=obs.target_right,
        ll=obs.landmarks_left,
        lr=obs.landmarks_right,
        ok=obs.landmarks_ok,
    )
    exec(compile(_python_blocks()[1], "README.md", "exec"), ns)
    u = ns["u"]
    assert u.shape == (sim.world.n_joints,) and np.isfinite(u).all()
