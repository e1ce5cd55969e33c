"""The paper's Table 1, reproduced: six target speeds x seeds x four controllers.

Controllers: conventional AVS; extended AVS as the paper built it (the ``paper`` scene with
its 3 landmarks, the 3x3 ``paper`` model); extended AVS with our default (``projective``, 12
landmarks); and the landmark-free rival, dynamic Broyden. The sweep runs the study file
``assets/studies/table1.toml`` as any study is run: the controllers are its variants, the
speeds its grid, and the sweep's flags go over its base; its rows go to ``runs.jsonl`` in the output folder as they
finish, so an interrupted sweep finishes where it stopped. ``table1.md``, ``table1.json``
and ``table1.png`` are made from the rows, with the paper's numbers beside ours.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..assets import assets_dir
from ..config import TABLE1_SPEEDS, ControllerConfig, RunConfig, resolve, settings_of
from ..jsonout import dumps
from .engine import run_study
from .provenance import provenance_text
from .studyfile import Study, load_study, with_changes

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
    """A variant of the Table 1 study: ``key`` its name, ``label`` its column, ``changes`` its settings."""

    key: str
    label: str
    changes: dict


def table1_file() -> Path:
    """The Table 1 study, ``assets/studies/table1.toml``."""
    return assets_dir() / "studies" / "table1.toml"


def table1_study(base: dict | None = None, seeds=None, speeds=None) -> Study:
    """The Table 1 study file, with ``base`` settings over its own ``[base]`` (the sweep's
    flags), ``seeds`` (a list) and ``speeds`` [mm/s] in place of its own."""
    study = load_study(table1_file())
    changes = {}
    if base:
        changes["base"] = {**study.base, **{k: v for k, v in base.items() if k not in ("seed", "speed")}}
    if seeds is not None:
        changes["seeds"] = tuple(seeds)
    if speeds is not None:
        changes["grid"] = {**study.grid, "speed": [float(v) for v in speeds]}
    return with_changes(study, **changes) if changes else study


def controllers(study: Study | None = None) -> tuple[Controller, ...]:
    """The study's variants as the table's columns, in the file's order."""
    study = study or load_study(table1_file())
    return tuple(Controller(k, study.labels.get(k, k), dict(v)) for k, v in study.variants.items())


#: The four controllers of ``assets/studies/table1.toml``: conventional AVS; extended AVS as the
#: paper built it (its scene, 3 landmarks, its 3x3 model); extended AVS with our default model;
#: and the landmark-free rival, dynamic Broyden.
CONTROLLERS = controllers()


def run_sweep(
    base: RunConfig | dict,
    out: Path,
    seeds: int = 3,
    jobs: int | None = None,
    speeds=TABLE1_SPEEDS,
    progress=None,
    scheduler=None,
) -> dict:
    """Run the sweep (what ``out/runs.jsonl`` lacks of it) and write ``table1.md``, ``table1.json``
    and ``table1.png`` into ``out``.

    Args:
        base: the scenario: settings under the CLI's names (``study.settings_from_args``), or a
            RunConfig the CLI can express. Its seed is the first of ``seeds`` consecutive seeds.
        progress: true for a progress bar on stderr.
    """
    settings = dict(base) if isinstance(base, dict) else settings_of(base)
    first = int(settings.get("seed", 0))
    study = table1_study(settings, range(first, first + seeds), speeds)
    t0 = time.perf_counter()
    res = run_study(study, out, jobs=jobs, scheduler=scheduler, progress=bool(progress), report=False)
    wall = time.perf_counter() - t0
    results = [
        (dict(r.cell)["variant"], float(dict(r.cell)["speed"]), res.rows[r.key])
        for r in study.runs
        if r.key in res.rows
    ]
    run = resolve(dict(settings, seed=first))
    table = summarise(results, speeds)
    hw = next((r for _, _, r in results if r.get("plant") is not None), {})
    doc = {
        "settings": {
            "vision": run.world.vision,
            "path": run.world.path,
            "duration_s": run.duration,
            "latency_ticks": run.controller.latency_ticks,
            "noise_px": run.world.pixel_noise,
            # the hardware the world simulated, as each run's summary names it (the same for every run)
            **{k: hw.get(k) for k in HARDWARE_KEYS},
            "seeds": seeds,
            "first_seed": first,
            "workers": res.workers,
        },
        "code": provenance_text([r for _, _, r in results]),
        "commits": sorted({str(r.get("commit")) for _, _, r in results}),
        "wall_s": wall,
        "runs_computed": res.computed,
        "runs_reused": res.skipped,
        "runs_run_s": float(sum(r.get("wall_s") or 0.0 for _, _, r in results)),  # each run's own wall time, summed
        "table": table,
        "paper": {
            str(k): {"px_s": PAPER_PX_S[k], "proposed": v[0], "conventional": v[1]} for k, v in PAPER_TABLE1.items()
        },
        "runs": [dict(r, controller=k) for k, _, r in results],
    }
    out = Path(out)
    (out / "table1.json").write_text(dumps(doc) + "\n")
    (out / "table1.md").write_text(markdown(doc))
    plot(doc, out / "table1.png")
    return doc


