"""Statistics of a study's rows: a metric per cell and seed, means with 95 % t intervals, paired differences."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np

from .rows import ON_ERROR
from .studyfile import Output, Study


def _values(study: Study, rows: dict, metric: str) -> dict:
    """``{cell: {seed: value}}`` of a metric (finite values of runs without error; a run that
    raised gives only its :data:`~avs_viz.experiments.rows.ON_ERROR` metrics, ``started`` 0)."""
    vals: dict = {}
    for r in study.runs:
        row = rows.get(r.key)
        d = vals.setdefault(r.cell, {})
        if row is None or (row.get("error") and metric not in ON_ERROR):
            continue
        v = row.get(metric)
        if isinstance(v, bool):
            v = float(v)
        if isinstance(v, (int, float)) and math.isfinite(v):
            d[r.seed] = float(v)
    return vals


def interval(values) -> tuple[float | None, float | None, float | None]:
    """``(mean, low, high)``: the mean and its 95% t interval (scipy.stats.t); None where undefined."""
    from scipy import stats

    a = np.asarray(list(values), float)
    if a.size == 0:
        return None, None, None
    m = float(a.mean())
    if a.size < 2:
        return m, None, None
    if np.ptp(a) == 0:
        return m, m, m
    lo, hi = stats.t.interval(0.95, a.size - 1, loc=m, scale=stats.sem(a))
    return m, float(lo), float(hi)


def _cells_by(study: Study, o: Output):
    """Rows of the table: combinations of ``o.against`` values; columns: ``o.by`` values (or one)."""
    axes = study.axes
    xs = list(itertools.product(*(axes[a] for a in o.against)))
    bys = axes[o.by] if o.by else [None]
    return xs, bys


def _collect(study: Study, vals: dict, o: Output, x: tuple, b) -> dict:
    """Seed -> value over the study's cells that match ``x`` on ``o.against`` and ``b`` on ``o.by``;
    other axes must have one value (else the seeds of several cells are pooled, keyed (cell, seed))."""
    want = dict(zip(o.against, x))
    if o.by:
        want[o.by] = b
    out = {}
    for cell, d in vals.items():
        c = dict(cell)
        if all(c.get(k) == v for k, v in want.items()):
            rest = tuple((k, v) for k, v in cell if k not in want)
            for s, v in d.items():
                out[(rest, s)] = v
    return out


def _label(v) -> str:
    return v if isinstance(v, str) else json.dumps(v)
