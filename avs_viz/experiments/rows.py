"""The row store: ``DIR/runs.jsonl``, one finished run per line, appended and fsynced.

Each row: the run's ``--json`` keys (``config`` among them: every resolved setting under its
path), ``settings`` (canonical: :func:`avs_viz.config.canonical`), ``key`` (their hash,
:func:`~avs_viz.experiments.studyfile.run_key`), ``error`` (``null``, or why the run raised;
its metrics are then ``null``), ``version`` and ``commit``. A torn last line (a killed
process) is dropped and its run redone.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
import sys
from pathlib import Path

from ..config import resolve
from ..errors import AVSError
from ..jsonout import plain
from ..sim import RunResult, Simulation
from .provenance import provenance
from .studyfile import run_key
from .trace import record_trace

RUNS_FILE = "runs.jsonl"
#: the metrics a row that raised has beside its ``error`` (every other metric is null): it did
#: not start (``RunResult.started``), so a study's ``started`` counts refusals as 0
ON_ERROR = {"started": False}
#: Row fields that differ between two runs of the same settings (time, memory, provenance).
VOLATILE = frozenset(
    {
        "wall_s",
        "realtime_factor",
        "tick_ms_mean",
        "tick_ms_first_min",
        "tick_ms_last_min",
        "rss_mb_start",
        "rss_mb_end",
        "version",
        "commit",
    }
)


def _worker_start() -> None:
    """A local worker leaves Ctrl-C to the study, which stops it."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_row(settings: dict, trace: bool = False, camera_thread: bool | None = None) -> tuple[dict, str | None]:
    """Run one study row in this process: ``(row, trace CSV text or None)``. A run that raises
    is a row with its ``error`` and null metrics, not an exception."""
    version, commit = provenance()
    text = None
    try:
        run = resolve(settings)
        sim = Simulation(run, camera_thread=camera_thread)
        buf = None
        if trace:
            buf = io.StringIO()
            record_trace(sim, buf)
        r = sim.run()
        text = buf.getvalue() if buf is not None else None
        row = r.to_json()
        row["failed"] = bool(r.lost or not math.isfinite(r.mean_error_px))
        row["error"] = None
    except Exception as e:  # a failed run is a result of the study, not a crash of it
        row = {f.name: None for f in dataclasses.fields(RunResult)} | ON_ERROR
        row["failed"] = True
        row["error"] = f"{type(e).__name__}: {e}".strip()
    row = plain(row)
    return dict(key=run_key(settings), settings=settings, **row, version=version, commit=commit), text


def read_rows(out: str | os.PathLike, repair: bool = False) -> dict[str, dict]:
    """``{key: row}`` of ``DIR/runs.jsonl`` (later rows win). A torn last line is dropped
    (and, with ``repair``, cut off the file so the next row starts on a line of its own)."""
    path = Path(out) / RUNS_FILE
    if not path.exists():
        return {}
    data = path.read_bytes()
    rows, good_end, pos = {}, 0, 0
    bad_lines = 0
    while pos < len(data):
        nl = data.find(b"\n", pos)
        end = len(data) if nl < 0 else nl + 1
        line = data[pos:end]
        try:
            if nl < 0:
                raise ValueError("no end of line")
            row = json.loads(line, parse_constant=_no_constant)
            rows[row["key"]] = row
            good_end = end
        except (ValueError, KeyError, TypeError):
            if end < len(data):
                bad_lines += 1  # a broken line in the middle: skipped, its run redone
                good_end = end
        pos = end
    if repair and good_end < len(data):
        with open(path, "r+b") as f:
            f.truncate(good_end)
    if bad_lines:
        print(f"app.py: {path}: skipped {bad_lines} unreadable line(s); their runs are redone", file=sys.stderr)
    return rows


def _no_constant(name):
    raise ValueError(f"{name} is not JSON")


class RowWriter:
    """Appends rows to ``DIR/runs.jsonl``, each flushed and fsynced; holds a lock on the file."""

    def __init__(self, out: Path):
        self.path = Path(out) / RUNS_FILE
        self.f = open(self.path, "ab")  # open for the whole study, closed by close()
        try:
            import fcntl

            fcntl.flock(self.f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:
            pass
        except OSError:
            self.f.close()
            raise AVSError(f"another study is writing {self.path}") from None

    def write(self, row: dict) -> None:
        self.f.write(json.dumps(row, allow_nan=False, separators=(", ", ": ")).encode() + b"\n")
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self) -> None:
        self.f.close()
