#!/usr/bin/env python3
"""Closed-loop runs in the MuJoCo world beside the kinematic one (same configuration and seed).

    python bench/mujoco_run.py                       # conventional AVS, render vision, line, 10 s
    python bench/mujoco_run.py --set vision=geometric --set speed_mm_s=600 --duration 20

The run loop is the project's :class:`~avs_viz.sim.Simulation`, unchanged: the MuJoCo run is
the same configuration with ``world.engine = "mujoco"`` (:func:`mujoco_simulation`).
Prints each world's mean / max tracking error [px], lost ticks and the
ticks' wall time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import avs_viz.world.mujoco  # noqa: E402, F401  (the GL backend before MuJoCo is imported)
from avs_viz.config import RunConfig, parse_setting  # noqa: E402
from avs_viz.sim import Simulation  # noqa: E402
from avs_viz.world.mujoco.run_world import MujocoRunWorld  # noqa: E402


def mujoco_simulation(run: RunConfig, **world_kw) -> Simulation:
    """The project's Simulation of ``run`` in the MuJoCo world (``world.engine``), the same
    seed's scene; ``world_kw``: :class:`MujocoRunWorld`'s (``drive``, ``principal``)."""
    rc = run.with_(engine="mujoco")
    if not world_kw:
        return Simulation(rc, camera_thread=False)
    seeds = np.random.SeedSequence(rc.seed).spawn(6)
    resolved = Simulation(rc, camera_thread=False).run_config  # the true delay resolved
    c = resolved.controller
    world = MujocoRunWorld(resolved.world, seeds, seed=rc.seed, dt=c.dt, latency_ticks=c.latency_ticks, **world_kw)
    return Simulation(rc, camera_thread=False, world=world)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a RunConfig field")
    ap.add_argument("--duration", type=float, default=10.0, help="tracking time [s]")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    changes = dict(parse_setting(s) for s in args.set)
    run = RunConfig(duration=args.duration, seed=args.seed).with_(**changes)
    for name, make in (("kinematic", lambda r: Simulation(r, camera_thread=False)), ("mujoco", mujoco_simulation)):
        sim = make(run)
        t0 = time.perf_counter()
        res = sim.run()
        wall = time.perf_counter() - t0
        print(
            f"{name:9s} {run.controller.mode} {run.world.vision} {run.world.path} {run.world.speed_mm_s:g} mm/s: "
            f"mean {res.mean_error_px:.2f} px, max {res.max_error_px:.2f} px, lost {res.lost_ticks} ticks, "
            f"tracker {res.tracker_error_px:.3f} px, calibration {res.calibration_residual_px:.3f} px, "
            f"{1e3 * wall / sim.tick_count:.1f} ms a tick"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
