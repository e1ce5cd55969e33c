"""The paper's Fig. 10: the left image's error over time, conventional against extended AVS, 750 mm/s.

The paper shows ``x_o - x_od`` of the left camera during its 750 mm/s run (Table 1: 85.4 px
mean for conventional AVS, 24.0 px for the proposed one). This runs the same comparison in
our world (the paper plant by default: ``docs/hardware.md``), one run per controller on one
seed, and plots the error's norm over the run's time with each controller's mean (after the
settling second, the Table 1 metric) in the legend. ``--controller published`` adds the
controllers as the paper built them (``controller.preset``).

    python -m avs_viz.experiments.fig10 --out docs/fig10.png [--vision render] [--plant paper]
        [--world kinematic] [--seed 0] [--duration 20] [--published]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..config import resolve
from ..errors import AVSError
from ..jsonout import dumps
from ..sim import Simulation

#: the compared controllers: label -> settings
CONTROLLERS = {
    "conventional AVS": {"mode": "conventional"},
    "extended AVS (ours)": {"mode": "extended"},
}
PUBLISHED = {
    "conventional AVS, as published": {"mode": "conventional", "controller": "published"},
    "extended AVS, as published": {"mode": "extended", "controller": "published"},
}


def run_series(settings: dict) -> dict:
    """One run's left-image error over time: ``{"t": [s], "error_px": [px], "mean": px, "max": px, "lost": bool}``;
    the time from the first tracking tick."""
    sim = Simulation(resolve(settings))
    r = sim.run()
    track = [rec for rec in sim.records if rec.phase == "track"]
    t0 = track[0].t if track else 0.0
    return {
        "t": [rec.t - t0 for rec in track],
        "error_px": [rec.error_px for rec in track],
        "mean": r.mean_error_px,
        "max": r.max_error_px,
        "lost": r.lost,
    }


def plot(series: dict, title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 3.6), dpi=110)
    for label, s in series.items():
        ax.plot(
            s["t"], s["error_px"], lw=0.9, label=f"{label}: mean {s['mean']:.2f} px" + (", LOST" if s["lost"] else "")
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("left image error |x_o - x_od| [px]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m avs_viz.experiments.fig10", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="the PNG to write (a JSON of the series beside it)")
    p.add_argument("--vision", default="render", choices=("render", "geometric"))
    p.add_argument("--plant", default="paper")
    p.add_argument("--world", default="kinematic", choices=("kinematic", "mujoco"))
    p.add_argument("--speed", type=float, default=750.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--published", action="store_true", help="add the controllers as the paper built them")
    args = p.parse_args(argv)
    base = {"vision": args.vision, "plant": args.plant, "world": args.world, "speed": args.speed}
    base |= {"seed": args.seed, "duration": args.duration}
    controllers = CONTROLLERS | (PUBLISHED if args.published else {})
    try:
        series = {label: run_series({**base, **ch}) for label, ch in controllers.items()}
    except AVSError as e:
        print(f"fig10: error: {e}", file=sys.stderr)
        return 2
    title = (
        f"Fig. 10 from our runs: {args.speed:g} mm/s, {args.vision} vision, {args.plant} plant, "
        f"{args.world} world, seed {args.seed}"
    )
    plot(series, title, args.out)
    summary = {k: {"mean_error_px": v["mean"], "max_error_px": v["max"], "lost": v["lost"]} for k, v in series.items()}
    args.out.with_suffix(".json").write_text(dumps({"settings": base, "runs": summary}) + "\n")
    for k, v in summary.items():
        print(f"{k}: mean {v['mean_error_px']:.2f} px, max {v['max_error_px']:.2f} px" + (" LOST" if v["lost"] else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
