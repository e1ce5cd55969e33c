"""The command line: documented JSON keys, exit status 2 with a message on bad input.

Seeds: the runs here are seeded (``--seed``, default 0); their assertions (keys, step
counts, a 2 s run not losing the target) hold for any seed.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
KEYS = {
    "mode",
    "speed_mm_s",
    "model",
    "vision",
    "mean_error_px",
    "max_error_px",
    "lost",
    "steps",
    "vstif_error_px",
    "jacobian_rel_error",
    "wall_s",
    "realtime_factor",
    # the plant of real hardware (docs/hardware.md)
    "plant",
    "servo_lag_ms",
    "accel_limit",
    "plant_delay_ms",
    "exposure_ms",
    "distortion_k1",
    "target_accel",
    "frame_drop",
    "frames_dropped",
}


def _app(*args, timeout=120):
    return subprocess.run(
        [sys.executable, str(ROOT / "app.py"), *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


def test_headless_run_writes_the_documented_json(tmp_path):
    out = tmp_path / "run.json"
    p = _app(
        "--headless",
        "--mode",
        "extended",
        "--speed",
        "300",
        "--duration",
        "2",
        "--seed",
        "1",
        "--model",
        "projective",
        "--landmarks",
        "12",
        "--vision",
        "geometric",
        "--noise",
        "0.3",
        "--latency",
        "1",
        "--path",
        "line",
        "--json",
        str(out),
    )
    assert p.returncode == 0, p.stderr
    assert "mean error" in p.stdout
    d = json.loads(out.read_text())
    assert KEYS <= set(d)
    assert d["mode"] == "extended" and d["speed_mm_s"] == 300 and d["vision"] == "geometric"
    assert d["steps"] == 60 and not d["lost"]


@pytest.mark.parametrize(
    "args, words",
    [
        (["--speed", "-10"], "speed"),
        (["--mode", "fast"], "invalid choice"),
        (["--model", "projective", "--landmarks", "3"], "needs at least 5 landmarks"),
        (["--landmarks", "2"], "landmarks"),
        (["--duration", "0"], "duration"),
        (["--duration", "nan"], "not a finite number"),
        (["--seed", "x"], "not a whole number"),
        (["--noise", "-1"], "noise"),
        (["--latency", "-1"], "latency"),
        (["--rho", "1.5"], "rho"),
        (["--occlude", "target:3"], "occlusion"),
        (["--occlude", "landmark99:1-2"], "landmark"),
        (["--moving-landmark", "x"], "moving_landmark (world.moving_landmark): bad moving_landmark 'x'"),
    ],
)
def test_bad_values_exit_2_with_a_message_and_no_traceback(args, words):
    p = _app("--headless", "--vision", "geometric", "--duration", "2", *args)
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert words in p.stderr
    assert "Traceback" not in p.stderr


def _refuse(name):
    raise ValueError(f"{name} is not JSON")


def test_a_conventional_run_writes_strict_json(tmp_path):
    """No VSTIF in conventional AVS: ``null``, not ``NaN`` (jq would accept NaN; strict parsers do not)."""
    out = tmp_path / "run.json"
    p = _app("--headless", "--mode", "conventional", "--vision", "geometric", "--duration", "2", "--json", str(out))
    assert p.returncode == 0, p.stderr
    assert "VSTIF error n/a px" in p.stdout
    d = json.loads(out.read_text(), parse_constant=_refuse)
    assert d["vstif_error_px"] is None and d["mode"] == "conventional"
    assert d["accel_limit"] is None and d["target_accel"] is None  # inf (no bound, instant reversal): null


def test_the_paper_scene_runs_and_flags_override_it(tmp_path):
    out = tmp_path / "run.json"
    p = _app(
        "--headless",
        "--scene",
        "paper",
        "--model",
        "paper",
        "--vision",
        "geometric",
        "--duration",
        "2",
        "--json",
        str(out),
    )
    assert p.returncode == 0, p.stderr
    assert json.loads(out.read_text())["landmarks"] == 3
    p = _app(
        "--headless",
        "--scene",
        "paper",
        "--landmarks",
        "5",
        "--vision",
        "geometric",
        "--duration",
        "2",
        "--json",
        str(out),
    )
    assert p.returncode == 0, p.stderr
    assert json.loads(out.read_text())["landmarks"] == 5


@pytest.mark.parametrize(
    "text, words",
    [
        ("focal = 300\n", ["unknown setting 'focal'", "--settings lists them"]),
        ("landmarks = 3.5\n", ["landmarks (world.landmarks) must be a whole number"]),
        ("baseline = 2.0\n", ["baseline (world.baseline) must be in [0.01, 1] m, got 2"]),
        ("# a comment\nlandmarks = \n", ["TOML syntax error", "line 2"]),
    ],
)
def test_bad_scene_files_exit_2_naming_the_file_and_the_key(tmp_path, text, words):
    f = tmp_path / "lab.toml"
    f.write_text(text)
    p = _app("--headless", "--vision", "geometric", "--duration", "2", "--scene", str(f))
    assert p.returncode == 2, (p.returncode, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("app.py: error: ") and str(f) in lines[0]
    for w in words:
        assert w in lines[0]


@pytest.mark.parametrize(
    "args, words",
    [
        (["--scene", "lab"], "unknown scene 'lab'; presets: default, paper"),
        (["--scene", "no/such.toml"], "scene file not found: no/such.toml"),
        (
            ["--scene", "paper", "--model", "projective"],
            "the 'projective' model needs at least 5 landmarks, got 3 (models that fit 3: paper)",
        ),
    ],
)
def test_bad_scenes_exit_2(args, words):
    p = _app("--headless", "--vision", "geometric", "--duration", "2", *args)
    assert p.returncode == 2 and words in p.stderr and "Traceback" not in p.stderr


def test_sweep_needs_an_output_folder():
    p = _app("--sweep", "--vision", "geometric")
    assert p.returncode == 2 and "--out" in p.stderr


def test_json_into_a_missing_folder_is_refused(tmp_path):
    p = _app("--headless", "--vision", "geometric", "--duration", "2", "--json", str(tmp_path / "no" / "r.json"))
    assert p.returncode == 2 and "does not exist" in p.stderr


def _refuse(name):
    raise ValueError(f"{name} in JSON")


def test_json_dash_writes_the_summary_to_stdout_alone(tmp_path):
    p = _app("--headless", "--vision", "geometric", "--duration", "2", "--json", "-")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout, parse_constant=_refuse)  # stdout is the JSON and nothing else, NaN refused
    assert KEYS <= set(doc) and doc["duration_s"] == 2.0
    assert "mean error" in p.stderr  # the human summary moved to stderr
    assert not (ROOT / "-").exists()


def test_sweep_writes_table_json_and_plot(tmp_path):
    from avs_viz.config import RunConfig
    from avs_viz.experiments.table1 import CONTROLLERS, run_sweep

    base = RunConfig(duration=2.0).with_(vision="geometric")
    doc = run_sweep(base, tmp_path, seeds=1, jobs=1, speeds=(150, 900))
    for name in ("table1.md", "table1.json", "table1.png"):
        assert (tmp_path / name).stat().st_size > 100
    assert set(doc["table"]) == {c.key for c in CONTROLLERS}
    md = (tmp_path / "table1.md").read_text()
    assert "| 150 | 32.4 | 8.30 | 12.57 |" in md and "| 900 | 194.4 | 25.56 | fails |" in md
    row = doc["table"]["projective12"]["rows"]["150"]
    assert row["runs"] == 1 and row["mean"] is not None and row["mean"] > 0
    # our cells are the runs' own numbers
    run = next(r for r in doc["runs"] if r["controller"] == "projective12" and r["speed_mm_s"] == 150.0)
    assert row["mean"] == run["mean_error_px"]
    # one seed says nothing of the spread: no sample std (ddof=1), and the cell prints no ±
    assert row["std"] is None and doc["table"]["conventional"]["rows"]["150"]["std"] is None
    assert f"| {row['mean']:.2f} (max {run['max_error_px']:.1f}) |" in md
    assert not any("±" in line for line in md.splitlines() if line.startswith(("| 150 ", "| 900 ")))


def test_sweep_workers_start_after_the_parent_used_opencv_threads(tmp_path):
    """A parent that has run OpenCV (as the bench and the demo do) must not deadlock its workers."""
    script = (
        "import numpy as np, cv2, sys\n"
        "from avs_viz.config import RunConfig\n"
        "from avs_viz.experiments.table1 import run_sweep\n"
        "img = np.zeros((480, 640, 3), np.uint8)\n"
        "[cv2.warpPerspective(img, np.eye(3), (640, 480)) for _ in range(20)]\n"
        "d = run_sweep(RunConfig(duration=2.0).with_(vision='geometric'), sys.argv[1], seeds=1, jobs=2,\n"
        "              speeds=(150,))\n"
        "print(len(d['runs']), len(d['table']))\n"
    )
    p = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path)], capture_output=True, text=True, timeout=180, cwd=ROOT
    )
    assert p.returncode == 0, p.stderr
    runs, controllers = map(int, p.stdout.split())
    assert runs == controllers >= 3  # one speed, one seed: one run per controller
