"""The paper's Table 1, reproduced: six target speeds x seeds x three controllers.

Controllers: conventional AVS; extended AVS as the paper built it (3 landmarks, the 3x3
``paper`` model); extended AVS with our default (``projective``, 12 landmarks). Runs are
independent, so they go to worker processes (one per core by default).
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import TABLE1_SPEEDS, RunConfig

#: The paper's Table 1 [px]: speed [mm/s] -> (proposed, conventional); None where it failed.
PAPER_TABLE1 = {
    150: (8.301651, 12.573951),
    300: (12.194477, 18.274611),
    600: (20.452076, 27.014025),
    750: (24.027504, 85.376846),
    900: (25.559967, None),
    1200: (28.600138, None),
}
#: Projected speed on the virtually static image [px/s], as the paper gives it.
PAPER_PX_S = {150: 32.4, 300: 64.8, 600: 129.6, 750: 162.0, 900: 194.4, 1200: 259.2}


@dataclass(frozen=True)
class Controller:
    key: str
    label: str
    changes: dict


CONTROLLERS = (
    Controller("conventional", "conventional AVS", dict(mode="conventional")),
    Controller("paper3", "extended, paper's 3x3 model, 3 landmarks", dict(mode="extended", model="paper", landmarks=3)),
    Controller("projective12", "extended, projective model, 12 landmarks", dict(mode="extended", model="projective", landmarks=12)),
)


def _one(base: RunConfig, changes: dict, camera_thread: bool | None = None) -> dict:
    from .sim import Simulation

    run = base.with_(**changes)
    try:
        r = Simulation(run, camera_thread=camera_thread).run()
        d = r.to_json()
        d["failed"] = bool(r.lost or not np.isfinite(r.mean_error_px))
        d["error"] = ""
    except Exception as e:  # a failed run is a result of the sweep, not a crash of it
        d = dict(mode=run.controller.mode, model=run.controller.model, speed_mm_s=run.world.speed_mm_s,
                 seed=run.seed, landmarks=run.world.landmarks, mean_error_px=float("nan"), failed=True,
                 error=f"{type(e).__name__}: {e}")
    return d


def sweep_jobs(base: RunConfig, seeds: int, speeds=TABLE1_SPEEDS) -> list[tuple[str, dict]]:
    jobs = []
    for ctrl in CONTROLLERS:
        for speed in speeds:
            for s in range(seeds):
                ch = dict(ctrl.changes, speed_mm_s=float(speed), seed=base.seed + s)
                jobs.append((ctrl.key, ch))
    return jobs


def run_sweep(base: RunConfig, out: Path, seeds: int = 3, jobs: int | None = None, speeds=TABLE1_SPEEDS,
              progress=None) -> dict:
    """Run the sweep and write ``table1.md``, ``table1.json`` and ``table1.png`` into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    todo = sweep_jobs(base, seeds, speeds)
    workers = jobs or os.cpu_count() or 1
    from .sim import warm_up

    # compile or load the kernels once, before the workers start: forked ones inherit them,
    # spawned ones load them from the cache numba has written by then
    warm_up(base.world.vision)
    t0 = time.perf_counter()
    results: list[tuple[str, dict]] = []
    if workers == 1:
        for i, (key, ch) in enumerate(todo):
            results.append((key, _one(base, ch)))
            if progress:
                progress(i + 1, len(todo))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            # every core runs a simulation already: no second camera thread in each
            futs = {pool.submit(_one, base, ch, False): key for key, ch in todo}
            for i, f in enumerate(as_completed(futs)):
                results.append((futs[f], f.result()))
                if progress:
                    progress(i + 1, len(todo))
    wall = time.perf_counter() - t0
    table = summarise(results, speeds)
    doc = {
        "settings": {"vision": base.world.vision, "path": base.world.path, "duration_s": base.duration,
                     "latency_ticks": base.controller.latency_ticks, "noise_px": base.world.pixel_noise,
                     "seeds": seeds, "first_seed": base.seed, "workers": workers},
        "wall_s": wall,
        "table": table,
        "paper": {str(k): {"px_s": PAPER_PX_S[k], "proposed": v[0], "conventional": v[1]} for k, v in PAPER_TABLE1.items()},
        "runs": [dict(r, controller=k) for k, r in results],
    }
    (out / "table1.json").write_text(json.dumps(doc, indent=2) + "\n")
    (out / "table1.md").write_text(markdown(doc))
    plot(doc, out / "table1.png")
    return doc


