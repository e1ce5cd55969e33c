"""Start-up under pixel noise: does a short headless run start, and is it not lost?

Each cell is 20 seeds (``--seeds``) of the run

    python app.py --headless --duration 3 --noise N --seed S --vision V [--scene paper --model paper]

(the same configuration, built by the command line's own parser, run in this process,
``--mode extended`` the default). A run *starts* when it raises no error (the command would
exit 0); it is *not lost* when ``RunResult.lost`` is false (no tracking tick without the
target). Printed per cell: started / not lost out of the seeds, the runs that tracked some
ticks as conventional AVS waiting for a calibration (``uncalibrated_ticks > 0``), the
median ``calibration_residual_px``, and the median *posture* offset: at the end of the run,
the largest joint's distance from the start posture [rad] (the world's joint values: an
evaluation figure, as the tracking error is), which the noise-driven commands grow along the
arm's redundant directions (``docs/hardware.md``, Start-up).

``--set KEY=VALUE`` (repeatable) changes a ``RunConfig`` setting by its field name, e.g.
``--set null_gain=0.5 --set null_speed_max=inf`` for the posture pull of before; seeds are
``--first-seed`` (0) and on.

``--calibration`` picks how the run calibrates:

- ``pooled`` (what a run does): the marks of the start pose and of every exploration pose,
  pooled (``AVSController.calibrate_views``), conventional AVS meanwhile if it fails;
- ``one-view``: the start pose's marks alone (``AVSController.calibrate``), a refusal stops
  the run, as runs calibrated before the pooling (the same noise draws: the start pose's
  view comes from the vision's own stream as it did then);
- ``exact``: noise-free marks from the world's truth (a diagnosis only: which losses are
  not the calibration's).

    .venv/bin/python bench/calibration/startup.py [--seeds 20] [--first-seed 0] [--noises 0.3 1 2 3]
        [--visions render geometric] [--scenes default paper] [--calibration pooled ...]
        [--set KEY=VALUE ...] [--jobs 2] [--json out.json]

Timings are not measured here (``bench/run.py``); the machine's load does not change the counts.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from avs_viz.cli import build_parser, run_config_from_args  # noqa: E402
from avs_viz.config import parse_setting  # noqa: E402
from avs_viz.errors import AVSError  # noqa: E402
from avs_viz.sim import Simulation  # noqa: E402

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
        truth = self.world.truth
        p = truth.project(q=truth.q0)
        ok = np.concatenate([p.landmarks_visible, p.calibration_visible])
        left = np.vstack([p.landmarks_left, p.calibration_left])[ok]
        rect = self.controller.calibrate(left, np.vstack([p.landmarks_right, p.calibration_right])[ok])
        self.calibration_residual_px = float(rect.calibration_residual_px)
        self._calibration_views_used = 1
        return True


SIMULATIONS = {"pooled": Simulation, "one-view": OneViewSimulation, "exact": ExactSimulation}


def command(scene: str, vision: str, noise: float, seed: int, duration: float) -> list[str]:
    """The app.py flags of one run."""
    argv = ["--headless", "--duration", f"{duration:g}", "--noise", f"{noise:g}", "--seed", str(seed)]
    argv += ["--vision", vision] + ([] if scene == "default" else ["--scene", scene])
    if scene == "paper":  # its 3 references fit only the paper's own transition model
        argv += ["--model", "paper"]
    return argv


def run_one(job: tuple) -> dict:
    """One run: ``started``, ``lost``, ``uncalibrated_ticks``, ``calibration_residual_px``,
    ``posture_rad``, ``error``."""
    calibration, scene, vision, noise, seed, duration, changes = job
    warnings.simplefilter("ignore")  # a noisy mark near the border: from_correspondences warns
    row = dict(calibration=calibration, scene=scene, vision=vision, noise_px=noise, seed=seed)
    try:
        run = run_config_from_args(build_parser().parse_args(command(scene, vision, noise, seed, duration)))
        sim = SIMULATIONS[calibration](run.with_(**changes), camera_thread=False)
        res = sim.run()
    except AVSError as e:
        return {
            **row,
            "started": False,
            "lost": None,
            "uncalibrated_ticks": None,
            "residual": None,
            "posture_rad": None,
            "error": str(e),
        }
    residual = res.calibration_residual_px
    return {
        **row,
        "started": True,
        "lost": bool(res.lost),
        "uncalibrated_ticks": int(res.uncalibrated_ticks),
        "residual": None if not np.isfinite(residual) else float(residual),
        "posture_rad": float(np.abs(sim.world.truth.q - sim.world.truth.q0).max()),
        "error": None,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=3.0, help="tracking time [s]")
    ap.add_argument("--noises", type=float, nargs="+", default=[0.3, 1.0, 1.5, 2.0, 3.0], help="[px]")
    ap.add_argument("--visions", nargs="+", default=["render", "geometric"])
    ap.add_argument("--scenes", nargs="+", default=["default", "paper"])
    ap.add_argument("--calibration", nargs="+", choices=CALIBRATIONS, default=["pooled"])
    ap.add_argument("--jobs", type=int, default=1, help="runs side by side (processes)")
    ap.add_argument("--json", help="write every run's row as strict JSON here")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    try:
        changes = dict(parse_setting(text) for text in args.set)
        run_config_from_args(build_parser().parse_args(["--headless"])).with_(**changes)
    except (AVSError, TypeError, ValueError) as e:
        ap.error(f"--set: {e}")
    cells = [
        (cal, scene, vision, noise)
        for cal in args.calibration
        for scene in args.scenes
        for vision in args.visions
        for noise in args.noises
    ]
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    jobs = [(*cell, seed, args.duration, changes) for cell in cells for seed in seeds]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            rows = list(ex.map(run_one, jobs, chunksize=4))
    else:
        rows = [run_one(j) for j in jobs]
    print(f"python app.py --headless --duration {args.duration:g} --noise N --seed S --vision V", end=" ")
    print("[--scene paper --model paper]" + "".join(f" --set {k}={v}" for k, v in changes.items()))
    print(
        f"{'calibration':11} {'scene':8} {'vision':9} {'noise':>5} {'started':>8} {'not lost':>9} "
        f"{'waited':>7} {'residual':>9} {'posture':>8}  refusals / lost seeds"
    )
    for cell in cells:
        mine = [r for r in rows if (r["calibration"], r["scene"], r["vision"], r["noise_px"]) == cell]
        started = [r for r in mine if r["started"]]
        kept = [r for r in started if not r["lost"]]
        waited = sum(r["uncalibrated_ticks"] > 0 for r in started)
        res = [r["residual"] for r in started if r["residual"] is not None]
        posture = [r["posture_rad"] for r in started]
        lost = [r["seed"] for r in started if r["lost"]]
        errors = sorted({r["error"][:60] for r in mine if r["error"]})
        print(
            f"{cell[0]:11} {cell[1]:8} {cell[2]:9} {cell[3]:5.1f} {len(started):4d}/{len(mine):<3d} "
            f"{len(kept):5d}/{len(mine):<3d} {waited:7d} {np.median(res) if res else float('nan'):9.2f} "
            f"{np.median(posture) if posture else float('nan'):8.3f}  "
            + "; ".join(errors + ([f"lost: {lost}"] if lost else []))
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1, allow_nan=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
