"""A study's report: one table and one picture per output, made from the rows alone."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import ConfigError
from .plots import plot_output
from .provenance import provenance_text
from .rows import RUNS_FILE, read_rows
from .stats import _cells_by, _collect, _label, _values, interval
from .studyfile import STUDY_COPY, Output, Study, parse_study


def _fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, str):
        return v
    return f"{v:.3g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"


def _fmt_ci(m, lo, hi, n, total) -> str:
    if m is None:
        return f"– (0/{total})"
    s = _fmt(m) + ("" if lo is None else f" [{_fmt(lo)}, {_fmt(hi)}]")
    return s + (f" ({n}/{total})" if n < total else "")


def output_table(study: Study, rows: dict, o: Output) -> list[str]:
    vals = _values(study, rows, o.metric)
    xs, bys = _cells_by(study, o)
    n_cells = max(1, len(study.runs) // max(1, len(xs) * len(bys)))
    ref = bys[0]
    head = [*o.against] + [(f"{o.by} = {_label(b)}" if o.by else o.metric) for b in bys]
    paired = [b for b in bys[1:]] if o.by else []
    head += [f"{_label(b)} − {_label(ref)} (paired)" for b in paired]
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join("---" for _ in head) + " |"]
    for x in xs:
        cells = [_label(v) for v in x]
        got = {b: _collect(study, vals, o, x, b) for b in bys}
        for b in bys:
            cells.append(_fmt_ci(*interval(got[b].values()), len(got[b]), n_cells))
        for b in paired:
            common = sorted(set(got[b]) & set(got[ref]))
            diff = [got[b][k] - got[ref][k] for k in common]
            cells.append(_fmt_ci(*interval(diff), len(diff), n_cells))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def write_report(study: Study, out: str | os.PathLike, rows: dict | None = None) -> Path:
    """``report.md`` and one PNG per output, from the rows in ``out`` (nothing is run)."""
    out = Path(out)
    rows = read_rows(out) if rows is None else rows
    uniq = study.unique_runs()
    have = [rows[r.key] for r in uniq if r.key in rows]
    errors = sum(1 for r in have if r.get("error"))
    failed = sum(1 for r in have if r.get("failed"))
    axes = study.axes
    lines = [f"# Study: {study.name}", ""]
    if have:
        missing = f", {len(uniq) - len(have)} missing" if len(have) < len(uniq) else ""
        lines.append(
            f"{len(have)} of {len(uniq)} runs done{missing}; {failed} failed "
            f"(target lost, or the run raised: {errors})."
        )
    else:
        lines.append("No runs done yet.")
    seeds = ", ".join(map(str, study.seeds)) if len(study.seeds) <= 10 else f"{len(study.seeds)} ({study.seeds[0]}…)"
    axes_text = "; ".join(f"{a} = {', '.join(_label(v) for v in vs)}" for a, vs in axes.items()) or "none"
    lines += ["", f"Axes: {axes_text}; seeds {seeds}."]
    if study.base:
        lines.append("Base: " + ", ".join(f"{k} = {_label(v)}" for k, v in study.base.items()) + ".")
    if study.variants:
        lines += ["", "Variants:", ""]
        for n, vs in study.variants.items():
            lines.append(f"- {n}: " + (", ".join(f"{k} = {_label(v)}" for k, v in vs.items()) or "the base"))
    prov = provenance_text(have)
    if prov:
        lines += ["", prov]
    lines += [
        "",
        (
            "Cells: mean over the seeds with its 95% t interval [low, high]; (n/N) where only n of N runs "
            "gave a value. Paired columns: the mean per-seed difference (every value of the axis runs on the "
            "same seeds)."
        ),
    ]
    for o in study.outputs:
        png = f"{o.stem}.png"
        try:
            plot_output(study, rows, o, out / png)
        except Exception as e:  # a picture that cannot be drawn must not hide the table
            png = None
            lines += ["", f"(no picture: {type(e).__name__}: {e})"]
        title = o.title or f"{o.metric} against {' and '.join(o.against)}" + (f", by {o.by}" if o.by else "")
        lines += ["", f"## {title}", ""] + output_table(study, rows, o)
        if png:
            lines += ["", f"![{title}]({png})"]
    reasons = sorted({r["error"] for r in have if r.get("error")})
    if reasons:
        lines += ["", "Errors:", ""] + [f"- {e}" for e in reasons[:20]] + (["- …"] if len(reasons) > 20 else [])
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return out / "report.md"


def report_from_dir(out: str | os.PathLike, study: Study | None = None) -> Path:
    """Re-render the report of ``out`` from its rows (the study copy in ``out`` unless given)."""
    out = Path(out)
    if study is None:
        if not (out / STUDY_COPY).exists():
            raise ConfigError(f"{out} has no {STUDY_COPY}: name the study with --study FILE")
        study = parse_study((out / STUDY_COPY).read_text(), name=out.name, where=str(out / STUDY_COPY))
    if not (out / RUNS_FILE).exists():
        raise ConfigError(f"{out} has no {RUNS_FILE}: nothing to report")
    return write_report(study, out)
