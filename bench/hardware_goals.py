"""The numbers of issue "Real hardware", checked against the committed tables.

Each part reads what a command of the README wrote and prints, per goal, the measured
figure, the bound and whether it is met; it runs nothing itself.

    python bench/hardware_goals.py --table1-paper docs/table1_plant_paper   # --sweep --plant paper --seeds 5
    python bench/hardware_goals.py --envelope docs/studies/envelope         # --study assets/studies/envelope.toml
    python bench/hardware_goals.py --ideal docs/table1 --before REV         # the ideal Table 1 against REV's

- ``--table1-paper``: under ``--plant paper`` (render vision, 5 seeds), extended (projective
  model, 12 landmarks) has a mean error at most half the paper's proposed-AVS figure at every
  speed, at most 0.6x conventional's at every speed >= 300 mm/s, and a max error no larger
  than conventional's at every speed. A failed run counts against its controller.
- ``--envelope``: in every cell (noise x servo lag x plant delay x speed) extended's mean over
  the seeds is below conventional's, and no run loses the target with extended where
  conventional, on the same seed, does not. Writes ``DIR/cells.md`` (every cell) and
  ``DIR/envelope-ratio.png`` (the ratio as a heat-map, coloured about 1).
- ``--ideal``: the ideal-plant Table 1 is no worse than at git revision ``REV`` at any speed
  by more than the larger of 0.05 px and 5 %, controller by controller, paired by run (the
  seeds that ran and did not fail both then and now), and no cell has more failed runs.

Exit status: 0 when every goal checked is met, 1 when one is not, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from avs_viz.config import ControllerConfig
from avs_viz.errors import AVSError
from avs_viz.experiments import read_rows
from avs_viz.experiments.table1 import PAPER_TABLE1

EXTENDED, CONVENTIONAL = "projective12", "conventional"
DT = ControllerConfig().dt  # [s] the control period (the runs' summaries do not carry it)


def _fail(msg: str):
    print(f"hardware_goals: {msg}", file=sys.stderr)
    raise SystemExit(2)


def _load_table(path: Path) -> dict:
    f = path / "table1.json" if path.is_dir() else path
    try:
        return json.loads(f.read_text())
    except (OSError, ValueError) as e:
        _fail(f"cannot read {f}: {e}")


def _row(doc: dict, ctrl: str, speed) -> dict:
    try:
        return doc["table"][ctrl]["rows"][str(speed)]
    except KeyError:
        _fail(f"no {ctrl!r} at {speed} mm/s in the table")


def _fmt(v, nd: int = 2) -> str:
    return "fails" if v is None else f"{v:.{nd}f}"


def table1_paper(path: Path) -> bool:
    doc = _load_table(path)
    s = doc["settings"]
    print(f"## Table 1 under the paper plant ({path})\n")
    print(f"settings: {s}\n")
    print("| speed | ext mean | <= paper/2 | conv mean | ext/conv | <= 0.6 | ext max | conv max | max ok |")
    print("| ---: | ---: | ---: | ---: | ---: | --- | ---: | ---: | --- |")
    ok_all = True
    for speed, (proposed, _) in PAPER_TABLE1.items():
        e, c = _row(doc, EXTENDED, speed), _row(doc, CONVENTIONAL, speed)
        e_mean = e["mean"] if not e["failed"] else None
        c_mean = c["mean"] if not c["failed"] else None
        half = proposed / 2
        ok_half = e_mean is not None and e_mean <= half
        ratio = None if e_mean is None or not c_mean else e_mean / c_mean
        ok_ratio = speed < 300 or (ratio is not None and ratio <= 0.6) or (e_mean is not None and c_mean is None)
        ok_max = e_mean is not None and (c["max"] is None or (e["max"] is not None and e["max"] <= c["max"]))
        ok_all &= ok_half and ok_ratio and ok_max
        print(
            f"| {speed} | {_fmt(e_mean)} | {half:.1f} {'yes' if ok_half else '**no**'} | {_fmt(c_mean)} | "
            f"{_fmt(ratio)} | {'n/a' if speed < 300 else ('yes' if ok_ratio else '**no**')} | "
            f"{_fmt(e['max'], 1)} | {_fmt(c['max'], 1)} | {'yes' if ok_max else '**no**'} |"
        )
    print(f"\nall met: {'yes' if ok_all else 'no'}\n")
    return ok_all


def _untold(row: dict) -> float:
    """The delay the controller was not told [ms]: the true one less its latency (ticks of 1/30 s)."""
    return round(row["plant_delay_ms"] - 1e3 * row["latency"] * DT, 1) + 0.0  # + 0.0: no "-0"


def envelope(path: Path) -> bool:
    rows = list(read_rows(path).values())
    if not rows:
        _fail(f"no rows in {path}/runs.jsonl")
    cells: dict[tuple, dict[str, dict[int, dict]]] = defaultdict(lambda: defaultdict(dict))
    for r in rows:
        if r.get("error"):
            _fail(f"run {r['key']} raised: {r['error']}")
        cell = (r["noise_px"], r["servo_lag_ms"], _untold(r), r["speed_mm_s"])
        cells[cell][r["mode"]][r["seed"]] = r
    lines = [
        "| noise px | servo lag ms | untold delay ms | speed mm/s | conventional | extended | ext/conv | "
        "ext lost, conv not |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    worse, lost_pairs, n_cells = [], [], 0
    ratio = {}
    for cell in sorted(cells):
        by_mode = cells[cell]
        conv, ext = by_mode.get("conventional", {}), by_mode.get("extended", {})
        seeds = sorted(set(conv) & set(ext))
        if not seeds:
            continue
        n_cells += 1
        cm = float(np.mean([conv[k]["mean_error_px"] for k in seeds]))
        em = float(np.mean([ext[k]["mean_error_px"] for k in seeds]))
        lost = [k for k in seeds if ext[k]["lost"] and not conv[k]["lost"]]
        ratio[cell] = em / cm if cm > 0 else np.nan
        if not em < cm:
            worse.append(cell)
        lost_pairs += [(cell, k) for k in lost]
        lines.append(
            f"| {cell[0]:g} | {cell[1]:g} | {cell[2]:g} | {cell[3]:g} | {cm:.2f} | {em:.2f} | {ratio[cell]:.2f} | "
            f"{len(lost)}/{len(seeds)} |"
        )
    (path / "cells.md").write_text(
        f"# Envelope, cell by cell\n\nMean left-image error over the seeds [px], {len(rows)} runs "
        f"(`python bench/hardware_goals.py --envelope {path}`).\n\n" + "\n".join(lines) + "\n"
    )
    _heatmap(ratio, path / "envelope-ratio.png", len({r["seed"] for r in rows}))
    print(f"## Envelope ({path}): {n_cells} cells, {len(rows)} runs\n")
    print(f"- cells where extended's mean is not below conventional's: {len(worse)} of {n_cells}")
    for c in worse:
        print(f"  - noise {c[0]:g} px, lag {c[1]:g} ms, untold {c[2]:g} ms, {c[3]:g} mm/s: ratio {ratio[c]:.2f}")
    print(f"- runs where extended lost the target and conventional (same seed) did not: {len(lost_pairs)}")
    for c, k in lost_pairs:
        print(f"  - noise {c[0]:g} px, lag {c[1]:g} ms, untold {c[2]:g} ms, {c[3]:g} mm/s, seed {k}")
    finite = np.array([v for v in ratio.values() if np.isfinite(v)])
    if len(finite):
        print(f"- ratio ext/conv: median {np.median(finite):.2f}, worst {finite.max():.2f}")
    print(f"- every cell: {path / 'cells.md'}; heat-map: {path / 'envelope-ratio.png'}")
    ok = not worse and not lost_pairs
    print(f"\nall met: {'yes' if ok else 'no'}\n")
    return ok


def _heatmap(ratio: dict, out: Path, n_seeds: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    noises = sorted({c[0] for c in ratio})
    lags = sorted({c[1] for c in ratio})
    delays = sorted({c[2] for c in ratio})
    speeds = sorted({c[3] for c in ratio})
    ys = [(n, g) for n in noises for g in lags]
    finite = np.array([v for v in ratio.values() if np.isfinite(v) and v > 0])
    if not len(finite):
        return
    span = max(finite.max(), 1.0 / finite.min(), 1.1)  # a log scale symmetric about 1
    norm = LogNorm(vmin=1.0 / span, vmax=span)
    fig, axes = plt.subplots(1, len(speeds), figsize=(3.2 * len(speeds) + 1.2, 0.42 * len(ys) + 1.6), squeeze=False)
    for ax, sp in zip(axes[0], speeds):
        m = np.array([[ratio.get((n, g, d, sp), np.nan) for d in delays] for n, g in ys])
        im = ax.imshow(m, cmap="RdBu_r", norm=norm, aspect="auto")
        for i in range(m.shape[0]):
            for j in range(m.shape[1]):
                if np.isfinite(m[i, j]):
                    ax.text(j, i, f"{m[i, j]:.2f}", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(delays)), [f"{d:g}" for d in delays])
        ax.set_yticks(range(len(ys)), [f"{n:g} px, {g:g} ms" for n, g in ys])
        ax.set_xlabel("delay the controller is not told [ms]")
        ax.set_title(f"{sp:g} mm/s")
    axes[0][0].set_ylabel("pixel noise, servo lag")
    fig.colorbar(im, ax=axes[0].tolist(), label="mean error, extended / conventional")
    fig.suptitle(f"Envelope: extended / conventional AVS (below 1: extended better), {n_seeds} seeds", fontsize=9)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _git_text(rev: str, f: Path) -> str:
    rel = subprocess.run(
        ["git", "ls-files", "--full-name", str(f)], capture_output=True, text=True, check=False
    ).stdout.strip()
    show = subprocess.run(["git", "show", f"{rev}:{rel}"], capture_output=True, text=True, check=False)
    if show.returncode != 0 or not rel:
        _fail(f"cannot read {f} at {rev}: {show.stderr.strip() or 'not tracked'}")
    return show.stdout


def ideal(path: Path, before: str) -> bool:
    """Paired by run: a cell's mean over the seeds that ran (and did not fail) both before and now."""
    import tempfile

    from avs_viz.experiments import load_study

    if not path.is_dir():
        _fail(f"--ideal wants the sweep's folder (with study.toml and runs.jsonl), got {path}")
    study = load_study(path / "study.toml")
    where = {r.key: (dict(r.cell).get("variant"), dict(r.cell)["speed"], r.seed) for r in study.runs}
    now = read_rows(path)
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "runs.jsonl").write_text(_git_text(before, path / "runs.jsonl"))
        old = read_rows(tmp)
    cells: dict[tuple, list] = defaultdict(list)
    for key, (variant, speed, seed) in where.items():
        if key in now and key in old:
            cells[(variant, speed)].append((seed, old[key], now[key]))
    print(f"## The ideal Table 1 ({path}) against {before}, paired by run\n")
    print("| controller | speed | seeds | before | now | change | failed before / now | within max(0.05 px, 5 %) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | --- | --- |")
    ok_all = True
    variants = list(study.variants) or [None]
    for variant in variants:
        for speed in sorted({sp for v, sp in cells if v == variant}):
            trio = cells[(variant, speed)]
            f_old = sum(o["failed"] for _, o, _ in trio)
            f_new = sum(n["failed"] for _, _, n in trio)
            both = [(o["mean_error_px"], n["mean_error_px"]) for _, o, n in trio if not o["failed"] and not n["failed"]]
            a = float(np.mean([o for o, _ in both])) if both else None
            b = float(np.mean([n for _, n in both])) if both else None
            ok = f_new <= f_old and (a is None or b - a <= max(0.05, 0.05 * a))
            ok_all &= ok
            print(
                f"| {variant} | {speed:g} | {len(both)} | {_fmt(a)} | {_fmt(b)} | "
                f"{'n/a' if a is None else f'{b - a:+.2f}'} | {f_old} / {f_new} | {'yes' if ok else '**no**'} |"
            )
    print(f"\nall met: {'yes' if ok_all else 'no'}\n")
    return ok_all


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--table1-paper", type=Path, metavar="DIR")
    p.add_argument("--envelope", type=Path, metavar="DIR")
    p.add_argument("--ideal", type=Path, metavar="DIR")
    p.add_argument("--before", metavar="REV", help="with --ideal: the git revision to compare with")
    a = p.parse_args(argv)
    if a.ideal and not a.before:
        p.error("--ideal needs --before REV")
    if not (a.table1_paper or a.envelope or a.ideal):
        p.error("give --table1-paper, --envelope or --ideal")
    ok = True
    try:
        if a.table1_paper:
            ok &= table1_paper(a.table1_paper)
        if a.envelope:
            ok &= envelope(a.envelope)
        if a.ideal:
            ok &= ideal(a.ideal, a.before)
    except AVSError as e:
        _fail(str(e))
    except (KeyError, TypeError) as e:  # a table or row without the keys these goals read
        _fail(f"the table or its rows lack what the goals read ({type(e).__name__}: {e}); made by an older version?")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
