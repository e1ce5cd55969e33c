"""Settings as data: each one declared once, as a field of the dataclass that owns it.

A field made with :func:`setting` carries a :class:`Setting` in its metadata: what it means,
its unit, its range or choices, and, where the command line names it differently, the flag's
name (the *alias*) and the flag's unit (``--servo-lag`` in ms sets ``servo_tau_s`` in s). The
owners (``controller.config.ControllerConfig``, ``world.config.WorldConfig``,
``config.RunConfig``) validate their fields from it (:func:`check_fields`); the schema of
every setting under its dotted path (``avs_viz.config.SCHEMA``) is read from it; the command
line's flags, scene files, study files, the benches and the demo's widgets all go through
that schema. This module knows no particular setting.
"""

from __future__ import annotations

import ast
import math
import typing
from collections.abc import Callable
from dataclasses import MISSING, dataclass, field, fields

from .errors import ConfigError


@dataclass(frozen=True)
class Setting:
    """What a setting is, beside the field that holds it.

    Attributes:
        help: what it means (one line; the command line's and ``--settings``' text).
        unit: the field's unit, e.g. ``"s"``, ``"px"``, ``"1/s"``; ``""`` for none.
        low, high: the range (``None``: unbounded on that side); ``low_open``/``high_open``
            make an end exclusive.
        choices: the allowed values of a text setting, or a function giving them (a registry
            that grows: the controller's modes); :attr:`options` reads either.
        inf_ok: a float that may be ``inf`` (a bound that is "none").
        alias: the command line's flag for it (``speed`` for ``--speed``), also a name in
            study and scene files; ``None``: the dotted path only.
        alias_unit, alias_scale: the alias's unit where it differs, and the factor from the
            alias's unit to the field's (``field = alias * alias_scale``: 1e-3 for ms to s).
        parse: for an alias whose text is not one value of the field (``--occlude WHAT:T0-T1``,
            ``--moving-landmark I@T0``): ``parse(alias value) -> {field name: value}`` in the
            same owner.
        unset: the alias's flag has no default of its own: it counts whenever given, and when
            not given the scene or the plant preset decides (``--landmarks``, ``--servo-lag``).
        live: may change on a running simulation (the demo's widgets).
        none_means: what ``None`` stands for, for a field that may be ``None``.
        metavar: the flag's value in ``--help``.
    """

    help: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple | Callable = ()
    inf_ok: bool = False
    alias: str | None = None
    alias_unit: str | None = None
    alias_scale: float = 1.0
    parse: Callable | None = None
    unset: bool = False
    live: bool = False
    none_means: str = ""
    metavar: str | None = None

    @property
    def options(self) -> tuple:
        """The allowed values (``choices``, called when it is a function); empty for a number."""
        return tuple(self.choices() if callable(self.choices) else self.choices)

    def range_text(self, scale: float = 1.0, unit: str | None = None) -> str:
        """The range in words, e.g. ``[0, 5000] mm/s``, ``(0, 1]``, ``one of line, circle``;
        ``scale`` divides the ends (a range in the alias's unit)."""
        if self.options:
            return "one of " + ", ".join(map(str, self.options))
        if self.low is None and self.high is None:
            return ""

        def end(v, default):
            if v is None:
                return default
            v = v / scale
            return str(int(v)) if float(v).is_integer() and abs(v) < 1e20 else f"{v:g}"

        lo = "(" if self.low_open or self.low is None else "["
        hi = ")" if self.high_open or (self.high is None and not self.inf_ok) else "]"
        text = f"{lo}{end(self.low, '-inf')}, {end(self.high, 'inf')}{hi}"
        u = self.unit if unit is None else unit
        return f"{text} {u}".rstrip()


def setting(default=MISSING, *, default_factory=MISSING, **meta) -> typing.Any:
    """A dataclass field with its :class:`Setting` (``meta``: the Setting's attributes)."""
    s = Setting(**meta)
    if default_factory is not MISSING:
        return field(default_factory=default_factory, metadata={"setting": s})
    return field(default=default, metadata={"setting": s})


def setting_of(f) -> Setting | None:
    """The :class:`Setting` of a dataclass field, ``None`` for a plain field."""
    return f.metadata.get("setting")


def live_fields(cls) -> tuple[str, ...]:
    """Names of the fields of the dataclass ``cls`` that may change on a running simulation."""
    return tuple(f.name for f in fields(cls) if (s := setting_of(f)) is not None and s.live)


def kind_of(annotation: str) -> tuple[str, bool]:
    """``(base kind, None allowed)`` of a field's annotation text: ``"float | None"`` gives
    ``("float", True)``; kinds are ``float``, ``int``, ``bool``, ``str``, ``tuple``."""
    parts = [p.strip() for p in str(annotation).split("|")]
    none_ok = "None" in parts
    base = next((p for p in parts if p != "None"), "str")
    base = base.split("[", 1)[0]
    return base, none_ok


