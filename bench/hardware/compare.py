"""Extended against conventional AVS per plant x speed: mean and max left-image error [px].

Runs ``Simulation`` over seeds (paired: the same seeds for both controllers) in up to two
worker processes and prints a markdown table: per cell the mean over seeds of the run's
mean error, and in brackets the largest max error over seeds; ``lost`` counts runs that
lost the target. Controller settings may be overridden (``--set name=value``) to compare
variants.

    .venv/bin/python bench/hardware/compare.py --plant paper --vision geometric --seeds 3
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from avs_viz.config import TABLE1_SPEEDS, RunConfig, parse_setting, plant_preset  # noqa: E402
from avs_viz.jsonout import dumps  # noqa: E402


def run_one(job: dict) -> dict:
    from avs_viz.sim import Simulation

    run = RunConfig().with_(**job["changes"])
    r = Simulation(run).run()
    return {**job, "mean": r.mean_error_px, "max": r.max_error_px, "lost": r.lost}


def make_changes(plant: str, vision: str, speed: float, mode: str, seed: int, duration: float, extra: dict) -> dict:
    ch = {**plant_preset(plant), "vision": vision, "speed_mm_s": float(speed), "mode": mode, "seed": seed}
    ch["duration"] = duration
    ch.update(extra)
    return ch


def write_rows(path, res) -> None:
    """One strict JSON line per run (NaN as null), without the settings it was built from."""
    with open(path, "w") as f:
        for r in res:
            f.write(dumps({k: v for k, v in r.items() if k != "changes"}, indent=None) + "\n")


def run_jobs(jobs: list[dict], workers: int) -> list[dict]:
    if workers <= 1:
        return [run_one(j) for j in jobs]
    with ProcessPoolExecutor(workers) as ex:
        return list(ex.map(run_one, jobs, chunksize=1))


def parse_set(items: list[str]) -> dict:
    """``--set``'s ``name=value`` items (:func:`avs_viz.config.parse_setting`) as a dict."""
    return dict(parse_setting(it) for it in items)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--plant", nargs="+", default=["paper"])
    p.add_argument("--vision", default="geometric")
    p.add_argument("--speeds", nargs="+", type=float, default=list(TABLE1_SPEEDS))
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--modes", nargs="+", default=["extended", "conventional"])
    p.add_argument("--set", nargs="*", default=[], help="controller or world settings name=value for every run")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", help="write the runs as JSON lines here")
    a = p.parse_args(argv)
    try:
        extra = parse_set(a.set)
    except ValueError as e:  # no '=' in an item
        p.error(f"--set: {e}")
    jobs = [
        {
            "plant": pl,
            "speed": s,
            "mode": m,
            "seed": k,
            "changes": make_changes(pl, a.vision, s, m, k, a.duration, extra),
        }
        for pl in a.plant
        for s in a.speeds
        for m in a.modes
        for k in range(a.seeds)
    ]
    t0 = time.perf_counter()
    res = run_jobs(jobs, a.workers)
    if a.json:
        write_rows(a.json, res)
    print(
        f"{a.vision} vision, seeds 0-{a.seeds - 1}, {a.duration:g} s, settings {extra or 'default'}; "
        f"mean of means (max of max) px, lost runs; {time.perf_counter() - t0:.0f} s\n"
    )
    print("| plant | mm/s | " + " | ".join(a.modes) + (" | ratio |" if len(a.modes) == 2 else " |"))
    print("| --- | --- | " + " | ".join("---" for _ in a.modes) + (" | --- |" if len(a.modes) == 2 else " |"))
    for pl in a.plant:
        for s in a.speeds:
            cells, means = [], []
            for m in a.modes:
                rs = [r for r in res if r["plant"] == pl and r["speed"] == s and r["mode"] == m]
                mean = sum(r["mean"] for r in rs) / len(rs)
                mx = max(r["max"] for r in rs)
                lost = sum(r["lost"] for r in rs)
                means.append(mean)
                cells.append(f"{mean:.2f} ({mx:.1f})" + (f" lost {lost}" if lost else ""))
            ratio = f" | {means[0] / means[1]:.2f} |" if len(means) == 2 else " |"
            print(f"| {pl} | {s:g} | " + " | ".join(cells) + ratio)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
