"""A run's configuration and the one schema of every setting.

:class:`RunConfig` bundles the world's settings (:class:`~avs_viz.world.config.WorldConfig`,
the simulated truth), the controller's (:class:`~avs_viz.controller.config.ControllerConfig`,
what it is told) and the run's own (duration, seed). Each setting is declared once, as a
field of its owner (:func:`avs_viz.settings.setting`), and has one dotted path:

- ``run.<field>``: ``run.duration``, ``run.seed``, ``run.settle_s``;
- ``controller.<field>``: ``controller.gain``, ``controller.null_gain``, ...;
- ``tracker.<field>``: the vision front end's template tracker (``tracker.near_radius``, ...);
- ``world.<field>``: ``world.speed_mm_s``, ``world.landmarks``, ... and the plant of real
  hardware, flat: ``world.plant`` (the preset: ``ideal``, ``paper``) and its settings
  ``world.servo_tau_s``, ``world.plant_delay_s``, ...;
- ``scene``: a scene file or preset (``assets/scenes/``), itself a set of settings.

A setting may also be named by its *alias*, the command line's flag (``speed`` for
``--speed``, in the flag's unit: ``servo_lag`` in ms sets ``world.servo_tau_s`` in s), or by
its bare field name where that is unique (``null_gain``). :data:`SCHEMA` lists them all
(``python app.py --settings`` prints it). The precedence, lowest first:

    defaults < scene < presets (plant, controller) < study (or Python) settings < command-line flags

(within one layer the preset first, then the layer's own values, so ``plant = "paper"`` with
``servo_lag = 20`` is the paper plant with a 20 ms lag). :func:`resolve` builds a validated
:class:`RunConfig` from settings; :func:`canonical` gives the settings' canonical form, whose
hash keys a study's rows; :func:`config_dict` every resolved setting under its path (the
run's ``--json`` ``config``).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields, is_dataclass, replace

from .assets import read_scene
from .controller.config import CONTROLLER_PRESETS, ESTIMATORS, MIN_LANDMARKS, MODELS, MODES, ControllerConfig
from .errors import ConfigError
from .settings import Setting, check_fields, check_value, kind_of, parse_occlusion, parse_setting, parse_text, setting
from .tracker import TrackerConfig
from .world.config import (
    ARMS,
    PATHS,
    PLANT_FIELDS,
    PLANT_PRESETS,
    PLANTS,
    SCENE_FIELDS,
    VISIONS,
    PlantConfig,
    WorldConfig,
    plant_preset,
)
from .world.lens import check_distortion, fold_radius

__all__ = [
    "ARMS",
    "ESTIMATORS",
    "MIN_LANDMARKS",
    "MODELS",
    "MODES",
    "PATHS",
    "PLANTS",
    "PLANT_FIELDS",
    "PLANT_PRESETS",
    "SCENE_FIELDS",
    "SCHEMA",
    "TABLE1_SPEEDS",
    "VISIONS",
    "ControllerConfig",
    "Entry",
    "PlantConfig",
    "RunConfig",
    "WorldConfig",
    "canonical",
    "check_distortion",
    "config_dict",
    "entry",
    "fold_radius",
    "live_names",
    "parse_occlusion",
    "parse_setting",
    "plant_preset",
    "resolve",
    "settings_of",
]

#: The six target speeds of the paper's Table 1 [mm/s].
TABLE1_SPEEDS = (150, 300, 600, 750, 900, 1200)


@dataclass(frozen=True)
class RunConfig:
    """One simulated run: the world, the controller, and the run's own settings."""

    world: WorldConfig = field(default_factory=WorldConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    duration: float = setting(
        20.0,
        help="tracking time after the exploration",
        unit="s",
        low=0.0,
        low_open=True,
        high=86400.0,
        alias="duration",
        metavar="S",
    )
    seed: int = setting(
        0,
        help="seeds every random choice of the run (scene, noise, random path)",
        low=0,
        high=2**63 - 1,
        alias="seed",
        metavar="N",
    )
    settle_s: float = setting(1.0, help="the metrics skip this much at the start of tracking", unit="s", low=0.0)

    def __post_init__(self):
        check_fields(self)
        if not self.settle_s < self.duration:
            raise ConfigError(f"settling time must be in [0, duration), got {self.settle_s}")
        need = MIN_LANDMARKS[self.controller.model]
        fit = [m for m, k in MIN_LANDMARKS.items() if k <= self.world.landmarks]
        if self.world.landmarks < need:
            raise ConfigError(
                f"the {self.controller.model!r} model needs at least {need} landmarks, got {self.world.landmarks}"
                + (f" (models that fit {self.world.landmarks}: {', '.join(fit)})" if fit else "")
            )

    def with_(self, **changes) -> RunConfig:
        """A copy with settings changed by field name (``speed_mm_s``, ``gain``) or, in a
        mapping passed as ``**{"controller.gain": 4}``, by path; validated together."""
        kw: dict[str, dict] = {"run": {}, "world": {}, "controller": {}, "tracker": {}}
        # a preset (``plant="paper"``, ``controller="published"``) sets its settings first;
        # the other changes given with it override them, as in resolve()
        presets = {}
        for name, value in changes.items():
            if name in _NESTED and isinstance(value, type(getattr(self, name))):
                continue
            path = entry(name, aliases=name in _NESTED).path
            if path in PRESETS:
                vals, _ = _layer({path: value}, "")  # a clear error for an unknown preset
                presets.update(PRESETS[path](vals[path]))
        changes = {**presets, **changes}  # applied in this order: a change given with a preset wins
        for name, value in changes.items():
            if name in _NESTED and isinstance(value, type(getattr(self, name))):
                kw["run"][name] = value
                continue
            # ``world="mujoco"`` is the flag's alias of ``world.engine``, as in a study file
            e = entry(name, aliases=name in _NESTED)
            kw[e.owner][e.name] = value
        nested = {k: replace(getattr(self, k), **kw[k]) if kw[k] else getattr(self, k) for k in _NESTED}
        return replace(self, **nested, **kw["run"])


# ---------------------------------------------------------------------------- the schema
@dataclass(frozen=True)
class Entry:
    """One setting of the schema: its path, owner, field and declaration."""

    path: str
    owner: str  # "run", "world" or "controller"
    name: str  # the field's name
    kind: str  # "float", "int", "bool", "str", "tuple"
    none_ok: bool
    default: object
    setting: Setting

    @property
    def alias(self) -> str | None:
        return self.setting.alias

    @property
    def flag(self) -> str | None:
        """The command line's flag, e.g. ``--servo-lag``."""
        return None if self.alias is None else "--" + self.alias.replace("_", "-")

    def alias_value(self, value):
        """A field value in the alias's unit (``None``, ``inf`` and texts as they are)."""
        s = self.setting.alias_scale
        if s != 1.0 and isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
            return value / s
        return value


#: the run's nested configurations, each an owner of settings
_NESTED = ("world", "controller", "tracker")


def _owners() -> tuple[tuple[str, type], ...]:
    return (("run", RunConfig), ("world", WorldConfig), ("controller", ControllerConfig), ("tracker", TrackerConfig))


def _build_schema() -> dict[str, Entry]:
    out = {}
    for owner, cls in _owners():
        for f in fields(cls):
            s = f.metadata.get("setting")
            if s is None:
                continue
            kind, none_ok = kind_of(f.type)
            default = f.default
            path = f"{owner}.{f.name}"
            out[path] = Entry(path, owner, f.name, kind, none_ok, default, s)
    return out


#: Every setting under its dotted path, in the owners' field order (run, world, controller).
SCHEMA: dict[str, Entry] = _build_schema()
#: The settings by their aliases (the command line's flags without the dashes).
ALIASES: dict[str, Entry] = {e.alias: e for e in SCHEMA.values() if e.alias}
_BY_NAME: dict[str, list[Entry]] = {}
for _e in SCHEMA.values():
    _BY_NAME.setdefault(_e.name, []).append(_e)


def _controller_preset(name: str) -> dict:
    return {"controller.preset": name, **{f"controller.{k}": v for k, v in CONTROLLER_PRESETS[name].items()}}


#: the settings that name a preset of others, and the paths and values each preset sets
PRESETS = {
    "world.plant": lambda name: {f"world.{k}": v for k, v in plant_preset(name).items()},
    "controller.preset": _controller_preset,
}
#: settings that are the MuJoCo arm's own dynamics there: given explicitly with ``world.engine = "mujoco"``
#: they are refused (a plant preset's values are left unused)
MUJOCO_OWN = ("world.servo_tau_s", "world.accel_limit")
#: The one setting that is no field: a scene file or preset (the lowest layer of settings).
SCENE = "scene"


def _did_you_mean(name: str) -> str:
    names = list(SCHEMA) + list(ALIASES) + [SCENE]
    close = difflib.get_close_matches(name, names, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def entry(name: str, aliases: bool = True) -> Entry:
    """The setting ``name`` names: an alias (``servo_lag``), a path (``world.servo_tau_s``)
    or a unique bare field name (``servo_tau_s``). Raises ConfigError naming the closest."""
    if aliases and name in ALIASES:
        return ALIASES[name]
    if name in SCHEMA:
        return SCHEMA[name]
    found = _BY_NAME.get(name, [])
    if len(found) == 1:
        return found[0]
    if len(found) > 1:
        raise ConfigError(f"setting {name!r} is ambiguous: say {' or '.join(e.path for e in found)}")
    raise ConfigError(f"unknown setting {name!r}{_did_you_mean(name)}; python app.py --settings lists them")


#: texts that stand for a value in a file too (the rows write infinity as "inf")
_WORDS = ("inf", "infinity", "+inf", "none", "null")


def _display(name: str, e: Entry) -> str:
    return name if name == e.path else f"{name} ({e.path})"


def field_values(name: str, value, text: bool = False) -> tuple[Entry, dict]:
    """``{field name: value}`` of one setting as given (by alias in the alias's unit, by path
    or field name in the field's), type-checked and range-checked; ``text``: ``value`` is
    the command line's text (``--set PATH=TEXT``). Raises ConfigError naming the setting
    and its range."""
    e = entry(name)
    s = e.setting
    by_alias = name == e.alias
    if by_alias and s.parse is not None:
        try:
            return e, s.parse(value)
        except ConfigError as err:
            raise ConfigError(f"{_display(name, e)}: {err}") from None
    if isinstance(value, str) and e.kind != "str" and (text or value.strip().lower() in _WORDS):
        value = parse_text(value, e.kind, e.none_ok)
    if isinstance(value, list) and e.kind == "tuple":
        value = _tuples(value)
    if e.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    scale = s.alias_scale if by_alias else 1.0
    if scale != 1.0 and isinstance(value, float) and math.isfinite(value):
        value = value * scale
    shown = (scale, s.alias_unit or s.unit) if by_alias and scale != 1.0 else None
    check_value(_display(name, e), value, e.kind, e.none_ok, s, shown)
    return e, {e.name: value}


def _tuples(v):
    """Lists (JSON's, TOML's) as tuples, nested ones too."""
    return tuple(_tuples(x) for x in v) if isinstance(v, (list, tuple)) else v


def _layer(settings: Mapping, where: str = "") -> tuple[dict, str | None]:
    """``({path: value}, [paths of the presets it names])`` of one layer of settings."""
    out: dict = {}
    presets = []
    prefix = f"{where}: " if where else ""
    for name, value in settings.items():
        if name == SCENE:
            continue
        try:
            e, vals = field_values(name, value)
        except ConfigError as err:
            raise ConfigError(f"{prefix}{err}") from None
        for k, v in vals.items():
            out[f"{e.owner}.{k}"] = v
        if e.path in PRESETS:
            presets.append(e.path)
    return out, presets


def scene_settings(name_or_path) -> dict:
    """The settings of a scene file or preset ``{path: value}``, checked one by one (the
    message names the file and the key)."""
    raw, where = read_scene(name_or_path)
    if SCENE in raw:
        raise ConfigError(f"{where}: a scene cannot name another scene")
    values, _ = _layer(raw, where)
    return values


def resolve(*layers: Mapping, base: RunConfig | None = None) -> RunConfig:
    """A validated :class:`RunConfig` from layers of settings (names: aliases, paths or field
    names), lowest first, on ``base`` (default ``RunConfig()``). A ``scene`` in any layer (the
    last one given wins) is the lowest layer; a ``plant`` preset comes before the values of
    its layer. Raises ConfigError naming the setting and its range."""
    scene = None
    for layer in layers:
        if SCENE in layer:
            scene = layer[SCENE]
    values: dict = {}
    stack = []
    if scene is not None:
        if not isinstance(scene, str) or not scene:
            raise ConfigError(f"scene must be a preset's name or a file, got {scene!r}")
        raw, where = read_scene(scene)
        if SCENE in raw:
            raise ConfigError(f"{where}: a scene cannot name another scene")
        stack.append((raw, where))
    stack += [(layer, "") for layer in layers]
    explicit = set()  # paths given by a layer itself, not by a preset
    for settings, where in stack:
        vals, presets = _layer(settings, where)
        for path in presets:  # a preset's values come before the layer's own
            values.update(PRESETS[path](vals[path]))
        values.update(vals)
        explicit |= set(vals)
    if values.get("world.engine", base.world.engine if base else "kinematic") == "mujoco":
        own = sorted(explicit & set(MUJOCO_OWN))
        if own:
            raise ConfigError(
                f"{', '.join(f'{p} ({SCHEMA[p].flag})' for p in own)}: with --world mujoco the arm's own dynamics "
                "are the servo's lag and acceleration (their gains: world.mujoco_tau_s, world.mujoco_armature)"
            )
    base = base or RunConfig()
    kw: dict[str, dict] = {"run": {}, "world": {}, "controller": {}, "tracker": {}}
    for path, v in values.items():
        owner, _, name = path.partition(".")
        kw[owner][name] = v
    nested = {k: replace(getattr(base, k), **kw[k]) for k in _NESTED}
    return replace(base, **nested, **kw["run"])


def resolve_texts(assignments: Iterable[str], base: RunConfig | None = None) -> RunConfig:
    """:func:`resolve` of ``PATH=VALUE`` texts (``--set``), each typed by its setting."""
    return resolve(texts_to_settings(assignments), base=base)


def texts_to_settings(assignments: Iterable[str]) -> dict:
    """``{name: value}`` of ``PATH=VALUE`` texts, each value typed by its setting."""
    out = {}
    for text in assignments:
        name, value = text.partition("=")[0].strip(), text.partition("=")[2]
        if "=" not in text or not name:
            raise ConfigError(f"expected PATH=VALUE (e.g. controller.null_gain=0.5), got {text!r}")
        if name == SCENE:
            out[name] = value
            continue
        e = entry(name)
        if name == e.alias and e.setting.parse is not None:
            v = value
            if e.path == "world.occlusions":
                v = [*out.get(name, []), value]  # repeatable, as --occlude is
            out[name] = v
            continue
        out[name] = parse_text(value, e.kind, e.none_ok)
    return out


# ---------------------------------------------------------------------------- canonical settings
def _plain_value(v):
    """A setting's value as the rows store it: lists for tuples, ``"inf"`` for infinity."""
    if isinstance(v, (list, tuple)):
        return [_plain_value(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v


def canonical(settings: Mapping) -> dict:
    """The canonical form of settings, whose hash keys a study's row: each setting under its
    alias where it has a plain one (in the alias's unit; given in another unit, only where the
    value converts exactly), else its path; the ones equal to
    their default left out (unless it overrides a scene or a preset given with it), but those
    whose flag has no default of its own (``unset``: the scene or preset decides) kept
    whenever given; the seed always; sorted by name.

    The same run spelled by alias, path or field name has one canonical form."""
    given: dict[str, tuple[str, object]] = {}
    for name, value in settings.items():
        if name == SCENE:
            given[SCENE] = (SCENE, value)
            continue
        e = entry(name)
        s = e.setting
        by_alias = name == e.alias
        if by_alias and s.parse is not None:
            s.parse(value)  # checks the text
            if e.path == "world.occlusions":
                cv = [value] if isinstance(value, str) else [str(x) for x in value]
                if not cv:
                    given.pop(e.path, None)
                    continue
            else:
                cv = str(value)
            given[e.path] = (name, cv)
            continue
        _, vals = field_values(name, value)
        fv = vals[e.name]
        if e.alias and s.parse is None and (by_alias or _exact_in_alias_unit(fv, e)):
            cname, cv = e.alias, _alias_given(value, e) if by_alias else e.alias_value(fv)
        else:
            cname, cv = e.path, fv
        if not s.unset and e.path != "run.seed" and fv == e.default and not _overrides(settings, name, e, fv):
            given.pop(e.path, None)
            continue
        given[e.path] = (cname, cv)
    out = {cname: _plain_value(cv) for cname, cv in given.values()}
    out.setdefault("seed", 0)
    return dict(sorted(out.items()))


def _overrides(settings: Mapping, name: str, e: Entry, fv) -> bool:
    """Does the setting ``name`` (equal to its default) override a scene or a preset among
    ``settings`` that would set it otherwise (``controller = "published"`` with ``guard = true``)?"""
    layered = SCENE in settings or any(entry(k).path in PRESETS for k in settings if k != SCENE)
    if not layered:
        return False
    without = resolve({k: v for k, v in settings.items() if k != name})
    return _get(without, e) != fv


def _exact_in_alias_unit(fv, e: Entry) -> bool:
    """Does a field value survive the trip to the alias's unit and back (``1/60`` s as ms does not)?"""
    a = e.alias_value(fv)
    return a is fv or not isinstance(a, float) or a * e.setting.alias_scale == fv


def _alias_given(value, e: Entry):
    """An alias's value as given, typed as the command line types it (floats for a float setting)."""
    if isinstance(value, str) and e.kind != "str" and value.strip().lower() in _WORDS:
        value = parse_text(value, e.kind, e.none_ok)
    if e.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    return value


def settings_of(run: RunConfig) -> dict:
    """Canonical settings that build ``run`` (every setting that differs from the defaults)."""
    ref = RunConfig()
    out = {}
    for path, e in SCHEMA.items():
        v, d = _get(run, e), _get(ref, e)
        if v != d or e.path == "run.seed":
            out[path] = v
    return canonical(out)


def _get(run: RunConfig, e: Entry):
    obj = run if e.owner == "run" else getattr(run, e.owner)  # a nested configuration
    return getattr(obj, e.name)


def config_dict(run: RunConfig) -> dict:
    """Every setting of ``run`` under its path, as strict JSON values (tuples as lists,
    infinity as ``"inf"``: what :func:`resolve` reads back)."""
    return {path: _plain_value(_get(run, e)) for path, e in SCHEMA.items()}


def live_names(side: str | None = None) -> tuple[str, ...]:
    """Field names of the settings that change on a running simulation, of one owner
    (``"world"``, ``"controller"``) or all, in the schema's order."""
    return tuple(e.name for e in SCHEMA.values() if e.setting.live and (side is None or e.owner == side))


def _default_text(e: Entry) -> str:
    d = e.default
    if d is None:
        return "none"
    if isinstance(d, float):
        return f"{d:g}"
    if isinstance(d, tuple):
        return "(" + ", ".join(map(str, d)) + ")" if d else "none"
    return str(d).lower() if isinstance(d, bool) else str(d)


def format_schema() -> str:
    """Every setting: path, alias, unit, range, default and meaning (``python app.py --settings``)."""
    rows = [("path", "alias", "unit", "range", "default", "meaning")]
    rows.append(
        (SCENE, "--scene", "", "a preset of assets/scenes/ or a TOML file", "none", "the set-up: a file of settings")
    )
    for path, e in SCHEMA.items():
        s = e.setting
        alias = e.flag or ""
        if alias and s.alias_unit:
            alias += f" [{s.alias_unit}]"
        rng = s.range_text(1.0, "") if not s.options else "|".join(map(str, s.options))
        help_ = s.help + (f" (none: {s.none_means})" if s.none_means and e.default is None else "")
        help_ += " (live)" if s.live else ""
        rows.append((path, alias, s.unit, rng, _default_text(e), help_))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    lines = []
    for i, r in enumerate(rows):
        lines.append("  ".join(c.ljust(w) for c, w in zip(r[:5], widths)) + "  " + r[5])
        if i == 0:
            lines.append("  ".join("-" * w for w in widths) + "  " + "-" * 7)
    lines += [
        "",
        "Name a setting by its path, its alias (the flag's unit: --servo-lag in ms) or its unique field name.",
        "Precedence: defaults < scene < presets (plant, controller) < study settings < flags (--set PATH=VALUE).",
    ]
    return "\n".join(lines)


def _check_schema() -> None:
    """Every owner field but the nested configurations is a declared setting (at import)."""
    for owner, cls in _owners():
        for f in fields(cls):
            if f.metadata.get("setting") is None and not (is_dataclass(f.type) or f.name in _NESTED):
                raise RuntimeError(f"{owner}.{f.name} has no setting() declaration")


_check_schema()
