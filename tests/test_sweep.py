"""Table 1 is the study file assets/studies/table1.toml, run as any study: resumable, the paper's
numbers beside ours, any RunConfig it is given expressed as settings."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from avs_viz import experiments as st
from avs_viz.config import RunConfig, settings_of
from avs_viz.experiments.table1 import CONTROLLERS, run_sweep, table1_study

ROOT = Path(__file__).resolve().parents[1]


def test_the_built_in_sweep_is_the_shipped_table1_study():
    shipped = st.load_study(ROOT / "assets" / "studies" / "table1.toml")
    built = table1_study({}, range(3))
    assert [r.key for r in built.runs] == [r.key for r in shipped.runs]
    # the study's own text, written into the output folder, reads back to the same runs
    assert [r.key for r in st.parse_study(built.source).runs] == [r.key for r in built.runs]
    # the committed Table 1 rows are these runs
    committed = st.read_rows(ROOT / "docs" / "table1")
    assert {r.key for r in shipped.runs} == set(committed)
    assert len(built.runs) == 6 * len(CONTROLLERS) * 3 == 6 * 4 * 3
    assert shipped.axes["variant"] == [c.key for c in CONTROLLERS]


def test_settings_of_a_run_config_build_it_again():
    run = RunConfig(duration=2.0, seed=7).with_(
        vision="geometric",
        speed_mm_s=450.0,
        noise_px=0.5,
        latency_ticks=2,
        occlusions=(("landmark", 3, 1.0, 1.5),),
        moving_landmark=1,
    )
    s = settings_of(run)
    assert st.config_from_settings(s) == run
    assert s["seed"] == 7 and s["world.occlusions"] == [["landmark", 3, 1.0, 1.5]]
    # a setting without a flag goes under its path
    s = settings_of(RunConfig(duration=2.0, settle_s=0.5).with_(null_gain=0.5))
    assert s == {"duration": 2.0, "run.settle_s": 0.5, "controller.null_gain": 0.5, "seed": 0}
    assert st.config_from_settings(s) == RunConfig(duration=2.0, settle_s=0.5).with_(null_gain=0.5)


def test_sweep_resumes_and_grows(tmp_path):
    base = {"vision": "geometric", "duration": 1.5, "seed": 2}
    doc = run_sweep(base, tmp_path, seeds=1, jobs=1, speeds=(150, 900))
    n = 2 * len(CONTROLLERS)  # runs per seed: two speeds x the controllers
    assert (doc["runs_computed"], doc["runs_reused"]) == (n, 0)
    assert doc["settings"]["first_seed"] == 2 and doc["settings"]["vision"] == "geometric"
    assert {r["settings"]["seed"] for r in doc["runs"]} == {2}
    again = run_sweep(base, tmp_path, seeds=1, jobs=1, speeds=(150, 900))
    assert (again["runs_computed"], again["runs_reused"]) == (0, n)
    assert again["table"] == doc["table"]
    more = run_sweep(base, tmp_path, seeds=2, jobs=1, speeds=(150, 900))  # seed 3 is new
    assert (more["runs_computed"], more["runs_reused"]) == (n, n)
    assert all(more["table"][c.key]["rows"]["900"]["runs"] == 2 for c in CONTROLLERS)
    lines = (tmp_path / "runs.jsonl").read_text().splitlines()
    assert len(lines) == 2 * n
    assert f"{n} of the runs done before" in (tmp_path / "table1.md").read_text()
    doc_file = json.loads((tmp_path / "table1.json").read_text(), parse_constant=lambda c: 1 / 0)
    assert doc_file["paper"]["900"]["conventional"] is None
    assert doc_file["settings"]["plant"] == "ideal" and "ideal plant" in (tmp_path / "table1.md").read_text()
    again = run_sweep(base, tmp_path, seeds=1, jobs=1, speeds=(150, 900))  # every run done before: no wall time
    assert "Every run was done before" in (tmp_path / "table1.md").read_text()


def test_the_table_names_the_simulated_hardware(tmp_path):
    doc = run_sweep(
        {"vision": "geometric", "duration": 1.5, "plant": "paper", "servo_lag": 30},
        tmp_path,
        seeds=1,
        jobs=1,
        speeds=(300,),
    )
    st_ = doc["settings"]
    assert (st_["plant"], st_["servo_lag_ms"], st_["accel_limit"], st_["target_accel"]) == ("paper", 30.0, 7.5, 5.0)
    assert st_["plant_delay_ms"] == pytest.approx(50.0) and st_["exposure_ms"] == pytest.approx(1e3 / 60)
    text = (tmp_path / "table1.md").read_text()
    assert "plant paper (servo lag 30 ms, acceleration limit 7.5 rad/s^2, true delay 50.0 ms" in text


def test_sweep_from_the_command_line_resumes(tmp_path):
    args = [
        sys.executable,
        str(ROOT / "app.py"),
        "--sweep",
        "--vision",
        "geometric",
        "--duration",
        "1.5",
        "--seeds",
        "1",
        "--jobs",
        "1",
        "--out",
        str(tmp_path),
    ]
    p = subprocess.run(args, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    md = (tmp_path / "table1.md").read_text()
    assert "| 150 | 32.4 | 8.30 | 12.57 |" in md and "| 1200 | 259.2 | 28.60 | fails |" in md
    assert len((tmp_path / "runs.jsonl").read_text().splitlines()) == 6 * len(CONTROLLERS)
    p = subprocess.run(args, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    doc = json.loads((tmp_path / "table1.json").read_text())
    assert (doc["runs_computed"], doc["runs_reused"]) == (0, 6 * len(CONTROLLERS))
