#!/usr/bin/env python3
"""Where a tick's time goes in the MuJoCo world (timing only; the tests assert none of it).

    python bench/mujoco_bench.py            # about 20 s
    python bench/mujoco_bench.py --repeats 50 --arm ur5

Times, as medians with the 10th-90th percentile spread, on the real objects of the default
scene: building the world (URDF to compiled model), one physics step, one control period of
physics (33 steps), MuJoCo's render of one 640x480 frame, a grey stereo pair with its sensor
noise, render vision's ``measure()`` (the pair and both cameras' tracking), the projection and
the true image Jacobian; then a tick (command, physics, ``measure()``) without and with the
paper preset's lens (``k1 = -0.05``: a wider pinhole render and a remap) and exposure (1/60 s:
four sub-frame renders per image), alone and together. The load average is printed before and
after (the machine may be shared).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import avs_viz.world.mujoco  # noqa: E402, F401  (the GL backend before MuJoCo is imported)
from avs_viz.config import WorldConfig  # noqa: E402
from avs_viz.world.mujoco.vision import MujocoRenderVision  # noqa: E402
from avs_viz.world.mujoco.world import MujocoWorld  # noqa: E402


def timed(fn, repeats: int) -> np.ndarray:
    out = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t0
    return out


def show(name: str, seconds: np.ndarray, unit: str = "ms") -> None:
    k = 1e3 if unit == "ms" else 1e6
    p10, p50, p90 = np.percentile(seconds * k, [10, 50, 90])
    print(f"{name:34s} {p50:9.3f} {unit}  ({p10:.3f}-{p90:.3f})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--arm", default="panda")
    args = ap.parse_args(argv)
    import mujoco  # after the package picked the GL backend

    n = args.repeats
    print(f"mujoco {mujoco.__version__}, MUJOCO_GL={os.environ.get('MUJOCO_GL', '')}, load {os.getloadavg()}")
    cfg = WorldConfig(arm=args.arm)
    show("build the world", timed(lambda: MujocoWorld(cfg, np.random.default_rng(0)), 3))
    w = MujocoWorld(cfg, np.random.default_rng(0))
    print(f"physics step {w.physics_dt * 1e3:.4f} ms, {w.scene.substeps} steps a tick, gains {w.scene.kv.round(1)}")
    d = mujoco.MjData(w.model)
    d.qpos[w.scene.qpos_adr] = w.q0
    show("mj_step", timed(lambda: mujoco.mj_step(w.model, d), 50 * n), "us")
    u = 0.1 * np.sin(np.arange(w.n_joints))
    show("physics per tick (step(u))", timed(lambda: w.step(u), n))
    vision = MujocoRenderVision(w, 0.0, np.random.default_rng(1))
    r = vision.renderer
    show("render one frame (RGB)", timed(lambda: r.rgb(w.data, w.scene.camera_ids[0]), n))
    show("grey stereo pair, no noise", timed(lambda: r.gray(w.data), n))
    rng = np.random.default_rng(2)
    show("grey stereo pair with sensor noise", timed(lambda: r.gray(w.data, rng), n))
    show("render vision measure()", timed(vision.measure, n))
    show("project()", timed(w.project, n))
    show("true_jacobian()", timed(w.true_jacobian, n))
    w.target_moving = True

    def tick():
        w.plant.command(u, w.t)
        w.step()
        vision.measure()

    show("tick: command, step, measure", timed(tick, n))
    vision.close()
    for name, changes in (
        ("lens k1 = -0.05", dict(distortion_k1=-0.05)),
        ("exposure 1/60 s", dict(exposure_s=1.0 / 60.0)),
        ("lens and exposure (paper)", dict(distortion_k1=-0.05, exposure_s=1.0 / 60.0)),
    ):
        wc = MujocoWorld(replace(cfg, **changes), np.random.default_rng(0))
        vc = MujocoRenderVision(wc, 0.0, np.random.default_rng(1))
        wc.target_moving = True
        rc = vc.renderer
        show(f"grey pair, {name}", timed(lambda vc=vc: vc.render(), n))
        show(f"tick, {name}", timed(lambda wc=wc, vc=vc: (wc.plant.command(u, wc.t), wc.step(), vc.measure()), n))
        if rc._lens is not None:
            print(f"  lens margin {rc._lens[3]} px a side")
        vc.close()
    print(f"load {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
