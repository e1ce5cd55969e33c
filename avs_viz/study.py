"""Studies: grids of runs, on local worker processes or a Dask cluster, resumable, with a report.

A study file (TOML) names its settings as the command line's long flags (without the dashes,
``_`` for ``-``)::

    seeds = 2                      # seeds 0..N-1, or a list [3, 7]
    trace = false                  # true: one CSV of every tick per run, DIR/traces/KEY.csv
    [base]                         # any scenario setting of the command line
    vision = "geometric"
    [grid]                         # every combination of these
    speed = [300, 900]
    [[variant]]                    # optional: named sets of settings, one more axis ("variant")
    name = "conventional"
    mode = "conventional"
    [[output]]                     # one table and one picture each
    metric = "mean_error_px"       # any key of the run's --json (avs_viz.sim.RunResult)
    against = ["speed"]            # one axis: curves; two axes: a heat-map
    by = "variant"                 # one curve (or one heat-map of ratios) per value

Every run's configuration goes through the command line's own parser and
:func:`avs_viz.cli.run_config_from_args`, so every flag is a study setting with the same
meaning and validation; the whole study is checked before its first run.

Each finished run is appended at once to ``DIR/runs.jsonl`` (strict JSON, one line per
run, flushed and fsynced): the run's ``--json`` keys, ``settings`` (the canonical settings:
those that differ from the command line's defaults, and the seed), ``key`` (a hash of
them), ``error`` (``null``, or why the run raised; its metrics are then ``null``),
``version`` and ``commit``. Running the study again skips the keys already there; a torn
last line (a killed process) is dropped and its run redone. The report (``report.md`` and
one PNG per output) is made from the rows alone.

Where the runs go: one worker runs them in this process; more are spawned processes
(``multiprocessing``'s "spawn", as macOS and Windows require: a script calling
:func:`run_study` with ``jobs > 1`` needs the ``if __name__ == "__main__":`` guard); a Dask
scheduler address sends them to a cluster through ``Client.get_executor(pure=False)``, whose
workers need avs-viz installed (the rows' ``version`` and ``commit`` say what each ran). Both
go through one submit/wait loop, and give the same rows but for time, memory and provenance
(:data:`VOLATILE`).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import hashlib
import io
import itertools
import json
import math
import os
import subprocess
import sys
import time
import tomllib
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import AVSError, ConfigError
from .jsonout import dumps, plain

#: Flags of the command line that are not settings of a run (what to do, where to write, the demo's server).
NOT_SETTINGS = frozenset(
    {
        "help",
        "headless",
        "sweep",
        "study",
        "report",
        "scheduler",
        "rerun",
        "trace",
        "json",
        "out",
        "seeds",
        "jobs",
        "host",
        "port",
        "light",
        "compare",
    }
)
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
RUNS_FILE = "runs.jsonl"
STUDY_COPY = "study.toml"
_TOP_KEYS = {"name", "description", "seeds", "trace", "base", "grid", "variant", "output"}
_OUTPUT_KEYS = {"metric", "against", "by", "name", "title", "log"}


# ---------------------------------------------------------------------------- settings <-> the CLI
@functools.cache
def _parser():
    """The command line's parser, raising ConfigError where it would print usage and exit."""
    from .cli import build_parser

    p = build_parser()

    def error(message: str):
        raise ConfigError(message)

    p.error = error
    return p


@functools.cache
def setting_actions() -> dict:
    """Every run setting of the command line: ``{name: argparse action}``, the name being the long
    flag without its dashes and with ``_`` for ``-`` (``--moving-landmark``: ``moving_landmark``)."""
    out = {}
    for a in _parser()._actions:
        long = [o for o in a.option_strings if o.startswith("--")]
        name = long[-1][2:].replace("-", "_") if long else None
        if name and name not in NOT_SETTINGS:
            out[name] = a
    return out


def _plain(v):
    """A parsed value as JSON has it (tuples as lists, paths as text, an infinite number as the
    text the command line reads: ``"inf"``)."""
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v


