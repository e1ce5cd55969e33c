"""The study files that replaced bench/'s table runners (compare, start-up, held-out start-up,
dynamic Broyden): each parses to the runs its header names, a tiny run of one of its cells
works through the engine and its report has the table; the start-up's metrics
(``RunResult.started``, ``posture_offset_rad``) against computations made here; the start-up
diagnosis script on one run.

Tiny runs use geometric vision and 1.5 s (the settling time is 1 s).
"""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from avs_viz import experiments as st
from avs_viz.config import resolve
from avs_viz.sim import Simulation

ROOT = Path(__file__).resolve().parents[1]
STUDIES = ROOT / "assets" / "studies"


def _study(name: str) -> st.Study:
    return st.load_study(STUDIES / f"{name}.toml")


def _tiny(study: st.Study, **grid) -> st.Study:
    """One cell of ``study`` (``grid`` picks its values), seed 0, geometric vision, 1.5 s."""
    base = dict(study.base, vision="geometric", duration=1.5)
    if "vision" in study.grid:
        base.pop("vision")
    return st.studyfile.with_changes(study, base=base, grid={**study.grid, **grid}, seeds=(study.seeds[0],))


def test_compare_is_plant_x_speed_x_mode_on_five_paired_seeds():
    s = _study("compare")
    assert len(s.runs) == 2 * 6 * 2 * 5 == 120
    assert s.axes["plant"] == ["paper", "ideal"] and s.axes["mode"] == ["conventional", "extended"]
    assert s.axes["speed"] == [150, 300, 600, 750, 900, 1200]
    paper = resolve(next(r.settings for r in s.runs if r.settings.get("plant") == "paper"))
    assert paper.world.servo_tau_s > 0 and paper.world.vision == "geometric" and paper.duration == 20
    assert {o.metric for o in s.outputs} == {"mean_error_px", "max_error_px", "lost"}


def test_startup_is_noise_x_vision_x_setup_on_twenty_seeds_of_three_seconds():
    s = _study("startup")
    assert len(s.runs) == 4 * 2 * 2 * 20 == 320 and s.seeds == tuple(range(20))
    assert s.axes["noise"] == [0.3, 1, 2, 3] and s.axes["vision"] == ["render", "geometric"]
    assert s.axes["variant"] == ["default", "paper"]
    paper = resolve(next(r.settings for r in s.runs if dict(r.cell)["variant"] == "paper"))
    default = resolve(next(r.settings for r in s.runs if dict(r.cell)["variant"] == "default"))
    assert (paper.controller.model, paper.world.landmarks) == ("paper", 3)
    assert (default.controller.model, default.world.landmarks) == ("projective", 12)
    assert {resolve(r.settings).duration for r in s.runs} == {3.0}
    metrics = {o.metric for o in s.outputs}
    assert {"started", "lost", "uncalibrated_ticks", "calibration_residual_px", "posture_offset_rad"} <= metrics


def test_startup_heldout_is_seeds_20_to_59_the_pull_now_against_before():
    s = _study("startup_heldout")
    assert s.seeds == tuple(range(20, 60)) and len(s.runs) == 2 * 2 * 40
    now = resolve(next(r.settings for r in s.runs if dict(r.cell)["variant"] == "now"))
    before = resolve(next(r.settings for r in s.runs if dict(r.cell)["variant"] == "before"))
    assert (now.controller.null_gain, now.controller.null_speed_max) == (2.0, 0.3)
    assert (before.controller.null_gain, before.controller.null_speed_max) == (0.5, float("inf"))
    assert now.world.vision == before.world.vision == "render" and now.duration == 3.0


def test_dynamic_broyden_runs_are_table1_runs():
    """The same settings as assets/studies/table1.toml's variants: every run a Table 1 run (its key)."""
    s = _study("dynamic_broyden")
    assert len(s.runs) == 2 * 6 * 3 * 3 == 108
    t1 = _study("table1")
    render = {r.key for r in t1.runs}
    geometric = {r.key for r in st.studyfile.with_changes(t1, base=dict(t1.base, vision="geometric")).runs}
    assert {r.key for r in s.runs} <= render | geometric
    modes = {dict(r.cell)["variant"]: resolve(r.settings).controller.mode for r in s.runs}
    assert modes == {"conventional": "conventional", "extended": "extended", "dynamic-broyden": "dynamic-broyden"}


