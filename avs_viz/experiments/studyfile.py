"""The study file: a grid of runs in TOML, parsed and checked before any run.

A study file names its settings by path (``controller.null_gain``), alias (the command
line's flag: ``speed``, ``servo_lag`` in ms) or unique field name (``avs_viz.config``)::

    seeds = 2                      # seeds 0..N-1, or a list [3, 7]
    trace = false                  # true: one CSV of every tick per run, DIR/traces/KEY.csv
    [base]                         # any setting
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

Every cell's settings are resolved by the schema (:func:`avs_viz.config.resolve`) before the
first run; a run's row is keyed by the hash of its canonical settings
(:func:`avs_viz.config.canonical`, :func:`run_key`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..config import SCENE, canonical, entry, resolve
from ..errors import ConfigError
from ..sim import RunResult

STUDY_COPY = "study.toml"
_TOP_KEYS = {"name", "description", "seeds", "trace", "base", "grid", "variant", "output"}
_OUTPUT_KEYS = {"metric", "against", "by", "name", "title", "log"}
#: entries of a [[variant]] that are not settings
_VARIANT_KEYS = {"name", "label"}


def _close(name: str, names) -> str:
    import difflib

    close = difflib.get_close_matches(name, list(names), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _known(name: str) -> str | None:
    """``None`` when ``name`` is a setting, else why not."""
    if name == SCENE:
        return None
    try:
        entry(name)
    except ConfigError as e:
        return str(e).replace("; python app.py --settings lists them", "")
    return None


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
    labels: dict = field(default_factory=dict)  # variant -> its label (its name unless the file gives one)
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
    for section, table in (("base", base), ("grid", grid)):
        for k in table:
            if k in ("seed", "seeds"):
                bad(f"[{section}] {k}: the seeds are the study's own entry (seeds = N or a list, at the top)", k)
            why = _known(k)
            if why:
                bad(f"[{section}] {why}", k)
    for k, vals in grid.items():
        if not isinstance(vals, list) or not vals:
            bad(f"[grid] {k} must be a non-empty list of values, got {vals!r}", k)
        if len({json.dumps(v, sort_keys=True) for v in vals}) != len(vals):
            bad(f"[grid] {k} repeats a value: {vals!r}", k)
        if k in base:
            bad(f"{k!r} is set in both [base] and [grid]", k)
    variants = {}
    labels = {}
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
        label = v.pop("label", vname)
        if not isinstance(label, str):
            bad(f"variant {vname!r}: label must be text", "label", ("variant", iv))
        labels[vname] = label
        for k in v:
            if k in ("seed", "seeds"):
                bad(f"variant {vname!r}: the seeds are the study's own entry", k, ("variant", iv))
            why = _known(k)
            if why:
                bad(f"variant {vname!r}: {why}", k, ("variant", iv))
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
        labels=labels,
    )
    axes = study.axes
    outputs = []
    olist = doc.get("output", [])
    if not isinstance(olist, list):
        bad("outputs are [[output]] tables", "output")
    metrics = [f.name for f in dataclasses.fields(RunResult) if f.name != "config"]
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
                f"[[output]] unknown metric {metric!r}{_close(str(metric), metrics)}; "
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
    """Every run of the study, each cell's settings resolved by the schema once."""
    grid_axes = list(study.grid)
    variants = list(study.variants.items()) or [(None, {})]
    runs = []
    for combo in itertools.product(*(study.grid[a] for a in grid_axes)):
        for vname, vset in variants:
            settings = dict(study.base, **vset, **dict(zip(grid_axes, combo)))
            cell = tuple((a, _freeze(v)) for a, v in zip(grid_axes, combo))
            cell += (("variant", vname),) if vname is not None else ()
            try:
                resolve(dict(settings, seed=study.seeds[0]))
            except ConfigError as e:
                where = ", ".join(f"{a} = {json.dumps(v)}" for a, v in cell)
                bad(
                    f"{'in the cell ' + where + ': ' if where else ''}{e}",
                    next((k for k in settings if k in str(e)), None),
                )
            c0 = canonical(settings)  # the seed is the only key a cell's runs differ by
            for s in study.seeds:
                c = dict(sorted({**c0, "seed": s}.items()))
                runs.append(Run(run_key(c), cell, c))
    if study.seeds and max(study.seeds) >= 2**63:
        bad("seeds must be below 2**63", "seeds")
    return runs


def _toml(v) -> str:
    """A value in TOML (strings, numbers, booleans and lists of them read the same as JSON)."""
    return json.dumps(v)


def dump_study(study: Study) -> str:
    """The study as TOML text that :func:`parse_study` reads back to the same runs."""
    lines = [f"name = {_toml(study.name)}", f"seeds = {_toml(list(study.seeds))}"]
    if study.trace:
        lines.append("trace = true")
    lines += ["", "[base]"] + [f"{_toml(k)} = {_toml(v)}" for k, v in study.base.items()]
    lines += ["", "[grid]"] + [f"{_toml(k)} = {_toml(v)}" for k, v in study.grid.items()]
    for name, settings in study.variants.items():
        lines += ["", "[[variant]]", f"name = {_toml(name)}"]
        if study.labels.get(name, name) != name:
            lines.append(f"label = {_toml(study.labels[name])}")
        lines += [f"{_toml(k)} = {_toml(v)}" for k, v in settings.items()]
    for o in study.outputs:
        lines += ["", "[[output]]", f"metric = {_toml(o.metric)}", f"against = {_toml(list(o.against))}"]
        lines += [f"by = {_toml(o.by)}"] if o.by else []
        lines += [f"{k} = {_toml(getattr(o, k))}" for k in ("name", "title") if getattr(o, k)]
        lines += ["log = true"] if o.log else []
    return "\n".join(lines) + "\n"


def with_changes(study: Study, **changes) -> Study:
    """A copy of ``study`` with ``base``, ``grid``, ``variants`` or ``seeds`` replaced, its runs
    expanded again (checked as the file's are) and its ``source`` the TOML of the result."""
    new = dataclasses.replace(study, **changes, runs=[])

    def bad(msg: str, *_):
        raise ConfigError(f"{study.name}: {msg}")

    new.runs = _expand(new, bad)
    new.source = dump_study(new)
    return new