def to_flags(settings: dict) -> list[str]:
    """Command-line flags for ``settings`` (``{"speed": 300, "moving_landmark": "2@1"}``)."""
    actions = setting_actions()
    argv = []
    for name, value in settings.items():
        a = actions.get(name)
        if a is None:
            raise ConfigError(f"unknown setting {name!r}" + _did_you_mean(name, actions))
        flag = "--" + name.replace("_", "-")
        if a.nargs == 0:  # a switch: present or not
            if not isinstance(value, bool):
                raise ConfigError(f"setting {name!r} is a switch: true or false, got {value!r}")
            if value != a.default:
                argv.append(flag)
            continue
        repeatable = isinstance(a, argparse._AppendAction)  # e.g. occlude: a list of values, or one
        if isinstance(value, list) and not repeatable:
            raise ConfigError(f"setting {name!r} takes one value, got the list {value!r}")
        values = value if isinstance(value, list) else [value]
        for v in values:
            if isinstance(v, (dict, list)) or v is None:
                raise ConfigError(f"setting {name!r}: {v!r} is not a value")
            argv.append(f"{flag}={str(v).lower() if isinstance(v, bool) else v}")  # "=": a value may start with "-"
    return argv


def _did_you_mean(name: str, names) -> str:
    import difflib

    close = difflib.get_close_matches(name, list(names), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def parse_settings(settings: dict):
    """``settings`` through the command line's parser: ``(namespace, RunConfig)``; raises ConfigError."""
    from .cli import run_config_from_args

    args = _parser().parse_args(to_flags(settings))
    return args, run_config_from_args(args)


def canonical(args) -> dict:
    """The settings of parsed arguments that differ from the command line's defaults, and the seed."""
    out = {}
    for name, a in setting_actions().items():
        v = getattr(args, a.dest)
        if name == "seed" or v != a.default:
            out[name] = _plain(v)
    return dict(sorted(out.items()))


def settings_from_args(args) -> dict:
    """The run settings a parsed command line sets (for ``--sweep``: its scenario flags as the base)."""
    return canonical(args)


def run_key(settings: dict) -> str:
    """A short stable hash of canonical settings (seed included). A setting that names a file
    (a path: with a slash or a suffix, e.g. ``scene = "lab/rig.toml"``) adds the file's content,
    so an edited file is a new run."""
    material = dict(settings)
    for k, v in settings.items():
        if isinstance(v, str) and ("/" in v or "\\" in v or Path(v).suffix):
            try:
                material[f"{k}#sha256"] = hashlib.sha256(Path(v).expanduser().read_bytes()).hexdigest()
            except OSError:
                pass
    text = json.dumps(material, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def config_from_settings(settings: dict):
    """The RunConfig of canonical (or any) settings, built by the command line."""
    return parse_settings(settings)[1]


# ---------------------------------------------------------------------------- the study
@dataclass(frozen=True)
class Output:
    """One table and one picture: ``metric`` against one axis (curves) or two (a heat-map), per ``by`` value."""

    metric: str
    against: tuple[str, ...]
    by: str | None = None
    name: str = ""
    title: str = ""
    log: bool = False

    @property
    def stem(self) -> str:
        return self.name or "-".join([self.metric, "vs", *self.against] + (["by", self.by] if self.by else []))


@dataclass(frozen=True)
class Run:
    """One run of a study: its place on the axes and its canonical settings."""

    key: str
    cell: tuple  # ((axis, value), ...) in axis order
    settings: dict  # canonical, seed included

    @property
    def seed(self) -> int:
        return self.settings["seed"]


@dataclass
class Study:
    """A parsed, validated study: axes (grid settings, then ``variant``), seeds, outputs."""

    name: str
    base: dict
    grid: dict  # axis -> list of values
    variants: dict  # name -> settings
    seeds: tuple[int, ...]
    outputs: tuple[Output, ...]
    trace: bool = False
    source: str = ""
    runs: list[Run] = field(default_factory=list)

    @property
    def axes(self) -> dict:
        """``{axis: values}``: the grid's settings, then ``variant`` when the study names variants."""
        ax = {k: [_freeze(v) for v in vals] for k, vals in self.grid.items()}
        if self.variants:
            ax["variant"] = list(self.variants)
        return ax

    def unique_runs(self) -> list[Run]:
        """The runs with distinct keys, in study order (two variants of equal settings share a run)."""
        seen, out = set(), []
        for r in self.runs:
            if r.key not in seen:
                seen.add(r.key)
                out.append(r)
        return out


def _freeze(v):
    """An axis value as a key (lists, e.g. of occlusions, as tuples)."""
    return tuple(_freeze(x) for x in v) if isinstance(v, list) else v


def _line_of(text: str, name: str, table: tuple[str, int] | None = None) -> str:
    """``"line N: "`` of the first ``name = ...`` (or ``[name]`` table), after the ``table[1]``-th
    ``[[table[0]]]`` header when given; empty when not found."""
    lines = text.splitlines()
    start = 0
    if table is not None:
        seen = -1
        for i, line in enumerate(lines):
            if line.split("#", 1)[0].strip() == f"[[{table[0]}]]":
                seen += 1
                if seen == table[1]:
                    start = i
                    break
    for i in range(start, len(lines)):
        s = lines[i].split("#", 1)[0].strip()
        if s.startswith((f"{name} ", f"{name}=")) or s in (f"[{name}]", f"[[{name}]]"):
            return f"line {i + 1}: "
    return f"line {start + 1}: " if table is not None else ""


def load_study(path: str | os.PathLike) -> Study:
    """Read and check a study file; raises ConfigError (with the line where known) on any fault."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"cannot read the study file {path}: {e.strerror or e}") from None
    return parse_study(text, name=path.stem, where=str(path))


def parse_study(text: str, name: str = "study", where: str = "study") -> Study:
    """Parse and validate a study (TOML text); every run's settings go through the CLI before any runs."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{where}: TOML syntax: {e}") from None

    def bad(msg: str, key: str | None = None, table: tuple[str, int] | None = None):
        raise ConfigError(f"{where}: {_line_of(text, key, table) if key else ''}{msg}")

    unknown = set(doc) - _TOP_KEYS
    if unknown:
        k = min(unknown)
        bad(
            f"unknown entry {k!r}; a study has {', '.join(sorted(_TOP_KEYS))} "
            "(settings go under [base], [grid] or [[variant]])",
            k,
        )
    seeds = doc.get("seeds", 1)
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        if not 1 <= seeds <= 10_000:
            bad(f"seeds must be from 1 to 10000, got {seeds}", "seeds")
        seeds = tuple(range(seeds))
    elif isinstance(seeds, list) and seeds and all(type(s) is int and s >= 0 for s in seeds):
        if len(set(seeds)) != len(seeds):
            bad(f"seeds repeat: {seeds}", "seeds")
        seeds = tuple(seeds)
    else:
        bad(f"seeds must be a count N (seeds 0..N-1) or a list of whole numbers >= 0, got {seeds!r}", "seeds")
    trace = doc.get("trace", False)
    if not isinstance(trace, bool):
        bad(f"trace must be true or false, got {trace!r}", "trace")
    base = doc.get("base", {})
    grid = doc.get("grid", {})
    if not isinstance(base, dict):
        bad("base must be a table of settings: [base]", "base")
    if not isinstance(grid, dict):
        bad("grid must be a table of settings: [grid]", "grid")
    actions = setting_actions()
    for section, table in (("base", base), ("grid", grid)):
        for k in table:
            if k in ("seed", "seeds"):
                bad(f"[{section}] {k}: the seeds are the study's own entry (seeds = N or a list, at the top)", k)
            if k not in actions:
                bad(f"[{section}] unknown setting {k!r}{_did_you_mean(k, actions)}", k)
    for k, vals in grid.items():
        if not isinstance(vals, list) or not vals:
            bad(f"[grid] {k} must be a non-empty list of values, got {vals!r}", k)
        if len({json.dumps(v, sort_keys=True) for v in vals}) != len(vals):
            bad(f"[grid] {k} repeats a value: {vals!r}", k)
        if k in base:
            bad(f"{k!r} is set in both [base] and [grid]", k)
    variants = {}
    vlist = doc.get("variant", [])
    if not isinstance(vlist, list):
        bad("variants are [[variant]] tables, each with a name", "variant")
    for iv, v in enumerate(vlist):
        if not isinstance(v, dict):
            bad("variants are [[variant]] tables, each with a name", "variant")
        v = dict(v)
        vname = v.pop("name", None)
        if not isinstance(vname, str) or not vname:
            bad('every [[variant]] needs a name = "..."', "name", ("variant", iv))
        if vname in variants:
            bad(f"two variants are named {vname!r}", "variant", ("variant", iv))
        for k in v:
            if k in ("seed", "seeds"):
                bad(f"variant {vname!r}: the seeds are the study's own entry", k, ("variant", iv))
            if k not in actions:
                bad(f"variant {vname!r}: unknown setting {k!r}{_did_you_mean(k, actions)}", k, ("variant", iv))
            if k in grid:
                bad(f"variant {vname!r} sets {k!r}, which is an axis of [grid]", k, ("variant", iv))
        variants[vname] = v
    if "variant" in grid:
        bad("'variant' is the axis of the [[variant]] tables, not a setting", "variant")

    study = Study(
        name=str(doc.get("name", name)),
        base=base,
        grid=grid,
        variants=variants,
        seeds=seeds,
        outputs=(),
        trace=trace,
        source=text,
    )
    axes = study.axes
    outputs = []
    olist = doc.get("output", [])
    if not isinstance(olist, list):
        bad("outputs are [[output]] tables", "output")
    from .sim import RunResult

    metrics = [f.name for f in dataclasses.fields(RunResult)]
    for i_out, o in enumerate(olist):
        at = ("output", i_out)
        if not isinstance(o, dict):
            bad("outputs are [[output]] tables", "output")
        extra = set(o) - _OUTPUT_KEYS
        if extra:
            k = min(extra)
            bad(f"[[output]] unknown entry {k!r}; an output has {', '.join(sorted(_OUTPUT_KEYS))}", k, at)
        metric = o.get("metric")
        if metric not in metrics:
            bad(
                f"[[output]] unknown metric {metric!r}{_did_you_mean(str(metric), metrics)}; "
                f"the metrics are the run's --json keys: {', '.join(metrics)}",
                "metric",
                at,
            )
        against = o.get("against", [])
        against = [against] if isinstance(against, str) else against
        if not isinstance(against, list) or not 1 <= len(against) <= 2 or len(set(against)) != len(against):
            bad(f"[[output]] against must name one or two axes, got {o.get('against')!r}", "against", at)
        by = o.get("by")
        for a in against + ([by] if by is not None else []):
            if a not in axes:
                names = ", ".join(axes) or "(none: add a [grid] or [[variant]])"
                bad(
                    f"[[output]] {a!r} is not an axis of the study; the axes are {names}",
                    "against" if a in against else "by",
                    at,
                )
        if by is not None and by in against:
            bad(f"[[output]] by = {by!r} is also in against", "by", at)
        if len(against) == 2 and by is not None and len(axes[by]) < 2:
            bad(f"[[output]] a heat-map by {by!r} shows ratios to its first value, which needs two values", "by", at)
        for k in ("name", "title"):
            if not isinstance(o.get(k, ""), str):
                bad(f"[[output]] {k} must be text", k, at)
        if not isinstance(o.get("log", False), bool):
            bad("[[output]] log must be true or false", "log", at)
        outputs.append(Output(metric, tuple(against), by, o.get("name", ""), o.get("title", ""), o.get("log", False)))
    study.outputs = tuple(outputs)
    study.runs = _expand(study, bad)
    return study


def _expand(study: Study, bad) -> list[Run]:
    """Every run of the study, each cell's settings checked by the command line once."""
    grid_axes = list(study.grid)
    variants = list(study.variants.items()) or [(None, {})]
    runs = []
    for combo in itertools.product(*(study.grid[a] for a in grid_axes)):
        for vname, vset in variants:
            settings = dict(study.base, **vset, **dict(zip(grid_axes, combo)))
            cell = tuple((a, _freeze(v)) for a, v in zip(grid_axes, combo))
            cell += (("variant", vname),) if vname is not None else ()
            try:
                args, _ = parse_settings(dict(settings, seed=study.seeds[0]))
            except ConfigError as e:
                where = ", ".join(f"{a} = {json.dumps(v)}" for a, v in cell)
                bad(
                    f"{'in the cell ' + where + ': ' if where else ''}{e}",
                    next((k for k in settings if k in str(e)), None),
                )
            for s in study.seeds:
                args.seed = s
                c = canonical(args)
                runs.append(Run(run_key(c), cell, c))
    if study.seeds and max(study.seeds) >= 2**63:
        bad("seeds must be below 2**63", "seeds")
    return runs


# ---------------------------------------------------------------------------- one run (in a worker)
def _worker_start() -> None:
    """A local worker leaves Ctrl-C to the study, which stops it."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def git_commit(path: Path) -> str | None:
    """The commit checked out at ``path`` (a directory in a git checkout) whose files it tracks,
    with ``-dirty-<8 hex>`` appended when tracked files under ``path`` differ from it (``git
    describe --dirty``'s mark, and a digest of the difference, so that two different edits are two
    code versions): rows made by code that no commit holds say so. None outside a checkout, for a
    directory the checkout does not track (a copy installed into an ignored folder), or without git.
    Git is asked not to take its index lock (``--no-optional-locks``), so that a study starting
    does not make the user's own ``git commit`` fail."""

    def git(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            ["git", "--no-optional-locks", *args], cwd=path, capture_output=True, timeout=10, check=False
        )

    try:
        head = git("rev-parse", "HEAD")
        if head.returncode != 0 or not head.stdout.strip() or not git("ls-files", "--", ".").stdout.strip():
            return None
        commit = head.stdout.decode().strip()
        status = git("status", "--porcelain", "--untracked-files=no", "--", ".")
        if status.returncode == 0 and not status.stdout.strip():
            return commit
        diff = git("diff", "HEAD", "--binary", "--", ".")
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{commit}-dirty-{hashlib.sha256(diff.stdout).hexdigest()[:8]}"


def _commit_label(commit: str | None) -> str:
    """A row's ``commit`` for a report: its first 10 digits, and whether the package had changes."""
    if not commit:
        return "no commit"
    if "-dirty" not in commit:
        return commit[:10]
    return f"{commit[:10]} with uncommitted changes to the package ({commit.rpartition('-')[2]})"


@functools.cache
def provenance() -> tuple[str, str | None]:
    """``(package version, git commit)`` of the code this process runs: the commit of the package's
    checkout, marked ``-dirty-<digest>`` when the package's files differ from it
    (:func:`git_commit`); None outside a checkout."""
    from . import __version__

    return __version__, git_commit(Path(__file__).resolve().parent)


TRACE_VECTORS = ("x_true", "x_meas", "x_prime", "x_prime_true", "u", "theta")


def trace_header(sim) -> list[str]:
    """Columns of a trace: the fields of :class:`avs_viz.sim.TickRecord`, vectors one column per element."""
    from .sim import TickRecord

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


def run_row(settings: dict, trace: bool = False, camera_thread: bool | None = None) -> tuple[dict, str | None]:
    """Run one study row in this process: ``(row, trace CSV text or None)``. A run that raises
    is a row with its ``error`` and null metrics, not an exception."""
    from .sim import RunResult, Simulation

    version, commit = provenance()
    text = None
    try:
        run = config_from_settings(settings)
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
        row = {f.name: None for f in dataclasses.fields(RunResult)}
        row["failed"] = True
        row["error"] = f"{type(e).__name__}: {e}".strip()
    row = plain(row)
    return dict(key=run_key(settings), settings=settings, **row, version=version, commit=commit), text


# ---------------------------------------------------------------------------- the rows on disk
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


# ---------------------------------------------------------------------------- where runs go
class _InlineExecutor:
    """Runs each submitted call at once, in this process (one worker: no process to start)."""

    def submit(self, fn, *args):
        f = Future()
        try:
            f.set_result(fn(*args))
        except Exception as e:  # the caller reads it from the future, as from a pool
            f.set_exception(e)
        return f

    def shutdown(self, wait=True, cancel_futures=False):
        pass


def need_distributed():
    """Import ``distributed`` or raise the ConfigError that says how to install it."""
    try:
        import distributed
    except ImportError:
        raise ConfigError('--scheduler needs Dask\'s distributed: pip install -e ".[cluster]"') from None
    return distributed


class _DaskExecutor:
    """A Dask cluster's concurrent.futures executor, with the client it needs."""

    def __init__(self, address):
        distributed = need_distributed()
        try:
            self.client = distributed.Client(address, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            raise AVSError(f"cannot reach the Dask scheduler at {address}: {e}") from None
        self.ex = self.client.get_executor(pure=False)
        self.workers = max(sum(self.client.nthreads().values()), 1)

    def submit(self, fn, *args):
        return self.ex.submit(fn, *args)

    def shutdown(self, wait=True, cancel_futures=False):
        try:
            self.ex.shutdown(wait=wait and not cancel_futures)
        finally:
            self.client.close()


def usable_cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _executor(jobs: int | None, scheduler):
    """``(executor, workers, in_process)`` for local processes (spawned) or a Dask scheduler."""
    if scheduler is not None:
        ex = _DaskExecutor(scheduler)
        return ex, ex.workers, False
    workers = jobs or usable_cores()
    if workers == 1:
        return _InlineExecutor(), 1, True
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_start
    )
    return pool, workers, False


def _completed(ex, todo: list, window: int, trace: bool, camera_thread):
    """Submit the runs (at most ``window`` in flight) and yield ``(run, future)`` as each completes."""
    pending = {}
    queue = iter(todo)
    while True:
        while len(pending) < window:
            run = next(queue, None)
            if run is None:
                break
            pending[ex.submit(run_row, run.settings, trace, camera_thread)] = run
        if not pending:
            return
        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        for f in done:
            yield pending.pop(f), f


def _stop(ex) -> None:
    """Stop an executor at once: local worker processes are terminated, queued runs cancelled."""
    for proc in list((getattr(ex, "_processes", None) or {}).values()):
        proc.terminate()
    ex.shutdown(wait=False, cancel_futures=True)


@dataclass
class StudyResult:
    """What a study invocation did: rows of the study (``{key: row}``), runs computed now, timing."""

    study: Study
    rows: dict
    computed: int
    skipped: int
    failed: int
    workers: int
    wall_s: float
    not_run: list = field(default_factory=list)  # (key, reason): the executor lost them; redone next time


def run_study(
    study: Study,
    out: str | os.PathLike,
    jobs: int | None = None,
    scheduler=None,
    progress: bool = False,
    report: bool = True,
) -> StudyResult:
    """Run the study's missing rows into ``out`` (resumable), then write the report.

    Args:
        jobs: local worker processes (default: the usable cores; 1 runs in this process).
        scheduler: a Dask scheduler address (``tcp://HOST:PORT``) instead of local processes.
        progress: show a progress bar (runs done, failures, ETA) on stderr.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / STUDY_COPY).write_text(study.source)
    writer = RowWriter(out)  # locks before reading: one study at a time in a folder
    try:
        rows = read_rows(out, repair=True)
        todo = [r for r in study.unique_runs() if r.key not in rows]
        skipped = len(study.unique_runs()) - len(todo)
        t0 = time.perf_counter()
        computed = failed = 0
        not_run = []
        workers = 1
        if todo:
            ex, workers, inline = _executor(jobs, scheduler)
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(
                    total=skipped + len(todo),
                    initial=skipped,
                    desc=study.name,
                    unit="run",
                    file=sys.stderr,
                    dynamic_ncols=True,
                    smoothing=0.05,
                )
            cam = None if inline else False  # every core runs a simulation already
            finished = False
            try:
                # in flight: one in this process; two per local worker; on a cluster enough for workers that join later
                window = 1 if inline else 2 * workers if scheduler is None else max(2 * workers, 64)
                for run, f in _completed(ex, todo, window, study.trace, cam):
                    try:
                        row, text = f.result()
                    except Exception as e:  # the worker failed, not the run: not recorded, redone next time
                        not_run.append((run.key, f"{type(e).__name__}: {e}"))
                        if type(e).__name__ == "BrokenProcessPool":
                            raise AVSError(
                                f"a worker process died ({e}); {len(rows)} rows are kept in "
                                f"{writer.path}, run the study again to finish it"
                            ) from None
                        continue
                    row["key"] = run.key  # the study's (a worker elsewhere may not see the files a setting names)
                    if text is not None:
                        (out / "traces").mkdir(exist_ok=True)
                        (out / "traces" / f"{row['key']}.csv").write_text(text)
                    writer.write(row)
                    rows[row["key"]] = row
                    computed += 1
                    failed += bool(row["error"])
                    if bar is not None:
                        bar.set_postfix(failed=failed, refresh=False)
                        bar.update()
                finished = True
            finally:
                if bar is not None:
                    bar.close()
                if finished:
                    ex.shutdown(wait=True)
                else:  # Ctrl-C or an error: stop now; the rows so far are on disk, the runs in flight redone next time
                    _stop(ex)
        wall = time.perf_counter() - t0
    finally:
        writer.close()
    res = StudyResult(
        study,
        {r.key: rows[r.key] for r in study.unique_runs() if r.key in rows},
        computed,
        skipped,
        failed,
        workers,
        wall,
        not_run,
    )
    if report:
        write_report(study, out, rows)
    return res


# ---------------------------------------------------------------------------- re-running a row
def rerun(out: str | os.PathLike, key: str, trace: str | os.PathLike | None = None):
    """Run the row ``key`` (or a unique prefix of it) of ``DIR/runs.jsonl`` again in this process; its RunResult."""
    from .sim import Simulation

    rows = read_rows(out)
    if not rows:
        raise ConfigError(f"no rows in {Path(out) / RUNS_FILE}")
    match = [k for k in rows if k.startswith(key)] if key else []
    if len(match) != 1:
        which = "no" if not match else "more than one"
        raise ConfigError(f"{which} row of {Path(out) / RUNS_FILE} has the key {key!r}")
    run = config_from_settings(rows[match[0]]["settings"])
    sim = Simulation(run)
    if trace is not None:
        record_trace(sim, trace)
    return sim.run()


# ---------------------------------------------------------------------------- the report
def _values(study: Study, rows: dict, metric: str) -> dict:
    """``{cell: {seed: value}}`` of a metric (finite values of runs without error)."""
    vals: dict = {}
    for r in study.runs:
        row = rows.get(r.key)
        d = vals.setdefault(r.cell, {})
        if row is None or row.get("error"):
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
    prov = sorted({(r.get("version"), r.get("commit")) for r in have}, key=str)
    if len(prov) > 1:
        count = {p: sum(1 for r in have if (r.get("version"), r.get("commit")) == p) for p in prov}
        lines += [
            "",
            "**These rows mix code versions:** "
            + "; ".join(f"{v} at {_commit_label(c)} ({count[(v, c)]} runs)" for v, c in prov)
            + ".",
        ]
    elif prov:
        v, c = prov[0]
        lines += ["", f"Code: avs-viz {v}" + (f" at commit {_commit_label(c)}." if c else " (not a git checkout).")]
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


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def plot_output(study: Study, rows: dict, o: Output, path: Path) -> None:
    """The metric against one axis (a curve per ``by`` value, mean and 95% interval, seeds as dots),
    or over two axes as a heat-map (of the ratio of each ``by`` value to the first, else of the mean)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm

    vals = _values(study, rows, o.metric)
    xs, bys = _cells_by(study, o)
    axes = study.axes
    title = o.title or study.name
    if len(o.against) == 1:
        xv = [x[0] for x in xs]
        pos = xv if _numeric(xv) else list(range(len(xv)))
        fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
        for b in bys:
            got = [_collect(study, vals, o, x, b) for x in xs]
            st = [interval(g.values()) for g in got]
            k = [i for i, s in enumerate(st) if s[0] is not None]
            label = _label(b) if o.by else o.metric
            (line,) = ax.plot([pos[i] for i in k], [st[i][0] for i in k], "-o", label=label)
            ci = [i for i in k if st[i][1] is not None]
            ax.fill_between(
                [pos[i] for i in ci],
                [st[i][1] for i in ci],
                [st[i][2] for i in ci],
                color=line.get_color(),
                alpha=0.2,
                lw=0,
            )
            for i in k:
                ax.plot([pos[i]] * len(got[i]), list(got[i].values()), ".", color=line.get_color(), alpha=0.4, ms=4)
        if not _numeric(xv):
            ax.set_xticks(pos, [_label(v) for v in xv])
        ax.set_xlabel(o.against[0])
        ax.set_ylabel(o.metric)
        if o.log:
            ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        if o.by:
            ax.legend(fontsize=8, title=o.by)
        ax.set_title(f"{title}: mean and 95% interval over seeds (dots: seeds)", fontsize=9)
    else:
        a0, a1 = o.against
        v0, v1 = axes[a0], axes[a1]
        maps = []
        for b in bys[1:] if o.by else [None]:
            m = np.full((len(v0), len(v1)), np.nan)
            for i, x0 in enumerate(v0):
                for j, x1 in enumerate(v1):
                    num = interval(_collect(study, vals, o, (x0, x1), b).values())[0]
                    if o.by:
                        den = interval(_collect(study, vals, o, (x0, x1), bys[0]).values())[0]
                        num = None if num is None or not den else num / den
                    m[i, j] = np.nan if num is None else num
            maps.append((b, m))
        fig, axs = plt.subplots(1, len(maps), figsize=(1.2 + 4.6 * len(maps), 4.2), dpi=110, squeeze=False)
        for ax, (b, m) in zip(axs[0], maps):
            finite = m[np.isfinite(m)]
            norm = None
            if o.by and finite.size and finite.min() < 1 < finite.max():
                norm = TwoSlopeNorm(vcenter=1.0, vmin=float(finite.min()), vmax=float(finite.max()))
            im = ax.imshow(m, origin="lower", aspect="auto", cmap="RdBu_r" if o.by else "viridis", norm=norm)
            for i in range(m.shape[0]):
                for j in range(m.shape[1]):
                    ax.text(
                        j,
                        i,
                        "–" if not np.isfinite(m[i, j]) else f"{m[i, j]:.3g}",
                        ha="center",
                        va="center",
                        fontsize=7,
                    )
            ax.set_xticks(range(len(v1)), [_label(v) for v in v1])
            ax.set_yticks(range(len(v0)), [_label(v) for v in v0])
            ax.set_xlabel(a1)
            ax.set_ylabel(a0)
            ax.set_title(f"{o.metric}: {_label(b)} / {_label(bys[0])}" if o.by else f"mean {o.metric}", fontsize=9)
            fig.colorbar(im, ax=ax, shrink=0.85)
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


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


# ---------------------------------------------------------------------------- the command line
def cli_main(args) -> int:
    """The command line's study branch: ``--study FILE --out DIR [--jobs N] [--scheduler ADDRESS]``,
    ``--report`` (re-render from the rows), ``--rerun KEY`` (one row alone, with ``--trace``).
    Bad input raises ConfigError (the command line exits 2)."""
    from .cli import format_summary

    if args.headless or args.sweep:
        raise ConfigError("--study, --report and --rerun do not go with --headless or --sweep")
    if args.out is None:
        raise ConfigError("--study, --report and --rerun need --out DIR")
    given = [k for k, v in canonical(args).items() if not (k == "seed" and v == setting_actions()["seed"].default)]
    if given and args.rerun is None:
        raise ConfigError(
            f"scenario flags ({', '.join('--' + k.replace('_', '-') for k in given)}) do not go with "
            "--study or --report: put them in the study's [base]"
        )
    if args.rerun is not None:
        if args.study is not None or args.report or given:
            raise ConfigError(
                "--rerun KEY runs a row with its own settings: without --study, --report or scenario flags"
            )
        if args.trace is not None and not args.trace.resolve().parent.exists():
            raise ConfigError(f"folder of --trace does not exist: {args.trace.parent}")
        result = rerun(args.out, args.rerun, trace=args.trace)
        print(format_summary(result))
        if args.json is not None:
            args.json.write_text(dumps(result.to_json()) + "\n")
        return 0
    if args.trace is not None:
        raise ConfigError("--trace FILE.csv is for --headless and --rerun; a study writes its traces with trace = true")
    study = load_study(args.study) if args.study is not None else None
    if args.report:
        print(report_from_dir(args.out, study))
        return 0
    if args.jobs < 0:
        raise ConfigError(f"--jobs must be >= 0, got {args.jobs}")
    if args.scheduler is not None:
        need_distributed()
    res = run_study(study, args.out, jobs=args.jobs or None, scheduler=args.scheduler, progress=True)
    where = f"on the cluster at {args.scheduler}" if args.scheduler else f"on {res.workers} local worker(s)"
    print(
        f"{study.name}: {res.computed} runs computed {where} in {res.wall_s:.1f} s, {res.skipped} already in "
        f"{Path(args.out) / RUNS_FILE}; {res.failed} raised. Report: {Path(args.out) / 'report.md'}"
    )
    if res.not_run:
        print(
            f"app.py: {len(res.not_run)} runs were lost by their workers (e.g. {res.not_run[0][1]}); "
            "run the study again to finish them",
            file=sys.stderr,
        )
        return 1
    return 0
