"""The render tick of a few plants against the ideal plant's, as ``bench/run.py --only plants``.

A narrower, quicker cut of :func:`bench.run.plant_rows`: the same simulations (render vision,
900 mm/s, the default scene), ticked in turns of 10 so that the machine's load reaches all
alike, only the plants asked for (default: ideal, exposure alone, paper). ``--tree DIR`` times
another checkout's package (e.g. a worktree of the commit before a change) with this script,
so that before and after run the same bench, one right after the other::

    python bench/plant_ratio.py --tree /tmp/base && python bench/plant_ratio.py
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve()
    ap.add_argument("--tree", default=str(here.parents[1]), help="the checkout whose avs_viz to time")
    ap.add_argument("--plants", default="ideal,exposure,paper", help="comma-separated names of bench.run.PLANT_FACTORS")
    ap.add_argument("--ticks", type=int, default=300, help="ticks per plant")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(args.tree).resolve()))
    sys.path.insert(1, str(here.parent))
    avs_viz = importlib.import_module("avs_viz")  # before bench/run.py, which puts its own tree first
    import run as bench_run

    names = args.plants.split(",")
    if names[0] != "ideal":
        names.insert(0, "ideal")  # the rows' ratios are against the first plant
    bench_run.PLANT_FACTORS = tuple(p for p in bench_run.PLANT_FACTORS if p[0] in names)
    print(f"avs_viz from {Path(avs_viz.__file__).parent}; load average {os.getloadavg()[0]:.2f}", flush=True)
    for row in bench_run.plant_rows(args.ticks):
        print(f"{row.key:24s} {row.note}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
