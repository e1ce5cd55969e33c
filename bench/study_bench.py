#!/usr/bin/env python3
"""What a study costs beyond its simulations, and how it scales: local workers, a Dask cluster, resume.

    python bench/study_bench.py            # the goals below, a few minutes on 2 cores
    python bench/study_bench.py --quick    # shorter runs, fewer repeats (a smoke run, goals not judged)
    python bench/study_bench.py --json study_bench.json

Parts:

``overhead``  the study's own cost per run (parsing and checking the study, keys, the worker
              call, one fsynced line of runs.jsonl, the loop) = (wall of ``run_study`` in this
              process - wall of the same runs as bare ``Simulation(...).run()`` calls) / runs;
              both timed alternately, the median over repeats. Goal <= 20 ms.
``local``     a 48-run geometric study (4 speeds x 2 modes x 6 seeds, ``--duration`` s each)
              on 1 worker (this process)
              and on 2 spawned workers (their start included). Goal: 2 workers <= 0.6x.
``dask``      the same study on a ``distributed.LocalCluster`` of 2 single-thread worker
              processes (cluster start not included, printed apart): rows identical to the
              1-worker rows except time, memory and provenance. Goal <= 0.65x the 1-worker time.
``resume``    the study as ``python app.py --study`` killed (SIGKILL) at about half its rows;
              the same command again must compute exactly the missing ones.

The machine may be shared: the load average is printed before and after each part.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from avs_viz import experiments as st  # noqa: E402

STUDY = """
name = "bench48"
seeds = 6
[base]
vision = "geometric"
duration = {duration}
[grid]
speed = [150, 450, 750, 1050]
mode = ["conventional", "extended"]
[[output]]
metric = "mean_error_px"
against = ["speed"]
by = "mode"
"""


def load() -> str:
    """The load average and, where the kernel reports it, the CPU pressure (share of time some
    task waited for a CPU): on a shared machine with autogrouping (one scheduler group per
    session), more workers do not buy more CPU, and the scaling figures mean little."""
    try:
        text = "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        text = "load average n/a"
    try:
        some = Path("/proc/pressure/cpu").read_text().split()[1]  # avg10=...
        text += f", CPU pressure {some.split('=')[1]}%"
    except (OSError, IndexError):
        pass
    return text


def bench_overhead(duration: float, runs: int, repeats: int) -> dict:
    from avs_viz.sim import Simulation

    text = STUDY.format(duration=duration).replace("seeds = 6", f"seeds = {runs // 8}")
    study = st.parse_study(text)
    configs = [st.config_from_settings(r.settings) for r in study.runs]
    Simulation(configs[0]).run()  # the first run in a process pays for imports and caches
    n = len(study.runs)
    direct, studied = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for c in configs:
            Simulation(c).run()
        direct.append(time.perf_counter() - t0)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            s = st.parse_study(text)
            st.run_study(s, tmp, jobs=1, report=False)
            studied.append(time.perf_counter() - t0)
    d, s = statistics.median(direct), statistics.median(studied)
    return {
        "runs": n,
        "direct_s": d,
        "study_s": s,
        "overhead_ms_per_run": (s - d) / n * 1e3,
        "goal_ms": 20.0,
        "met": (s - d) / n * 1e3 <= 20.0,
    }


def _stable(rows: dict) -> dict:
    return {k: {f: v for f, v in r.items() if f not in st.VOLATILE} for k, r in rows.items()}


def bench_scaling(duration: float, dask: bool) -> dict:
    study = st.parse_study(STUDY.format(duration=duration))
    out = {"runs": len(study.runs), "duration_s": duration}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        one = st.run_study(study, Path(tmp) / "one", jobs=1, report=False)
        out["local_1_s"] = time.perf_counter() - t0
        print(f"  1 worker: {out['local_1_s']:.1f} s ({load()})", flush=True)
        t0 = time.perf_counter()
        two = st.run_study(study, Path(tmp) / "two", jobs=2, report=False)
        out["local_2_s"] = time.perf_counter() - t0
        out["local_ratio"] = out["local_2_s"] / out["local_1_s"]
        out["local_met"] = out["local_ratio"] <= 0.6
        out["local_rows_identical"] = _stable(two.rows) == _stable(one.rows)
        print(f"  2 workers: {out['local_2_s']:.1f} s = {out['local_ratio']:.2f}x ({load()})", flush=True)
        if dask:
            try:
                import distributed
            except ImportError:
                out["dask"] = "distributed is not installed"
                return out
            t0 = time.perf_counter()
            with distributed.LocalCluster(
                n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
            ) as cluster:
                out["dask_cluster_start_s"] = time.perf_counter() - t0
                t0 = time.perf_counter()
                res = st.run_study(study, Path(tmp) / "dask", scheduler=cluster.scheduler_address, report=False)
                out["dask_2_s"] = time.perf_counter() - t0
            out["dask_ratio"] = out["dask_2_s"] / out["local_1_s"]
            out["dask_met"] = out["dask_ratio"] <= 0.65
            out["dask_rows_identical"] = _stable(res.rows) == _stable(one.rows)
            print(
                f"  Dask, 2 workers: {out['dask_2_s']:.1f} s = {out['dask_ratio']:.2f}x, rows identical: "
                f"{out['dask_rows_identical']} (cluster start {out['dask_cluster_start_s']:.1f} s; {load()})",
                flush=True,
            )
    return out


def bench_resume(duration: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "s.toml"
        f.write_text(STUDY.format(duration=duration))
        total = len(st.load_study(f).runs)
        out = Path(tmp) / "out"
        cmd = [sys.executable, str(ROOT / "app.py"), "--study", str(f), "--out", str(out), "--jobs", "1"]
        p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        runs = out / "runs.jsonl"
        while p.poll() is None:
            if runs.exists() and runs.read_bytes().count(b"\n") >= total // 2:
                os.kill(p.pid, signal.SIGKILL)
                break
            time.sleep(0.005)
        p.wait()
        done = len(st.read_rows(out))
        q = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        computed = int(q.stdout.split(": ", 1)[1].split(" runs computed")[0]) if q.returncode == 0 else None
        rows = st.read_rows(out)
    return {
        "runs": total,
        "rows_when_killed": done,
        "computed_after": computed,
        "rows_at_end": len(rows),
        "met": computed == total - done and len(rows) == total,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short runs, few repeats; goals not judged")
    ap.add_argument("--json", type=Path, help="write the figures as JSON")
    ap.add_argument("--only", default="overhead,local,dask,resume", help="parts, comma-separated")
    ap.add_argument(
        "--duration",
        type=float,
        default=30.0,
        help="seconds per run of the scaling and resume studies (default %(default)s; --quick: 3); a "
        "spawned worker's first run costs 1-3 s more (imports, the robot model), which short runs "
        "do not amortise",
    )
    a = ap.parse_args()
    parts = set(a.only.split(","))
    res = {"machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0], "load_before": load()}}
    if "overhead" in parts:
        print(f"overhead ({load()})", flush=True)
        res["overhead"] = bench_overhead(1.5, 16 if a.quick else 48, 3 if a.quick else 9)
        o = res["overhead"]
        print(
            f"  {o['runs']} runs of 1.5 s: bare {o['direct_s']:.2f} s, as a study {o['study_s']:.2f} s: "
            f"{o['overhead_ms_per_run']:.1f} ms per run (goal <= 20)",
            flush=True,
        )
    if parts & {"local", "dask"}:
        print(f"scaling ({load()})", flush=True)
        res["scaling"] = bench_scaling(3.0 if a.quick else a.duration, "dask" in parts)
    if "resume" in parts:
        print(f"resume ({load()})", flush=True)
        res["resume"] = r = bench_resume(3.0 if a.quick else a.duration)
        print(
            f"  killed at {r['rows_when_killed']}/{r['runs']} rows; the rerun computed {r['computed_after']}; "
            f"{r['rows_at_end']} rows at the end",
            flush=True,
        )
    res["machine"]["load_after"] = load()
    print(res["machine"]["load_after"])
    if a.json:
        a.json.write_text(json.dumps(res, indent=2, allow_nan=False) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
