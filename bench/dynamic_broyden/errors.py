"""The dynamic-Broyden mode's Jacobian and target-velocity errors over time (a PNG for
``docs/dynamic_broyden.md``), and what the method needs: variants that reach into the
controller (a different random walk on ``v``, a dither outside it), so not a study.

Nothing here is tuned: every mode runs with the configuration's defaults. Table 1 of the
three modes is a study: ``python app.py --study assets/studies/dynamic_broyden.toml --out DIR``.

The plot: seed 0, geometric vision, 300 and 900 mm/s, one in-process
:class:`~avs_viz.sim.Simulation` per mode with the true Jacobian every tick. The target's
true image velocity is taken from the world: ``TickRecord.x_true - TickRecord.x_prime_true``
over ``T``, i.e. ``world.true_features`` of the target now and one tick ago, both from the
arm's pose at the observation (the arm frozen); the controller never sees it. The estimate is
``controller.status.v_target`` of the same tick (extended: its filter's velocity;
dynamic-broyden: the ``v`` column of ``[J | v]``).

The variants: 20 s geometric runs, seeds 0-2, 300 and 900 mm/s, one after another in this
process (``bench/`` times things; this is the one table of it that is not a study).

    python bench/dynamic_broyden/errors.py [--png docs/dynamic_broyden_errors.png] [--no-plot] [--no-ablation]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from avs_viz.config import RunConfig, WorldConfig
from avs_viz.sim import Simulation

ROOT = Path(__file__).resolve().parents[2]
MODES = ("conventional", "extended", "dynamic-broyden")
SEEDS = (0, 1, 2)


def series(mode: str, speed: float, seed: int = 0, duration: float = 20.0) -> dict:
    rc = RunConfig(world=WorldConfig(vision="geometric"), duration=duration, seed=seed).with_(
        mode=mode, speed_mm_s=speed
    )
    sim = Simulation(rc, jacobian_every=1)
    sim.explore()
    t, jerr, verr, vtrue = [], [], [], []
    for _ in range(int(round(duration / sim.dt))):
        rec = sim.tick()
        v_true = (rec.x_true - rec.x_prime_true) / sim.dt  # (4,) [px/s], from the world's truth
        v_est = sim.controller.status.v_target
        t.append(sim.world.t_track)
        jerr.append(rec.jacobian_rel_error)
        verr.append(float(np.linalg.norm(v_est - v_true)))
        vtrue.append(float(np.linalg.norm(v_true)))
    return dict(t=np.array(t), jerr=np.array(jerr), verr=np.array(verr), vtrue=np.array(vtrue))


#: dynamic-broyden variants: what the method needs (a prior on v, slower forgetting, excitation)
#: and what happens without it; round values, not tuned
VARIANTS = (
    ("extended (the paper's method)", dict(mode="extended"), None, 0.0),
    ("dynamic RLS, q_v = 200 (the mode's default)", dict(mode="dynamic-broyden"), None, 0.0),
    ("dynamic RLS, published (q_v = 0)", dict(mode="dynamic-broyden"), 0.0, 0.0),
    ("dynamic RLS, q_v = 200, rho = 0.995", dict(mode="dynamic-broyden", rho=0.995), None, 0.0),
    ("dynamic RLS, q_v = 200, dither 0.05 rad/s", dict(mode="dynamic-broyden"), None, 0.05),
    ("dynamic Broyden (--estimator broyden)", dict(mode="dynamic-broyden", estimator="broyden"), None, 0.0),
)


def variant_run(settings: dict, q_v: float | None, dither: float, speed: float, seed: int) -> dict:
    """One 20 s geometric run; ``q_v`` replaces the RLS random walk after the exploration,
    ``dither`` [rad/s] adds seeded Gaussian joint-velocity noise to every tracking command
    (outside the controller: excitation the estimator sees in ``dtheta``)."""
    from avs_viz.controller.dynamic_broyden import make_dynamic_estimator

    rc = RunConfig(world=WorldConfig(vision="geometric"), duration=20.0, seed=seed).with_(speed_mm_s=speed, **settings)
    sim = Simulation(rc, jacobian_every=1)
    ctrl = sim.controller
    sim.explore()
    if q_v is not None:
        ctrl.estimator = make_dynamic_estimator(ctrl.config, ctrl.estimator.J, q_v=q_v)
    if dither:
        rng = np.random.default_rng(1000 + seed)
        step = ctrl.step
        ctrl.step = lambda obs: step(obs) + rng.normal(0.0, dither, ctrl.n)
    err, jerr, verr = [], [], []
    for _ in range(int(round(rc.duration / sim.dt))):
        rec = sim.tick()
        if sim.world.t_track > 1.0:
            err.append(rec.error_px)
            jerr.append(rec.jacobian_rel_error)
            verr.append(float(np.linalg.norm(ctrl.status.v_target - (rec.x_true - rec.x_prime_true) / sim.dt)))
    return dict(mean=float(np.mean(err)), max=float(np.max(err)), jerr=float(np.mean(jerr)), verr=float(np.mean(verr)))


def ablation(speeds=(300, 900)) -> str:
    lines = [
        "| variant | "
        + " | ".join(f"{s} mm/s: mean / max [px], \\|dJ\\|/\\|J\\|, \\|dv\\| [px/s]" for s in speeds)
        + " |",
        "| --- |" + " --- |" * len(speeds),
    ]
    for label, settings, q_v, dither in VARIANTS:
        cells = []
        for s in speeds:
            r = [variant_run(settings, q_v, dither, s, n) for n in SEEDS]
            cells.append(
                f"{np.mean([x['mean'] for x in r]):.2f} / {np.max([x['max'] for x in r]):.1f}, "
                f"{np.mean([x['jerr'] for x in r]):.3f}, {np.mean([x['verr'] for x in r]):.0f}"
            )
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(png: Path) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
    summary = {}
    colours = {"conventional": "tab:grey", "extended": "tab:blue", "dynamic-broyden": "tab:red"}
    for col, speed in enumerate((300, 900)):
        for m in MODES:
            s = series(m, speed)
            settled = s["t"] > 1.0
            summary[f"{m}@{speed}"] = dict(
                jacobian_rel_error_mean=float(np.nanmean(s["jerr"][settled])),
                v_error_px_s_mean=float(np.mean(s["verr"][settled])),
                v_true_px_s_mean=float(np.mean(s["vtrue"][settled])),
            )
            axes[0, col].plot(s["t"], s["jerr"], color=colours[m], lw=1, label=m)
            if m != "conventional":
                axes[1, col].plot(s["t"], s["verr"], color=colours[m], lw=1, label=f"{m}: |v - v_true|")
            else:
                axes[1, col].plot(s["t"], s["vtrue"], color="k", lw=0.8, ls=":", label="|v_true| (conventional)")
        axes[0, col].set_title(f"line path, {speed} mm/s, geometric vision, seed 0")
        axes[0, col].set_ylabel("|J - J_true| / |J_true|")
        axes[1, col].set_ylabel("target image velocity error [px/s]")
        axes[1, col].set_xlabel("tracking time [s]")
        axes[0, col].legend(fontsize=8)
        axes[1, col].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=90)
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--png", type=Path, default=ROOT / "docs/dynamic_broyden_errors.png")
    ap.add_argument("--no-plot", action="store_true")
    ap.add_argument("--no-ablation", action="store_true")
    a = ap.parse_args(argv)
    if not a.no_ablation:
        print("what the method needs (geometric, seeds 0-2, after 1 s; dJ, dv means over ticks and seeds)\n")
        print(ablation())
    if not a.no_plot:
        summary = plot(a.png)
        print(f"\nafter 1 s of tracking, seed 0 (plot {a.png}):")
        print(json.dumps(summary, indent=1, allow_nan=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
