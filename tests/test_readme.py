"""The README's Python examples run as printed (so the API they show is the real one)."""

import re
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def _run_example(code: str, capsys) -> tuple[dict, str]:
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)
    return ns, capsys.readouterr().out


def test_the_simulation_example_runs_and_reports_its_errors(capsys):
    """The first example prints the run's mean and max error, which are the README's metric
    (the left-image error of the tracking ticks after 1 s of settling) over the records it
    collects, one per tick; the same seed gives the same numbers; extended AVS at 600 mm/s keeps
    the target within a few pixels (measured 2.65 px mean, 17.7 px max; bounds about twice),
    below conventional AVS on the same run."""
    code = _python_blocks()[0]
    ns, out = _run_example(code, capsys)
    result, sim, errors = ns["result"], ns["sim"], ns["errors"]
    assert out == f"extended: mean {result.mean_error_px:.2f} px, max {result.max_error_px:.2f} px\n"
    assert result.mode == "extended" and not result.lost
    track = [r for r in sim.records if r.phase == "track"]
    assert len(errors) == len(sim.records) == sim.exploration_ticks + len(track)
    assert len(track) == result.steps == 150  # 5 s at 30 Hz after the exploration
    t0 = sim.exploration_ticks * sim.dt
    settled = np.array([r.error_px for r in track if r.t - t0 >= 1.0 - 1e-9])
    assert len(settled) == 120
    assert result.mean_error_px == pytest.approx(settled.mean(), rel=1e-12)
    assert result.max_error_px == pytest.approx(settled.max(), rel=1e-12)
    assert 0.5 < result.mean_error_px < 5.3 and result.max_error_px < 35.0
    again, out_again = _run_example(code, capsys)
    assert out_again == out and again["errors"] == errors
    assert '"mode": "extended"' in code
    conv, _ = _run_example(code.replace('"mode": "extended"', '"mode": "conventional"'), capsys)
    assert conv["result"].mode == "conventional"
    assert result.mean_error_px < 0.5 * conv["result"].mean_error_px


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
    # joint velocities [rad/s] within the published limits (the guard's share of them), and moving:
    # a fresh controller's first command is its first exploration move
    assert np.all(np.abs(u) <= limits.velocity + 1e-12) and np.abs(u).max() > 0
