"""Smoke test of bench/run.py: every stage runs once and reports a finite positive time.

No timing assertions (timed tests are flaky by nature): only that the report is complete.
"""

import importlib.util
import math
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench" / "run.py"

STAGES = {
    "render/measure",
    "render/render2",
    "render/windows",
    "render/background",
    "render/markers",
    "render/noise",
    "render/tracking",
    "render/track_feature",
    "render/controller.step",
    "render/split",
    "render/jacobian",
    "render/control_law",
    "render/fk",
    "render/true_jacobian",
    "render/tick",
    "geometric/controller.step",
    "geometric/split",
    "geometric/rectify+fit",
    "geometric/jacobian",
    "geometric/ff_filter",
    "geometric/control_law",
    "geometric/pinv",
    "geometric/fk",
    "geometric/measure",
    "geometric/tick",
    "viser/scene",
    "rtf/geometric",
    "rtf/render",
    "sweep/jobs=1",
    "scale/geometric/landmarks=3",
    "scale/render/landmarks=3",
    "scale/geometric/size=320x240",
    "scale/render/size=320x240",
    "lever/radius=30",
    "lever/bgr_bg_downscale=1",
    "lever/gray_bg_downscale=2",
    "startup/ready",
    "startup/page",
    "startup/ticking",
    "demo/compare_tick",
    "demo/paper/compare_tick",
    "rss/geometric",
    "rss/render",
    "plant/ideal",
    "plant/exposure",
    "plant/distortion",
    "plant/frame_drops",
    "plant/lag",
    "plant/paper",
}


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("avs_bench_run", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up while the file runs
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop(spec.name, None)


def test_every_stage_reports_a_finite_positive_time(bench, tmp_path):
    s = bench.Settings(
        quick=True,
        capture_ticks=3,
        repeats=1,
        tick_samples=3,
        rtf_duration=1.5,
        rtf_repeats=1,
        sweep_seeds=1,
        sweep_duration=1.5,
        scale_landmarks=(3,),
        scale_sizes=((320, 240),),
        scale_ticks=2,
        viser_ticks=2,
        warm_ticks=2,
        sweep_speeds=(150,),
        sweep_jobs=(1,),
        startup_repeats=1,
        demo_seconds=2.0,
        plant_ticks=10,
    )
    report = bench.run_all(s, log=lambda msg: None)
    rows = {r["key"]: r for r in report["rows"]}
    assert STAGES <= set(rows), sorted(STAGES - set(rows))
    for key, r in rows.items():
        for name in ("median", "p10", "p90"):
            assert math.isfinite(r[name]) and r[name] > 0, (key, name, r[name])
        assert r["p10"] <= r["median"] <= r["p90"], key
        assert r["n"] >= 1
        if r["calls_per_tick"] is not None:
            assert r["calls_per_tick"] >= 0, key
    for r in (rows["render/tick"], rows["geometric/tick"], rows["render/measure"]):
        assert r["calls_per_tick"] > 0
    m = report["machine"]
    assert m["cores"] >= 1 and m["python"] and m["numpy"] and m["opencv"]
    assert len(report["load_before"]["loadavg_1_5_15"]) == 3
    text = bench.markdown(report)
    assert "| stage | median |" in text and "whole tick, render vision" in text
    # the JSON written by --json holds the same report
    bench.main(["--quick", "--only", "viser", "--json", str(tmp_path / "b.json")])
    assert (tmp_path / "b.json").read_text().startswith("{")
