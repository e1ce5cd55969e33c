"""Calibration under pixel noise: one view (the start pose) against views pooled over the
exploration poses.

For each scene, noise level and seed, the world and the geometric sensor are built as
``avs_viz.sim.Simulation`` builds them (the same seed streams), the arm is moved through the
controller's exploration (``exploration_moves`` x ``explore_cycles`` from the start pose,
one move per tick) and ``vision.calibration_points()`` is gathered at every pose. Then:

- one view: ``StereoRectifier.from_correspondences`` of the start pose's marks, as the
  controller calibrates today (``max_residual_px=3``);
- pooled: ``StereoRectifier.from_views`` of all the poses' marks.

Printed: refusals out of the seeds, and the true row error of the accepted rectifications:
``max |y'_l - y'_r|`` of the marks' noise-free projections (``world.project()`` at the start
pose) through the estimated homographies [px]; median and max over the accepted seeds.

    .venv/bin/python bench/calibration/run.py [--seeds 20] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import warnings

import numpy as np

from avs_viz.config import ControllerConfig, WorldConfig
from avs_viz.controller.jacobian import exploration_moves
from avs_viz.controller.stereo import StereoRectifier
from avs_viz.errors import RectificationError
from avs_viz.scene import scene_world
from avs_viz.world.sensors import GeometricVision
from avs_viz.world.world import World

NOISES = (0.3, 1.0, 2.0, 3.0)


def gather_views(world_config: WorldConfig, seed: int, noise_px: float, controller: ControllerConfig):
    """``(world, views)``: the marks seen at the start pose and after every exploration move
    (the start pose's noise from the vision's stream, the others' from the calibration's)."""
    seeds = np.random.SeedSequence(seed).spawn(5)  # as avs_viz.sim.Simulation
    world = World(world_config, np.random.default_rng(seeds[0]), dt=controller.dt)
    vision = GeometricVision(world, noise_px, np.random.default_rng(seeds[1]))
    calibration_rng = np.random.default_rng(seeds[4])
    views = [vision.calibration_points()]
    moves = np.tile(exploration_moves(world.n_joints, controller.explore_step), (controller.explore_cycles, 1))
    for move in moves:
        world.step(move / controller.dt)
        views.append(vision.calibration_points(calibration_rng))
    return world, views


def true_row_error(world: World, rect: StereoRectifier) -> float:
    """Max row disagreement [px] of the marks' noise-free projections at the start pose."""
    p = world.project(q=world.q0)
    left = np.vstack([p.landmarks_left, p.calibration_left])
    right = np.vstack([p.landmarks_right, p.calibration_right])
    return float(rect.row_residual(left, right).max())


def measure(scene: str, seeds: int, controller: ControllerConfig) -> list[dict]:
    wc = scene_world(scene)
    size = (wc.width, wc.height)
    rows = []
    for noise in NOISES:
        out = {"one view": [], "pooled": []}
        reasons = {"one view": [], "pooled": []}
        for seed in range(seeds):
            world, views = gather_views(wc, seed, noise, controller)
            for kind, build in (
                ("one view", lambda v=views: StereoRectifier.from_correspondences(*v[0], size, max_residual_px=3.0)),
                ("pooled", lambda v=views: StereoRectifier.from_views(v, size)),
            ):
                try:
                    out[kind].append(true_row_error(world, build()))
                except RectificationError as e:
                    out[kind].append(None)
                    reasons[kind].append(re.sub(r"\d[\d.]*", "#", str(e))[:70])
        for kind, errs in out.items():
            ok = [e for e in errs if e is not None]
            rows.append(
                {
                    "scene": scene,
                    "noise_px": noise,
                    "calibration": kind,
                    "views": 1 if kind == "one view" else len(views),
                    "marks": len(views[0][0]),
                    "refused": len(errs) - len(ok),
                    "seeds": seeds,
                    "true_row_error_median_px": float(np.median(ok)) if ok else None,
                    "true_row_error_max_px": float(np.max(ok)) if ok else None,
                    "refusals": sorted(set(reasons[kind])),
                }
            )
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--scenes", nargs="+", default=["default", "paper"])
    ap.add_argument("--explore-step", type=float, default=ControllerConfig.explore_step, help="[rad]")
    ap.add_argument("--explore-cycles", type=int, default=ControllerConfig.explore_cycles)
    ap.add_argument("--json", help="write the rows as strict JSON here")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")  # marks near the border: from_correspondences warns
    controller = ControllerConfig(explore_step=args.explore_step, explore_cycles=args.explore_cycles)
    print(f"exploration: step {controller.explore_step} rad, {controller.explore_cycles} cycles")
    rows = [r for scene in args.scenes for r in measure(scene, args.seeds, controller)]
    print(
        f"{'scene':8} {'noise':>5} {'calibration':12} {'views':>5} {'marks':>5} {'refused':>8} "
        f"{'row err median':>14} {'max':>7}  [px, true, accepted seeds]"
    )
    for r in rows:
        med, mx = r["true_row_error_median_px"], r["true_row_error_max_px"]
        print(
            f"{r['scene']:8} {r['noise_px']:5.1f} {r['calibration']:12} {r['views']:5d} {r['marks']:5d} "
            f"{r['refused']:3d}/{r['seeds']:<4d} {'-' if med is None else f'{med:.3f}':>14} "
            f"{'-' if mx is None else f'{mx:.3f}':>7}  {'; '.join(r['refusals'])}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1, allow_nan=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