def summarise(results, speeds) -> dict:
    """Cells of the table from ``(controller key, speed, row)`` triples: mean and sample standard
    deviation (ddof=1) of the runs that did not fail, and how many did. The std is None for a
    cell with a single run that did not fail: one seed says nothing of the spread."""
    table = {}
    for ctrl in CONTROLLERS:
        rows = {}
        for speed in speeds:
            rs = [r for k, sp, r in results if k == ctrl.key and sp == float(speed)]
            ok = [r["mean_error_px"] for r in rs if not r["failed"]]
            peaks = [r["max_error_px"] for r in rs if not r["failed"] and r.get("max_error_px") is not None]
            rows[str(speed)] = {
                "mean": float(np.mean(ok)) if ok else None,
                "std": float(np.std(ok, ddof=1)) if len(ok) > 1 else None,
                "max": float(np.max(peaks)) if peaks else None,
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
    s = f"{row['mean']:.2f}" + ("" if row["std"] is None else f" ± {row['std']:.2f}")
    if row.get("max") is not None:
        s += f" (max {row['max']:.1f})"
    if row["failed"]:
        s += f" ({row['failed']}/{row['runs']} failed)"
    return s


#: the run summary's keys of the simulated hardware (docs/hardware.md), carried into the table's settings
HARDWARE_KEYS = (
    "plant",
    "servo_lag_ms",
    "accel_limit",
    "plant_delay_ms",
    "exposure_ms",
    "distortion_k1",
    "target_accel",
    "frame_drop",
    "world",
    "mujoco_version",
)


def _hardware(st: dict) -> str:
    """The plant in words, e.g. ``plant paper (servo lag 16 ms, ...)``; "" for runs that predate the keys."""
    if st.get("plant") is None:
        return ""
    mujoco = st.get("world") == "mujoco"  # the servo's lag and acceleration are the arm's own there
    where = f"the MuJoCo world (MuJoCo {st.get('mujoco_version')}, its arm's own dynamics), " if mujoco else ""
    ideal = mujoco or (st["servo_lag_ms"] == 0 and st["accel_limit"] is None)
    ideal = ideal and st["exposure_ms"] == 0
    ideal = ideal and st["distortion_k1"] == 0 and st["target_accel"] is None and st["frame_drop"] == 0
    if ideal and abs(st["plant_delay_ms"] - 1e3 * st["latency_ticks"] * ControllerConfig().dt) < 1e-6:
        return where + "ideal plant, "
    inf = "none"
    parts = (
        []
        if mujoco
        else [
            f"servo lag {st['servo_lag_ms']:g} ms",
            f"acceleration limit {inf if st['accel_limit'] is None else format(st['accel_limit'], 'g') + ' rad/s^2'}",
        ]
    )
    parts += [
        f"true delay {st['plant_delay_ms']:.1f} ms",
        f"exposure {st['exposure_ms']:.1f} ms",
        f"distortion k1 {st['distortion_k1']:g}",
        f"reversals {'instant' if st['target_accel'] is None else format(st['target_accel'], 'g') + ' m/s^2'}",
        f"frame drops {st['frame_drop']:g}",
    ]
    return f"{where}plant {st['plant']} ({', '.join(parts)}), "


def markdown(doc: dict) -> str:
    st, table = doc["settings"], doc["table"]
    lines = [
        "# Table 1, reproduced",
        "",
        "Mean Euclidean norm of the left-image error [px] after 1 s settling; "
        f"mean ± sample std (ddof=1) over {st['seeds']} seeds "
        "(max: the largest error of any of them); "
        f"{st['vision']} vision, {st['path']} path, {st['duration_s']:g} s per run, "
        f"latency {st['latency_ticks']} tick, "
        + _hardware(st)
        + f"pixel noise {st['noise_px']:g} px. "
        + (
            f"Every run was done before (runs.jsonl); their own wall times sum to {doc['runs_run_s']:.0f} s."
            if doc.get("runs_reused") and not doc.get("runs_computed")
            else f"Sweep wall time {doc['wall_s']:.1f} s on {st['workers']} workers"
            + (f" ({doc['runs_reused']} of the runs done before, in runs.jsonl)." if doc.get("runs_reused") else ".")
        ),
        "",
        "| speed mm/s | px/s (paper) | paper: proposed | paper: conventional | "
        + " | ".join(table[c.key]["label"] for c in CONTROLLERS)
        + " |",
        "| --- | --- | --- | --- | " + " | ".join("---" for _ in CONTROLLERS) + " |",
    ]
    for speed, (p_prop, p_conv) in PAPER_TABLE1.items():
        if str(speed) not in table[CONTROLLERS[0].key]["rows"]:
            continue
        cells = [_cell(table[c.key]["rows"][str(speed)]) for c in CONTROLLERS]
        conv = "fails" if p_conv is None else f"{p_conv:.2f}"
        lines.append(f"| {speed} | {PAPER_PX_S[speed]} | {p_prop:.2f} | {conv} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "A run fails when the target leaves an image or the tracker loses it, or when its set-up is "
        "refused (e.g. a rectification whose calibration residual is too large).",
    ]
    if doc.get("code"):
        lines += ["", doc["code"]]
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
    colors = {
        "conventional": "tab:red",
        "paper3": "tab:orange",
        "projective12": "tab:blue",
        "dynamic-broyden": "tab:green",
    }
    for c in CONTROLLERS:
        rows = doc["table"][c.key]["rows"]
        xs = [int(s) for s in rows if rows[s]["mean"] is not None]
        ys = [rows[str(s)]["mean"] for s in xs]
        es = [rows[str(s)]["std"] or 0.0 for s in xs]
        ax.errorbar(xs, ys, yerr=es, fmt="-o", color=colors[c.key], capsize=3, label=f"ours: {c.label}")
        fails = [int(s) for s in rows if rows[s]["failed"]]
        if fails:
            ax.plot(fails, [1.0] * len(fails), "x", color=colors[c.key], ms=9)
    ax.set_xlabel("target speed [mm/s]")
    ax.set_ylabel("mean left-image error [px]")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(
        f"Table 1: {doc['settings']['vision']} vision, {doc['settings']['path']} path (x: a failed run)", fontsize=9
    )
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
