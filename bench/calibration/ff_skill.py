"""Feed-forward diagnosis: how well extended AVS's fed-forward target motion predicts, from truth.

Not a result: the diagnosis behind ``ff_weigh`` (``controller/ff_weight.py``, docs/method.md,
"Curved paths"). One extended run per path on the dev split's base (``paths-dev.toml``: paper
plant, geometric vision, 15 s, amplitude 0.25 m, reversals at 5 m/s^2, the scene varied by
the seed). Per tracking tick the target's true image velocity
``v = (x_true - x'_true) / T`` (the target now and a tick ago, both seen from the camera now:
the world's truth) is compared, ``lag`` ticks later, with what the controller fed forward
(``status.v_target``, with the acceleration term), with the filter's velocity alone, and with
nothing (zero); printed: the rms error of each [px/s] (the left image's two coordinates), and
the VSTIF's own measurement of the target motion, ``dx'_ro / T``, at lag 0.

    python bench/calibration/ff_skill.py [--speed 1050] [--seed 100] [--lag 3]
        [--paths line circle eight random depth lissajous] [--set controller.ff_weigh=false]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from avs_viz.config import resolve
from avs_viz.sim import Simulation


def trace(settings: dict) -> tuple[float, dict[str, np.ndarray]]:
    """Run ``settings``; per tracking tick after the first second: the true target image
    velocity, the feed-forward, the filter's velocity and the VSTIF's measurement [px/s]."""
    sim = Simulation(resolve(settings))
    ctrl = sim.controller
    seen: dict[str, np.ndarray] = {}
    rows: dict[str, list] = {"true": [], "fed": [], "filter": [], "measured": []}
    tick = sim.tick

    def traced():
        f = ctrl.filter
        if not hasattr(f, "_traced"):
            update = f.update

            def update_traced(dx):
                seen["dx"] = np.array(dx, dtype=float)
                return update(dx)

            f.update, f._traced = update_traced, True
        seen.clear()
        tracking = sim.tracking
        rec = tick()
        if tracking:
            rows["true"].append((rec.x_true - rec.x_prime_true) / sim.dt)
            rows["fed"].append(np.array(ctrl.status.v_target, dtype=float))
            rows["filter"].append(f.velocity.copy())
            rows["measured"].append(seen.get("dx", np.full(4, np.nan)) / sim.dt)
        return rec

    sim.tick = traced
    result = sim.run()
    skip = int(round(1.0 / sim.dt))
    return result.mean_error_px, {k: np.array(v)[skip:] for k, v in rows.items()}


def rms(a: np.ndarray) -> float:
    """rms over ticks of the left image's error vector (coordinates 0, 1) [px/s]."""
    return float(np.sqrt(np.nanmean((a[:, :2] ** 2).sum(axis=1))))


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--speed", type=float, default=1050.0)
    p.add_argument("--seed", type=int, default=100)
    p.add_argument("--lag", type=int, default=3, help="ticks from a feed-forward to the velocity it is judged on")
    p.add_argument("--paths", nargs="+", default=["line", "circle", "eight", "random", "depth", "lissajous"])
    p.add_argument(
        "--set", action="append", default=[], metavar="PATH=JSON", help="a setting, e.g. controller.ff_weigh=false"
    )
    args = p.parse_args(argv)
    extra = {k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)}
    print(f"lag {args.lag} ticks; rms error [px/s] of each against the true image velocity")
    print("path       mean px | fed forward | filter v | nothing | VSTIF measured (lag 0)")
    for path in args.paths:
        settings = {
            "mode": "extended",
            "plant": "paper",
            "vision": "geometric",
            "path": path,
            "speed": args.speed,
            "seed": args.seed,
            "vary_scene": True,
            "world.amplitude_m": 0.25,
            "target_accel": 5,
            "duration": 15,
            **extra,
        }
        mean, r = trace(settings)
        n, lag = len(r["true"]), args.lag
        err = {k: rms(r["true"][lag:] - r[k][: n - lag]) for k in ("fed", "filter")}
        print(
            f"{path:10} {mean:7.2f} | {err['fed']:11.0f} | {err['filter']:8.0f} | {rms(r['true'][lag:]):7.0f} | "
            f"{rms(r['measured'] - r['true']):6.0f}"
        )


if __name__ == "__main__":
    main()