def summarise(results, speeds) -> dict:
    table = {}
    for ctrl in CONTROLLERS:
        rows = {}
        for speed in speeds:
            rs = [r for k, r in results if k == ctrl.key and float(r["speed_mm_s"]) == float(speed)]
            ok = [r["mean_error_px"] for r in rs if not r["failed"]]
            rows[str(speed)] = {
                "mean": float(np.mean(ok)) if ok else None,
                "std": float(np.std(ok)) if ok else None,
                "runs": len(rs),
                "failed": sum(1 for r in rs if r["failed"]),
                "vstif_error_px": _mean([r.get("vstif_error_px") for r in rs if not r["failed"]]),
                "tracker_error_px": _mean([r.get("tracker_error_px") for r in rs if not r["failed"]]),
            }
        table[ctrl.key] = {"label": ctrl.label, "rows": rows}
    return table


def _mean(vals):
    a = [v for v in vals if v is not None and np.isfinite(v)]
    return float(np.mean(a)) if a else None


def _cell(row) -> str:
    if row["mean"] is None:
        return f"fails ({row['failed']}/{row['runs']})"
    s = f"{row['mean']:.2f} ± {row['std']:.2f}"
    if row["failed"]:
        s += f" ({row['failed']}/{row['runs']} failed)"
    return s


def markdown(doc: dict) -> str:
    st, table = doc["settings"], doc["table"]
    lines = [
        "# Table 1, reproduced",
        "",
        f"Mean Euclidean norm of the left-image error [px] after 1 s settling; mean ± std over {st['seeds']} seeds; "
        f"{st['vision']} vision, {st['path']} path, {st['duration_s']:g} s per run, latency {st['latency_ticks']} tick, "
        f"pixel noise {st['noise_px']:g} px. Sweep wall time {doc['wall_s']:.1f} s on {st['workers']} workers.",
        "",
        "| speed mm/s | px/s (paper) | paper: proposed | paper: conventional | " + " | ".join(table[c.key]["label"] for c in CONTROLLERS) + " |",
        "| --- | --- | --- | --- | " + " | ".join("---" for _ in CONTROLLERS) + " |",
    ]
    for speed, (p_prop, p_conv) in PAPER_TABLE1.items():
        if str(speed) not in table[CONTROLLERS[0].key]["rows"]:
            continue
        cells = [_cell(table[c.key]["rows"][str(speed)]) for c in CONTROLLERS]
        lines.append(f"| {speed} | {PAPER_PX_S[speed]} | {p_prop:.2f} | {'fails' if p_conv is None else f'{p_conv:.2f}'} | "
                     + " | ".join(cells) + " |")
    lines += ["", "A run fails when the target leaves an image or the tracker loses it, or when its set-up is "
              "refused (e.g. a rectification whose calibration residual is too large)."]
    reasons = sorted({r["error"] for r in doc["runs"] if r.get("error")})
    if reasons:
        lines += ["", "Refused set-ups:", ""] + [f"- {e}" for e in reasons]
    lines.append("")
    return "\n".join(lines)


def plot(doc: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    sp = sorted(PAPER_TABLE1)
    ax.plot(sp, [PAPER_TABLE1[s][0] for s in sp], "k--o", mfc="none", label="paper: proposed (extended)")
    conv = [(s, PAPER_TABLE1[s][1]) for s in sp if PAPER_TABLE1[s][1] is not None]
    ax.plot([s for s, _ in conv], [v for _, v in conv], "k:s", mfc="none", label="paper: conventional (fails > 750)")
    colors = {"conventional": "tab:red", "paper3": "tab:orange", "projective12": "tab:blue"}
    for c in CONTROLLERS:
        rows = doc["table"][c.key]["rows"]
        xs = [int(s) for s in rows if rows[s]["mean"] is not None]
        ys = [rows[str(s)]["mean"] for s in xs]
        es = [rows[str(s)]["std"] for s in xs]
        ax.errorbar(xs, ys, yerr=es, fmt="-o", color=colors[c.key], capsize=3, label=f"ours: {c.label}")
        fails = [int(s) for s in rows if rows[s]["failed"]]
        if fails:
            ax.plot(fails, [1.0] * len(fails), "x", color=colors[c.key], ms=9)
    ax.set_xlabel("target speed [mm/s]")
    ax.set_ylabel("mean left-image error [px]")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(f"Table 1: {doc['settings']['vision']} vision, {doc['settings']['path']} path "
                 f"(x: a failed run)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