@pytest.mark.parametrize(
    "name, grid, head",
    [
        ("compare", {"plant": ["paper"], "speed": [600]}, "| plant | speed | mode = conventional | mode = extended |"),
        ("startup", {"noise": [2]}, "| variant | vision | noise = 2 |"),
        ("startup_heldout", {"noise": [3]}, "| noise | variant = now | variant = before |"),
        ("dynamic_broyden", {"vision": ["geometric"], "speed": [300]}, "| vision | speed | variant = conventional |"),
    ],
)
def test_one_cell_runs_and_its_report_has_the_table(tmp_path, name, grid, head):
    s = _tiny(_study(name), **grid)
    if name == "startup":  # one vision, both set-ups
        s = st.studyfile.with_changes(s, grid={**s.grid, "vision": ["geometric"]})
    res = st.run_study(s, tmp_path, jobs=1)
    assert res.computed == len(s.unique_runs()) >= 2
    rows = st.read_rows(tmp_path)
    assert all(r["error"] is None and r["started"] is True for r in rows.values())
    md = (tmp_path / "report.md").read_text()
    for o in s.outputs:
        assert f"## {o.title or o.metric}" in md
    assert head in md
    # the first output's table holds the rows' values (one seed: a cell's mean is its value)
    o = s.outputs[0]
    section = md.split(f"## {o.title or o.metric}", 1)[1].split("\n## ", 1)[0]
    for r in s.unique_runs():
        assert st.report._fmt(float(rows[r.key][o.metric])) in section


def test_a_refused_run_counts_as_not_started(tmp_path, monkeypatch):
    """A run that raises at its start (here: a refused calibration, injected at 900 mm/s) has a
    row with ``started`` false and no other metric; the report's ``started`` cell counts it as
    0 (not as a missing value), its ``lost`` cell has no value."""
    from avs_viz import sim
    from avs_viz.errors import RectificationError

    real = sim.Simulation.calibrate

    def calibrate(self):
        if self.run_config.world.speed_mm_s == 900:
            raise RectificationError("injected refusal")
        return real(self)

    monkeypatch.setattr(sim.Simulation, "calibrate", calibrate)
    text = """
name = "refused"
seeds = 2
[base]
vision = "geometric"
duration = 1.5
[grid]
speed = [300, 900]
[[output]]
metric = "started"
against = ["speed"]
[[output]]
metric = "lost"
against = ["speed"]
"""
    s = st.parse_study(text)
    res = st.run_study(s, tmp_path, jobs=1)  # in this process: the patch applies
    assert res.failed == 2
    rows = st.read_rows(tmp_path).values()
    bad = [r for r in rows if r["settings"]["speed"] == 900]
    good = [r for r in rows if r["settings"].get("speed") == 300]
    assert len(bad) == len(good) == 2
    assert all(r["started"] is False and "injected refusal" in r["error"] for r in bad)
    assert all(r["lost"] is None and r["posture_offset_rad"] is None for r in bad)
    assert all(r["started"] is True and r["error"] is None for r in good)
    md = (tmp_path / "report.md").read_text()
    started, lost = md.split("## started", 1)[1].split("## lost", 1)
    assert "| 300 | 1 [1, 1] |" in started and "| 900 | 0 [0, 0] |" in started
    assert "| 900 | – (0/2) |" in lost


def test_posture_offset_is_the_largest_joint_distance_from_the_start_posture():
    """Against the joints read off the world before the run and after it, computed here; the
    noise-driven commands turn the arm further than a noise-free run does."""
    offsets = {}
    for noise in (0.0, 3.0):
        sim = Simulation(resolve({"vision": "geometric", "duration": 2.0, "seed": 1, "noise": noise}))
        q_start = np.array(sim.world.truth.q, dtype=float, copy=True)
        r = sim.run()
        q_end = np.array(sim.world.truth.q, dtype=float)
        expected = max(abs(a - b) for a, b in zip(q_end.tolist(), q_start.tolist()))
        assert r.posture_offset_rad == pytest.approx(expected, rel=0, abs=1e-15)
        assert r.started is True and r.to_json()["posture_offset_rad"] == r.posture_offset_rad
        offsets[noise] = r.posture_offset_rad
    assert 0 < offsets[0.0] < offsets[3.0]


@pytest.fixture(scope="module")
def diagnose():
    spec = importlib.util.spec_from_file_location("startup_diagnose", ROOT / "bench" / "calibration" / "diagnose.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop(spec.name, None)


def test_the_diagnosis_runs_a_study_with_another_calibration(diagnose, tmp_path, capsys):
    """One-view calibration of the paper's 8 marks at 3 px is refused (not started); the exact
    calibration of the same run starts."""
    study = tmp_path / "s.toml"
    study.write_text(
        'name = "d"\nseeds = 1\n[base]\nvision = "geometric"\nduration = 1.5\nscene = "paper"\n'
        '[grid]\nnoise = [3]\n[[output]]\nmetric = "started"\nagainst = ["noise"]\n'
    )
    rows = tmp_path / "rows.jsonl"
    assert diagnose.main(["--study", str(study), "--calibration", "one-view", "exact", "--json", str(rows)]) == 0
    got = {r["calibration"]: r for r in map(json.loads, rows.read_text().splitlines())}
    assert got["one-view"]["started"] is False and got["one-view"]["error"]
    assert got["exact"]["started"] is True and got["exact"]["lost"] in (True, False)
    out = capsys.readouterr().out
    assert "| noise | one-view: started | one-view: not lost | exact: started | exact: not lost |" in out
    assert "| 3 | 0/1 | 0/1 | 1/1 |" in out
