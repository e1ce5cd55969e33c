"""Per-tick traces: every :class:`~avs_viz.sim.TickRecord` of a run as CSV, written as it runs."""

from __future__ import annotations

import csv
import dataclasses
import math

import numpy as np

from ..errors import ConfigError
from ..sim import TickRecord

TRACE_VECTORS = ("x_true", "x_meas", "x_prime", "x_prime_true", "u", "theta")


def trace_header(sim) -> list[str]:
    """Columns of a trace: the fields of :class:`avs_viz.sim.TickRecord`, vectors one column per element."""
    n = sim.world.n_joints
    cols = []
    for f in dataclasses.fields(TickRecord):
        if f.name in TRACE_VECTORS:
            k = n if f.name in ("u", "theta") else 4
            cols += [f"{f.name}_{i}" for i in range(k)]
        else:
            cols.append(f.name)
    return cols


def trace_row(rec, n: int) -> list:
    row = []
    for f in dataclasses.fields(rec):
        v = getattr(rec, f.name)
        if f.name in TRACE_VECTORS:
            k = n if f.name in ("u", "theta") else 4
            row += [""] * k if v is None else [repr(float(x)) for x in np.asarray(v, float).ravel()]
        elif isinstance(v, float):
            row.append(repr(v) if math.isfinite(v) else "")
        elif isinstance(v, (bool, np.bool_)):
            row.append(int(v))
        else:
            row.append(v)
    return row


def record_trace(sim, dest) -> None:
    """Stream every tick of ``sim`` (a :class:`~avs_viz.sim.Simulation`) to a CSV as it runs.

    ``dest`` is a path or a text stream; a path is closed when ``sim.run()`` returns. Columns:
    :func:`trace_header` (times [s], errors [px], joints [rad], commands [rad/s]; empty = not
    applicable)."""
    own = not hasattr(dest, "write")
    try:
        f = open(dest, "w", newline="") if own else dest  # closed when the run ends
    except OSError as e:
        raise ConfigError(f"cannot write the trace {dest}: {e.strerror or e}") from None
    w = csv.writer(f)
    w.writerow(trace_header(sim))
    n = sim.world.n_joints
    tick, run = sim.tick, sim.run

    def traced_tick():
        rec = tick()
        w.writerow(trace_row(rec, n))
        return rec

    def traced_run(*a, **kw):
        try:
            return run(*a, **kw)
        finally:
            if own:
                f.close()

    sim.tick, sim.run = traced_tick, traced_run
