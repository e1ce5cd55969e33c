"""The envelope: extended against conventional AVS over noise x servo lag x untold delay.

Geometric vision, the line with the paper preset's reversals (5 m/s^2), the controller told
``latency_ticks`` (1) while the plant delays ``latency_ticks x T + untold``; every other plant
setting ideal. Per cell: the mean over seeds of each controller's mean error [px], the
ratio, and the runs where extended lost the target while conventional, on the same seed,
did not. Prints one markdown table per speed.

    .venv/bin/python bench/hardware/envelope.py --speeds 300 900 --seeds 5
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from compare import parse_set, run_jobs, write_rows  # noqa: E402

NOISES = (0.0, 0.5, 1.0, 2.0)
LAGS_MS = (0.0, 50.0, 100.0)
UNTOLD_MS = (0.0, 33.0, 66.0)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speeds", nargs="+", type=float, default=[300.0, 900.0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--noises", nargs="+", type=float, default=list(NOISES), help="pixel noise levels [px]")
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--set", nargs="*", default=[])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", help="write the runs as JSON lines here")
    a = p.parse_args(argv)
    try:
        extra = parse_set(a.set)
    except ValueError as e:  # no '=' in an item
        p.error(f"--set: {e}")
    told = 1
    T = 1.0 / 30.0
    jobs = []
    for s, noise, lag, untold, mode, seed in itertools.product(
        a.speeds, a.noises, LAGS_MS, UNTOLD_MS, ("extended", "conventional"), range(a.seeds)
    ):
        ch = {
            "vision": "geometric",
            "speed_mm_s": s,
            "noise_px": noise,
            "servo_tau_s": lag / 1e3,
            "plant_delay_s": told * T + untold / 1e3,
            "target_accel": 5.0,
            "latency_ticks": told,
            "mode": mode,
            "seed": seed,
            "duration": a.duration,
            **extra,
        }
        jobs.append(
            {"speed": s, "noise": noise, "lag": lag, "untold": untold, "mode": mode, "seed": seed, "changes": ch}
        )
    t0 = time.perf_counter()
    res = run_jobs(jobs, a.workers)
    if a.json:
        write_rows(a.json, res)
    print(
        f"envelope, geometric vision, seeds 0-{a.seeds - 1}, settings {extra or 'default'}; "
        f"{time.perf_counter() - t0:.0f} s"
    )
    bad = 0
    for s in a.speeds:
        print(
            f"\n{s:g} mm/s: extended / conventional mean px (ratio); lost: extended lost where conventional was not\n"
        )
        print("| noise px | lag ms | untold ms | extended | conventional | ratio | max ext / conv | lost |")
        print("| --- | --- | --- | --- | --- | --- | --- | --- |")
        for noise, lag, untold in itertools.product(a.noises, LAGS_MS, UNTOLD_MS):
            cell = [r for r in res if (r["speed"], r["noise"], r["lag"], r["untold"]) == (s, noise, lag, untold)]
            ext = {r["seed"]: r for r in cell if r["mode"] == "extended"}
            conv = {r["seed"]: r for r in cell if r["mode"] == "conventional"}
            me = sum(r["mean"] for r in ext.values()) / len(ext)
            mc = sum(r["mean"] for r in conv.values()) / len(conv)
            lost = sum(ext[k]["lost"] and not conv[k]["lost"] for k in ext)
            worse = me >= mc or lost
            bad += worse
            print(
                f"| {noise:g} | {lag:g} | {untold:g} | {me:.2f} | {mc:.2f} | {me / mc:.2f}{' **' if worse else ''} | "
                f"{max(r['max'] for r in ext.values()):.1f} / {max(r['max'] for r in conv.values()):.1f} | {lost} |"
            )
    print(f"\ncells where extended is not better (mean, or lost where conventional was not): {bad}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
