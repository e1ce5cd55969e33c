"""Start-up diagnosis: the runs of a start-up study with the calibration done another way.

Not a result (the start-up is ``assets/studies/startup.toml``, run by ``app.py --study``): a
diagnosis of which start-up failures are the calibration's. Every run of the study file
(its cells and seeds, each run's settings resolved by the schema as the engine does) is run
here, one after another, with its calibration replaced:

- ``one-view``: the start pose's marks alone (``AVSController.calibrate``), a refusal stops
  the run, as runs calibrated before the pooling (the same noise draws: the start pose's
  view comes from the vision's own stream as it did then);
- ``exact``: noise-free marks from the world's truth (which losses are not the calibration's);
- ``pooled``: what a run does (the study's own rows; here for a side-by-side table).

Printed per cell: started (the run raised no error) and not lost, out of the seeds.

    python bench/calibration/diagnose.py [--study assets/studies/startup.toml] [--seeds 20]
        [--calibration one-view exact] [--json rows.jsonl]
"""

from __future__ import annotations

import argparse
import json
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np

from avs_viz.config import resolve
from avs_viz.errors import AVSError
from avs_viz.experiments import load_study
from avs_viz.experiments.stats import _label
from avs_viz.sim import Simulation

ROOT = Path(__file__).resolve().parents[2]
CALIBRATIONS = ("pooled", "one-view", "exact")


class OneViewSimulation(Simulation):
    """Calibrates from the start pose's marks alone; a refusal stops the run."""

    def calibrate(self) -> bool:
        rect = self.controller.calibrate(*self.calibration_views[0])
        self.calibration_residual_px = float(rect.calibration_residual_px)
        self._calibration_views_used = 1
        return True


class ExactSimulation(Simulation):
    """Calibrates from the marks' noise-free projections at the start pose (the truth)."""

    def calibrate(self) -> bool:
        truth = self.world.truth  # a diagnosis: the world's truth, never the controller's
        p = truth.project(q=truth.q0)
        ok = np.concatenate([p.landmarks_visible, p.calibration_visible])
        left = np.vstack([p.landmarks_left, p.calibration_left])[ok]
        rect = self.controller.calibrate(left, np.vstack([p.landmarks_right, p.calibration_right])[ok])
        self.calibration_residual_px = float(rect.calibration_residual_px)
        self._calibration_views_used = 1
        return True


SIMULATIONS = {"pooled": Simulation, "one-view": OneViewSimulation, "exact": ExactSimulation}


def run_one(settings: dict, calibration: str) -> dict:
    """One run's row: ``started``, ``lost``, ``error`` (a refused calibration: not started)."""
    warnings.simplefilter("ignore")  # a noisy mark near the border: from_correspondences warns
    try:
        r = SIMULATIONS[calibration](resolve(settings), camera_thread=False).run()
    except AVSError as e:
        return {"calibration": calibration, "settings": settings, "started": False, "lost": None, "error": str(e)}
    return {"calibration": calibration, "settings": settings, "started": True, "lost": bool(r.lost), "error": None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", type=Path, default=ROOT / "assets/studies/startup.toml")
    ap.add_argument("--seeds", type=int, help="only the study's first N seeds")
    ap.add_argument("--calibration", nargs="+", choices=CALIBRATIONS, default=["one-view", "exact"])
    ap.add_argument("--json", type=Path, help="write every run's row here, one strict JSON line each")
    args = ap.parse_args(argv)
    study = load_study(args.study)
    seeds = set(study.seeds[: args.seeds] if args.seeds else study.seeds)
    runs = [r for r in study.unique_runs() if r.seed in seeds]
    rows = [(run, run_one(run.settings, cal)) for cal in args.calibration for run in runs]
    if args.json:
        with open(args.json, "w") as f:
            for _, row in rows:
                f.write(json.dumps(row, allow_nan=False) + "\n")
    cells = defaultdict(lambda: defaultdict(list))
    for run, row in rows:
        cells[run.cell][row["calibration"]].append(row)
    axes = list(study.axes)
    head = axes + [f"{c}: {k}" for c in args.calibration for k in ("started", "not lost")]
    print(f"{study.name}: {len(seeds)} seeds; started and not lost out of the seeds")
    print("| " + " | ".join(head) + " |\n| " + " | ".join("---" for _ in head) + " |")
    for cell, by_cal in cells.items():
        out = [_label(v) for _, v in cell]
        for c in args.calibration:
            rs = by_cal[c]
            out += [f"{sum(r['started'] for r in rs)}/{len(rs)}", f"{sum(r['lost'] is False for r in rs)}/{len(rs)}"]
        print("| " + " | ".join(out) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
