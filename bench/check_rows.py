"""Do committed rows still come out of today's code? Re-run a sample of a store's rows and compare.

For each folder (a study's or a sweep's ``runs.jsonl``), ``--sample N`` rows (seeded choice;
``--sample 0``: all) are run again in this process from their own settings
(:func:`avs_viz.experiments.run_row`), and every numeric key of the row (timing, memory and
provenance left out, :data:`avs_viz.experiments.VOLATILE`) is compared with the committed
value. Prints the largest difference per folder and each row beyond ``--tol`` (default
1e-9); exits 1 when any row differs by more, 0 when none does.

    python bench/check_rows.py docs/table1 docs/table1_geometric docs/studies/envelope --sample 3
"""

from __future__ import annotations

import argparse
import math
import random
import sys
from pathlib import Path

from avs_viz.experiments import VOLATILE, read_rows, run_row

#: row keys that are no result (or not comparable as a number)
SKIP = VOLATILE | {"key", "settings", "config", "error", "failed"}


def differences(old: dict, new: dict) -> dict[str, float]:
    """``{key: |new - old|}`` of the numeric keys the two rows share (inf where one is missing or not a number)."""
    out = {}
    for k, a in old.items():
        if k in SKIP or isinstance(a, (str, list, dict)):
            continue
        b = new.get(k)
        if isinstance(a, bool) or isinstance(b, bool):
            out[k] = 0.0 if a == b else math.inf
        elif a is None or b is None:
            out[k] = 0.0 if a is b else math.inf
        else:
            out[k] = abs(float(b) - float(a))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+", type=Path)
    p.add_argument("--sample", type=int, default=3, help="rows per folder (0: all)")
    p.add_argument("--tol", type=float, default=1e-9)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    bad = 0
    for folder in args.folders:
        rows = read_rows(folder)
        if not rows:
            print(f"{folder}: no rows", file=sys.stderr)
            return 2
        keys = sorted(rows)
        if args.sample:
            keys = random.Random(args.seed).sample(keys, min(args.sample, len(keys)))
        worst = 0.0
        for key in keys:
            old = rows[key]
            new, _ = run_row(old["settings"], camera_thread=False)
            d = differences(old, new)
            far = {k: v for k, v in d.items() if v > args.tol}
            worst = max([worst, *d.values()])
            if far:
                bad += 1
                print(f"  {folder} {key}: " + ", ".join(f"{k} {old[k]!r} -> {new.get(k)!r}" for k in sorted(far)))
        print(f"{folder}: {len(keys)} rows re-run, largest difference {worst:.3g}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