def check_value(name: str, value, kind: str, none_ok: bool, s: Setting, shown=None) -> None:
    """Raise :class:`ConfigError` naming ``name`` and the range when ``value`` does not fit ``s``.

    ``shown``: ``(scale, unit)`` to state the value and the range in (an alias's unit)."""
    scale, unit = shown or (1.0, s.unit)
    rng = s.range_text(scale, unit)
    where = f" ({rng})" if rng else ""

    def bad(what: str):
        raise ConfigError(f"{name} must be {what}{where}, got {value!r} ({type(value).__name__})")

    if value is None:
        if not none_ok:
            bad("given")
        return
    if kind == "bool":
        if not isinstance(value, bool):
            bad("true or false")
        return
    if kind == "str":
        if not isinstance(value, str):
            bad("text")
        if s.options and value not in s.options:
            raise ConfigError(f"unknown {name} {value!r}; choose one of {', '.join(s.options)}")
        return
    if kind == "tuple":
        if not isinstance(value, tuple):
            bad("a list")
        return
    if kind == "int":
        if not isinstance(value, int) or isinstance(value, bool):
            bad("a whole number")
    elif kind == "float":
        if not isinstance(value, (int, float)) or isinstance(value, bool) or math.isnan(value):
            bad("a number")
        if math.isinf(value) and not s.inf_ok:
            bad("a finite number")
    lo_ok = s.low is None or (value > s.low if s.low_open else value >= s.low)
    hi_ok = s.high is None or (value < s.high if s.high_open else value <= s.high)
    if not (lo_ok and hi_ok):
        v = value / scale
        raise ConfigError(f"{name} must be in {rng}, got {v:g}")


def check_fields(obj, prefix: str = "") -> None:
    """Validate every :func:`setting` field of the dataclass ``obj`` against its declaration
    (type, range, choices); the message names the field (``prefix + name``) and its range."""
    for f in fields(obj):
        s = setting_of(f)
        if s is None:
            continue
        kind, none_ok = kind_of(f.type)
        check_value(prefix + f.name, getattr(obj, f.name), kind, none_ok, s)


def parse_text(text: str, kind: str, none_ok: bool):
    """A value of ``kind`` from the text a command line gives (``--set PATH=TEXT``): numbers
    (``inf`` too), ``true``/``false``, ``none``/``null`` where ``None`` is allowed, a Python
    literal for a tuple (``(320, 240, 320, 240)``), else the text. Raises ConfigError."""
    t = text.strip()
    if none_ok and t.lower() in ("none", "null"):
        return None
    if kind == "bool":
        low = t.lower()
        if low in ("true", "1", "yes", "on"):
            return True
        if low in ("false", "0", "no", "off"):
            return False
        raise ConfigError(f"{text!r} is not true or false")
    if kind == "int":
        try:
            return int(t)
        except ValueError:
            raise ConfigError(f"{text!r} is not a whole number") from None
    if kind == "float":
        if t.lower() in ("inf", "infinity", "+inf"):
            return math.inf
        try:
            return float(t)
        except ValueError:
            raise ConfigError(f"{text!r} is not a number") from None
    if kind == "tuple":
        try:
            v = ast.literal_eval(t)
        except (ValueError, SyntaxError):
            raise ConfigError(f"{text!r} is not a list of values, e.g. (320, 240, 320, 240)") from None
        if not isinstance(v, (list, tuple)):
            raise ConfigError(f"{text!r} is not a list of values")
        return tuple(v)
    return text


def parse_assignment(text: str) -> tuple[str, str]:
    """``PATH=VALUE`` as ``(path, value text)``; raises ConfigError without ``=`` or a name."""
    key, eq, value = text.partition("=")
    if not eq or not key.strip():
        raise ConfigError(f"expected PATH=VALUE (e.g. controller.null_gain=0.5), got {text!r}")
    return key.strip(), value


def parse_setting(text: str) -> tuple[str, object]:
    """Parse ``KEY=VALUE`` with the value as a Python literal (``0.5``, ``True``, ``(1, 2)``),
    else a float (``inf``), else ``true`` or ``false``, else the text: the untyped form, for a
    caller that does not know the setting's kind (the schema's :func:`avs_viz.config.resolve`
    types a value by its setting).

    >>> parse_setting("null_gain=0.5"), parse_setting("null_speed_max=inf"), parse_setting("mode=conventional")
    (('null_gain', 0.5), ('null_speed_max', inf), ('mode', 'conventional'))
    """
    key, value = parse_assignment(text)
    try:
        return key, ast.literal_eval(value)
    except (ValueError, SyntaxError):
        pass
    try:
        return key, float(value)
    except ValueError:
        return key, {"true": True, "false": False}.get(value.lower(), value)


def parse_occlusion(text: str) -> tuple[str, int, float, float]:
    """Parse ``WHAT:T0-T1`` with WHAT ``target``, ``landmarks`` (all) or ``landmarkN``.

    >>> parse_occlusion("target:2-3.5")
    ('target', 0, 2.0, 3.5)
    >>> parse_occlusion("landmark4:5-8")
    ('landmark', 4, 5.0, 8.0)
    """
    what, sep, span = text.partition(":")
    t0s, sep2, t1s = span.partition("-")
    if not sep or not sep2:
        raise ConfigError(f"bad occlusion {text!r}: expected WHAT:T0-T1, e.g. target:2-3 or landmark4:5-8")
    try:
        t0, t1 = float(t0s), float(t1s)
    except ValueError:
        raise ConfigError(f"bad occlusion times in {text!r}: expected numbers of seconds") from None
    if what == "target":
        occ = ("target", 0, t0, t1)
    elif what == "landmarks":
        occ = ("landmarks", 0, t0, t1)
    elif what.startswith("landmark") and what[8:].isdigit():
        occ = ("landmark", int(what[8:]), t0, t1)
    else:
        raise ConfigError(f"bad occlusion target {what!r}: use target, landmarks or landmarkN")
    if not (math.isfinite(t0) and math.isfinite(t1) and 0 <= t0 < t1):
        raise ConfigError(f"occlusion {text!r} needs 0 <= T0 < T1")
    return occ
