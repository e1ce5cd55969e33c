"""Studies: settings through the CLI, keys, the report's statistics against values computed
here, then whole tiny studies: in this process, on spawned workers and on a Dask cluster
(identical rows), resumed after a kill, a torn last line, failed runs, traces, bad study files.

Tiny studies use geometric vision and 1.5 s runs (the CLI's settling time is 1 s, so a run
must be longer than that).
"""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from avs_viz import experiments as st
from avs_viz.config import RunConfig
from avs_viz.errors import ConfigError
from avs_viz.experiments.provenance import _commit_label

ROOT = Path(__file__).resolve().parents[1]

TINY = """
name = "tiny"
seeds = 2
[base]
vision = "geometric"
duration = 1.5
[grid]
speed = [300, 900]
mode = ["conventional", "extended"]
[[output]]
metric = "mean_error_px"
against = ["speed"]
by = "mode"
"""


def _app(*args, timeout=120, **kw):
    return subprocess.run(
        [sys.executable, str(ROOT / "app.py"), *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT, **kw
    )


def _strict(text: str) -> dict:
    def refuse(name):
        raise ValueError(f"{name} in strict JSON")

    return json.loads(text, parse_constant=refuse)


def _lines(out: Path) -> list[dict]:
    return [_strict(line) for line in (out / "runs.jsonl").read_text().splitlines()]


def _stable(rows) -> dict:
    """Rows by key without the fields that differ between two runs of the same settings."""
    return {r["key"]: {k: v for k, v in r.items() if k not in st.VOLATILE} for r in rows}


# ---------------------------------------------------------------------------- settings and keys
def test_settings_build_the_same_config_as_written_by_hand():
    run = st.config_from_settings(
        {
            "vision": "geometric",
            "speed": 300,
            "mode": "conventional",
            "duration": 1.5,
            "occlude": ["target:0.5-0.7"],
            "moving_landmark": "2@1",
            "seed": 4,
        }
    )
    want = RunConfig(duration=1.5, seed=4).with_(
        vision="geometric",
        speed_mm_s=300.0,
        mode="conventional",
        occlusions=(("target", 0, 0.5, 0.7),),
        moving_landmark=2,
        moving_landmark_start=1.0,
    )
    assert run == want


def test_keys_depend_on_what_is_run_not_on_how_it_is_written():
    a = st.parse_study(TINY)
    b = st.parse_study(
        TINY.replace("speed = [300, 900]", "speed = [300.0, 900.0]").replace(
            "duration = 1.5", 'duration = 1.5\npath = "line"'
        )
    )  # line is the default path
    assert [r.key for r in a.runs] == [r.key for r in b.runs]
    assert len({r.key for r in a.runs}) == 8  # 2 speeds x 2 modes x 2 seeds
    r = a.runs[0]
    assert r.settings == {"duration": 1.5, "mode": "conventional", "seed": 0, "speed": 300.0, "vision": "geometric"}
    assert r.key == st.run_key(r.settings) and len(r.key) == 12
    # a different seed or setting is a different run
    c = st.parse_study(TINY.replace("seeds = 2", "seeds = [5]"))
    assert not {x.key for x in c.runs} & {x.key for x in a.runs}


def test_variants_are_an_axis_and_equal_variants_share_a_run():
    s = st.parse_study(
        TINY.replace('mode = ["conventional", "extended"]', "").replace('by = "mode"', 'by = "variant"')
        + """
[[variant]]
name = "conv"
mode = "conventional"
[[variant]]
name = "ext"
[[variant]]
name = "ext-again"
mode = "extended"
"""
    )
    assert list(s.axes) == ["speed", "variant"] and s.axes["variant"] == ["conv", "ext", "ext-again"]
    assert len(s.runs) == 12 and len(s.unique_runs()) == 8  # "ext" and "ext-again" are the default mode


# ---------------------------------------------------------------------------- statistics of the report
def test_interval_is_the_t_interval():
    a = [1.0, 2.0, 4.0]
    m, lo, hi = st.interval(a)
    sem = np.std(a, ddof=1) / np.sqrt(3)
    assert m == pytest.approx(7 / 3)
    assert hi - m == pytest.approx(4.302652729911275 * sem)  # t(0.975, 2 dof), from a table
    assert m - lo == pytest.approx(hi - m)
    assert st.interval([3.0]) == (3.0, None, None)
    assert st.interval([]) == (None, None, None)


def test_table_cells_and_paired_differences_from_the_rows():
    s = st.parse_study(TINY.replace("seeds = 2", "seeds = 3"))
    vals = {
        ("conventional", 300): [10.0, 12.0, 14.0],
        ("extended", 300): [4.0, 7.0, 7.0],
        ("conventional", 900): [30.0, 31.0, 35.0],
        ("extended", 900): [9.0, 9.0, 9.0],
    }
    rows = {}
    for r in s.runs:
        c = dict(r.cell)
        rows[r.key] = {"key": r.key, "error": None, "mean_error_px": vals[(c["mode"], c["speed"])][r.seed]}
    lines = st.output_table(s, rows, s.outputs[0])
    assert lines[0] == "| speed | mode = conventional | mode = extended | extended − conventional (paired) |"

    def cell(a):  # mean [low, high] with t(0.975, 2 dof) from a table
        a = np.asarray(a)
        h = 4.302652729911275 * a.std(ddof=1) / np.sqrt(a.size)
        return f"{a.mean():.3g} [{a.mean() - h:.3g}, {a.mean() + h:.3g}]"

    paired = [4 - 10.0, 7 - 12.0, 7 - 14.0]  # seed by seed
    assert lines[2] == f"| 300 | {cell([10, 12, 14])} | {cell([4, 7, 7])} | {cell(paired)} |"
    assert lines[3] == f"| 900 | {cell([30, 31, 35])} | 9 [9, 9] | {cell([-21, -22, -26])} |"
    # a missing run shows as n/N
    del rows[s.runs[0].key]
    assert "(2/3)" in st.output_table(s, rows, s.outputs[0])[2]


# ---------------------------------------------------------------------------- whole studies
def test_tiny_study_rows_report_and_resume(tmp_path):
    s = st.parse_study(TINY)
    res = st.run_study(s, tmp_path, jobs=1)
    assert (res.computed, res.skipped, res.failed) == (8, 0, 0)
    rows = _lines(tmp_path)  # strict JSON, one run a line
    assert len(rows) == 8 and {r["key"] for r in rows} == {r.key for r in s.runs}
    for r in rows:
        assert r["error"] is None and r["steps"] == 45 and r["vision"] == "geometric"
        assert r["key"] == st.run_key(r["settings"]) and r["seed"] == r["settings"]["seed"]
        assert r["version"] and "commit" in r
        assert r["vstif_error_px"] is None if r["mode"] == "conventional" else r["vstif_error_px"] > 0
    ext = [r["mean_error_px"] for r in rows if r["mode"] == "extended" and r["speed_mm_s"] == 900]
    conv = [r["mean_error_px"] for r in rows if r["mode"] == "conventional" and r["speed_mm_s"] == 900]
    assert max(ext) < min(conv)  # the point of the paper, at 900 mm/s
    md = (tmp_path / "report.md").read_text()
    assert "8 of 8 runs done" in md and "| 900 |" in md
    assert (tmp_path / "mean_error_px-vs-speed-by-mode.png").stat().st_size > 1000
    # again: nothing to do; a grown grid runs only its new cells
    assert st.run_study(s, tmp_path, jobs=1).computed == 0
    s2 = st.parse_study(TINY.replace("[300, 900]", "[300, 600, 900]"))
    res = st.run_study(s2, tmp_path, jobs=1)
    assert (res.computed, res.skipped) == (4, 8)
    assert len(_lines(tmp_path)) == 12


def test_local_workers_and_a_dask_cluster_give_the_same_rows(tmp_path):
    distributed = pytest.importorskip("distributed")
    s = st.parse_study(TINY.replace("seeds = 2", "seeds = 1"))
    st.run_study(s, tmp_path / "inline", jobs=1, report=False)
    st.run_study(s, tmp_path / "spawned", jobs=2, report=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        res = st.run_study(s, tmp_path / "dask", scheduler=c.scheduler_address, report=False)
    assert res.computed == 4 and res.workers == 2
    inline = _stable(_lines(tmp_path / "inline"))
    assert len(inline) == 4
    assert _stable(_lines(tmp_path / "spawned")) == inline
    assert _stable(_lines(tmp_path / "dask")) == inline


def test_a_killed_study_resumes_with_only_the_missing_runs(tmp_path):
    # 10 runs of 30 s (about 0.3 s each): slow enough to kill the process in the middle
    text = (
        TINY.replace("seeds = 2", "seeds = 5")
        .replace("duration = 1.5", "duration = 30")
        .replace('mode = ["conventional", "extended"]', "")
        .replace('by = "mode"', "")
    )
    study_file = tmp_path / "s.toml"
    study_file.write_text(text)
    out = tmp_path / "out"
    p = subprocess.Popen(
        [sys.executable, str(ROOT / "app.py"), "--study", str(study_file), "--out", str(out), "--jobs", "1"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    runs = out / "runs.jsonl"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and p.poll() is None:
        if runs.exists() and runs.read_bytes().count(b"\n") >= 3:
            break
        time.sleep(0.01)
    assert p.poll() is None, p.communicate()
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    done = len(_lines(out))
    assert 3 <= done < 10, done
    again = _app("--study", str(study_file), "--out", str(out), "--jobs", "1")
    assert again.returncode == 0, again.stderr
    assert f"{10 - done} runs computed" in again.stdout and f"{done} already in" in again.stdout
    rows = _lines(out)
    assert len(rows) == 10 and len({r["key"] for r in rows}) == 10


def test_a_torn_last_line_is_dropped_and_its_run_redone(tmp_path):
    s = st.parse_study(TINY.replace("seeds = 2", "seeds = 1"))
    st.run_study(s, tmp_path, jobs=1, report=False)
    path = tmp_path / "runs.jsonl"
    text = path.read_text()
    last = text.splitlines()[-1]
    path.write_text(text[: len(text) - len(last) // 2 - 1])  # a process killed mid-line
    assert len(st.read_rows(tmp_path)) == 3
    res = st.run_study(s, tmp_path, jobs=1, report=False)
    assert res.computed == 1
    rows = _lines(tmp_path)  # every line whole again
    assert len(rows) == 4 and rows[-1]["key"] == _strict(last)["key"]


def test_a_run_that_raises_is_a_row_with_its_error(tmp_path, monkeypatch):
    from avs_viz import sim

    real = sim.Simulation.run

    def run(self, *a, **kw):
        if self.run_config.world.speed_mm_s == 900:
            raise ConfigError("injected")
        return real(self, *a, **kw)

    monkeypatch.setattr(sim.Simulation, "run", run)
    s = st.parse_study(TINY.replace("seeds = 2", "seeds = 1"))
    res = st.run_study(s, tmp_path, jobs=1)  # in this process: the patch applies
    assert (res.computed, res.failed) == (4, 2)
    bad = [r for r in _lines(tmp_path) if r["error"]]
    assert len(bad) == 2 and all(r["error"] == "ConfigError: injected" for r in bad)
    assert all(r["mean_error_px"] is None and r["failed"] and r["settings"]["speed"] == 900 for r in bad)
    md = (tmp_path / "report.md").read_text()
    assert "- ConfigError: injected" in md and "| 900 | – (0/1) |" in md


def test_traces_and_rerun_by_key(tmp_path):
    s = st.parse_study("trace = true\n" + TINY.replace("seeds = 2", "seeds = 1").replace("[300, 900]", "[300]"))
    st.run_study(s, tmp_path, jobs=1, report=False)
    rows = {r["key"]: r for r in _lines(tmp_path)}
    key = next(k for k, r in rows.items() if r["mode"] == "extended")
    with open(tmp_path / "traces" / f"{key}.csv") as f:
        trace = list(csv.DictReader(f))
    assert len(trace) == rows[key]["exploration_ticks"] + rows[key]["steps"]
    assert {
        "t",
        "phase",
        "error_px",
        "x_prime_0",
        "x_prime_true_3",
        "vstif_error_px",
        "jacobian_rel_error",
        "u_6",
        "notice",
        "theta_0",
    } <= set(trace[0])
    t = np.array([float(r["t"]) for r in trace])
    assert np.all(np.diff(t) > 0) and trace[0]["phase"] == "explore" and trace[-1]["phase"] == "track"
    settled = [float(r["error_px"]) for r in trace[rows[key]["exploration_ticks"] + 30 :]]  # after 1 s settling
    assert np.mean(settled) == pytest.approx(rows[key]["mean_error_px"], rel=1e-9)
    # the row alone again, from its key (a prefix will do), with its trace
    p = _app("--rerun", key[:8], "--out", str(tmp_path), "--trace", str(tmp_path / "again.csv"))
    assert p.returncode == 0, p.stderr
    assert "extended AVS" in p.stdout and "mean error" in p.stdout
    with open(tmp_path / "again.csv") as f:
        again = list(csv.DictReader(f))
    assert [{k: v for k, v in r.items() if k != "tick_s"} for r in again] == [
        {k: v for k, v in r.items() if k != "tick_s"} for r in trace
    ]


def test_report_is_made_from_the_rows_alone(tmp_path):
    s = st.parse_study(TINY.replace("seeds = 2", "seeds = 1"))
    st.run_study(s, tmp_path, jobs=1)
    (tmp_path / "report.md").unlink()
    (tmp_path / "mean_error_px-vs-speed-by-mode.png").unlink()
    rows = _lines(tmp_path)
    rows[0]["commit"] = "0" * 40  # as if one run had been made at another commit
    before = "".join(json.dumps(r) + "\n" for r in rows)
    (tmp_path / "runs.jsonl").write_text(before)
    p = _app("--report", "--out", str(tmp_path))  # the study copy in the folder
    assert p.returncode == 0, p.stderr
    md = (tmp_path / "report.md").read_text()
    assert "4 of 4 runs done" in md and "mix code versions" in md
    assert (tmp_path / "mean_error_px-vs-speed-by-mode.png").exists()
    assert (tmp_path / "runs.jsonl").read_text() == before  # the report writes no row


def test_two_axes_draw_a_heat_map_of_ratios(tmp_path):
    s = st.parse_study(
        TINY.replace("seeds = 2", "seeds = 1").replace("[grid]", "[grid]\nlatency = [0, 2]")
        + '[[output]]\nmetric = "mean_error_px"\nagainst = ["speed", "latency"]\nby = "mode"\n'
    )
    st.run_study(s, tmp_path, jobs=1)
    md = (tmp_path / "report.md").read_text()
    assert "## mean_error_px against speed and latency, by mode" in md
    assert (tmp_path / "mean_error_px-vs-speed-latency-by-mode.png").stat().st_size > 1000


# ---------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "text, words",
    [
        (TINY.replace("duration = 1.5", "duration 1.5"), ["line 6", "TOML", "Expected '='"]),
        (
            TINY.replace('vision = "geometric"', 'vison = "geometric"'),
            ["line 5", "unknown setting 'vison'", "'vision'"],
        ),
        (
            TINY.replace("[300, 900]", "[300, -10]"),
            ["speed = -10", "speed (world.speed_mm_s) must be in [0, 5000] mm/s, got -10"],
        ),
        (
            TINY.replace('mode = ["conventional", "extended"]', 'mode = ["conventional", "fast"]'),
            ["unknown mode (controller.mode) 'fast'; choose one of"],
        ),
        (
            TINY.replace('metric = "mean_error_px"', 'metric = "mean_eror_px"'),
            ["line 11", "unknown metric", "mean_error_px"],
        ),
        (TINY.replace('by = "mode"', 'by = "noise"'), ["not an axis"]),
        (TINY.replace("[base]", "[base]\nseed = 3"), ["seeds are the study's own"]),
    ],
)
def test_a_bad_study_file_exits_2_with_the_line_and_reason_before_any_run(tmp_path, text, words):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    p = _app("--study", str(f), "--out", str(tmp_path / "out"))
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert "Traceback" not in p.stderr
    for w in words:
        assert w in p.stderr, (w, p.stderr)
    assert not (tmp_path / "out" / "runs.jsonl").exists()


def test_scenario_flags_beside_a_study_are_refused(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(TINY)
    p = _app("--study", str(f), "--out", str(tmp_path / "o"), "--noise", "0.5")
    assert p.returncode == 2 and "[base]" in p.stderr


def test_scheduler_without_distributed_says_how_to_install_it(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(TINY)
    code = (
        "import sys; sys.modules['distributed'] = None\n"
        "from avs_viz.cli import main\n"
        f"sys.exit(main(['--study', {str(f)!r}, '--out', {str(tmp_path / 'o')!r}, '--scheduler', 'tcp://127.0.0.1:1']))"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert p.returncode == 2, p.stderr
    assert 'pip install -e ".[cluster]"' in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "o" / "runs.jsonl").exists()


@pytest.mark.parametrize("name", sorted(p.stem for p in (ROOT / "assets" / "studies").glob("*.toml")))
def test_the_shipped_studies_are_valid(name):
    s = st.load_study(ROOT / "assets" / "studies" / f"{name}.toml")
    assert s.outputs and len(s.unique_runs()) == len(s.runs) > 0


def test_the_envelope_study_runs_what_the_issue_names():
    """4 noises x 3 lags x 3 true delays (untold 0, 33, 67 ms over the assumed tick) x 2 speeds x 2 modes x 5 seeds
    (settings at their default, e.g. the 1 tick of latency, are left out of the canonical settings)."""
    s = st.load_study(ROOT / "assets" / "studies" / "envelope.toml")
    assert len(s.runs) == 4 * 3 * 3 * 2 * 2 * 5
    untold = sorted({round(r.settings["plant_delay"] - 1e3 * r.settings.get("latency", 1) / 30.0, 6) for r in s.runs})
    assert untold == [0.0, 33.333333, 66.666667]
    assert {r.settings["target_accel"] for r in s.runs} == {5.0}


def test_headless_trace_has_a_row_per_tick(tmp_path):
    out = tmp_path / "t.csv"
    p = _app(
        "--headless",
        "--vision",
        "geometric",
        "--duration",
        "1.5",
        "--json",
        str(tmp_path / "r.json"),
        "--trace",
        str(out),
    )
    assert p.returncode == 0, p.stderr
    r = _strict((tmp_path / "r.json").read_text())
    with open(out) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == r["exploration_ticks"] + r["steps"]
    assert sum(row["phase"] == "track" for row in rows) == r["steps"]


def test_ctrl_c_stops_the_workers_and_keeps_the_rows(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(TINY.replace("seeds = 2", "seeds = 8").replace("duration = 1.5", "duration = 20"))
    out = tmp_path / "out"
    p = subprocess.Popen(
        [sys.executable, str(ROOT / "app.py"), "--study", str(f), "--out", str(out), "--jobs", "2"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        # as from a terminal: a shell without job control starts background jobs with SIGINT
        # ignored, and Python then keeps it ignored (the study would not see the Ctrl-C)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    runs = out / "runs.jsonl"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and p.poll() is None:
        if runs.exists() and runs.read_bytes().count(b"\n") >= 2:
            break
        time.sleep(0.01)
    assert p.poll() is None, p.communicate()
    os.killpg(p.pid, signal.SIGINT)  # a terminal's Ctrl-C goes to the whole process group
    _, err = p.communicate(timeout=30)
    assert p.returncode == 130 and b"Traceback" not in err, err[-2000:]
    done = len(_lines(out))
    assert 2 <= done < 32
    time.sleep(0.5)
    left = subprocess.run(["ps", "-o", "pid=,stat=", "-g", str(p.pid)], capture_output=True, text=True).stdout
    assert all("Z" in line.split()[1] for line in left.splitlines()), left  # no worker still running


def test_a_setting_naming_a_file_keys_on_its_content(tmp_path):
    scene = tmp_path / "rig.toml"
    scene.write_text("landmarks = 6\n")
    text = TINY.replace("[base]", f"[base]\nscene = {json.dumps(str(scene))}")
    before = st.parse_study(text)
    assert all(st.config_from_settings(r.settings).world.landmarks == 6 for r in before.runs)
    scene.write_text("landmarks = 7\n")
    after = st.parse_study(text)
    assert not {r.key for r in before.runs} & {r.key for r in after.runs}


def test_an_infinite_setting_is_kept_as_the_text_the_cli_reads():
    s = st.parse_study(TINY.replace("[base]", "[base]\naccel_limit = inf\nservo_lag = 30"))
    r = s.runs[0]
    assert r.settings["accel_limit"] == "inf" and r.settings["servo_lag"] == 30.0
    json.dumps(r.settings, allow_nan=False)  # strict JSON
    assert st.config_from_settings(r.settings) == st.config_from_settings(dict(r.settings, accel_limit=float("inf")))


def test_rows_made_by_code_no_commit_holds_say_so(tmp_path, monkeypatch):
    """git_commit: the checked-out commit (as git itself gives it); ``-dirty-<digest>`` once a
    tracked file under the directory changes, a different digest for a different change; clean
    again when the change is committed; None outside a checkout and for a folder it does not track."""
    if shutil.which("git") is None:
        pytest.skip("no git")
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))  # tmp_path in no outer checkout
    assert st.git_commit(tmp_path) is None
    for k in ("AUTHOR", "COMMITTER"):
        monkeypatch.setenv(f"GIT_{k}_NAME", "t")
        monkeypatch.setenv(f"GIT_{k}_EMAIL", "t@t")

    def git(*args):
        return subprocess.run(["git", *args], cwd=tmp_path, capture_output=True, text=True, check=True)

    pkg, ignored = tmp_path / "pkg", tmp_path / "venv" / "pkg"
    pkg.mkdir()
    ignored.mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (ignored / "a.py").write_text("x = 1\n")  # an installed copy in an ignored folder
    (tmp_path / ".gitignore").write_text("venv/\n")
    (tmp_path / "notes.md").write_text("a\n")
    git("init", "-q")
    git("add", ".")
    git("commit", "-q", "-m", "one")
    head = git("rev-parse", "HEAD").stdout.strip()
    assert st.git_commit(pkg) == head
    assert st.git_commit(ignored) is None
    (tmp_path / "notes.md").write_text("b\n")  # outside the package: its code is still the commit's
    (pkg / "new.py").write_text("y = 2\n")  # untracked: not imported by anything the commit holds
    assert st.git_commit(pkg) == head
    (pkg / "a.py").write_text("x = 2\n")
    one = st.git_commit(pkg)
    assert one.startswith(head + "-dirty-") and len(one) == len(head) + 15
    assert _commit_label(one) == f"{head[:10]} with uncommitted changes to the package ({one[-8:]})"
    (pkg / "a.py").write_text("x = 3\n")
    assert st.git_commit(pkg) not in (one, head) and st.git_commit(pkg).startswith(head + "-dirty-")
    git("commit", "-q", "-am", "two")
    assert st.git_commit(pkg) == git("rev-parse", "HEAD").stdout.strip()
