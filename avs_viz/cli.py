"""Command line: the live demo (default), ``--headless`` runs, ``--sweep`` (Table 1) and studies.

The scenario's flags are derived from the settings schema (``avs_viz.config.SCHEMA``): every
setting with an alias is a flag in the alias's unit (``--servo-lag`` in ms), and
``--set PATH=VALUE`` (repeatable) sets any setting by path, alias or field name.
``python app.py --settings`` lists them all. A flag counts only when given: the settings
resolve as defaults < scene < plant preset < flags. Bad values exit with status 2 and a
one-line message, never a traceback.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from .config import ALIASES, SCENE, SCHEMA, Entry, RunConfig, canonical, format_schema, resolve, texts_to_settings
from .errors import AVSError
from .jsonout import dumps
from .sim import format_summary

__all__ = ["build_parser", "format_summary", "given_settings", "main", "run_config_from_args"]


def _number(kind, inf_ok: bool = False):
    def parse(text: str):
        if inf_ok and text.strip().lower() in ("inf", "infinity", "none"):
            return math.inf
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {'whole ' if kind is int else ''}number") from None
        if isinstance(v, float) and not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        return v

    return parse


def _truth(text: str) -> bool:
    low = text.strip().lower()
    if low not in ("true", "false"):
        raise argparse.ArgumentTypeError(f"{text!r} is not true or false")
    return low == "true"


def _default_words(e: Entry) -> str:
    s = e.setting
    d = e.alias_value(e.default)
    if d is None:
        text = s.none_means or "none"
    elif isinstance(d, float):
        text = f"{d:g}"
    elif isinstance(d, tuple):
        text = "none" if not d else str(d)
    else:
        text = str(d)
    if s.unset:
        text += ", or the scene's or the plant preset's"
    return text


def _flag_help(e: Entry) -> str:
    s = e.setting
    unit = s.alias_unit or s.unit
    rng = "" if s.options else s.range_text(s.alias_scale, unit)
    text = s.help + (f" [{unit}]" if unit and not rng else "") + (f", {rng}" if rng else "")
    text += f" (default {_default_words(e)}; {e.path})"
    return text.replace("%", "%%")


#: the plant of real hardware's flags go in their own group of --help
_HARDWARE = {"world.plant", "world.servo_tau_s", "world.accel_limit", "world.plant_delay_s", "world.exposure_s"}
_HARDWARE |= {"world.distortion_k1", "world.target_accel", "world.frame_drop"}


def _add_setting(group, e: Entry) -> None:
    s = e.setting
    kw: dict = dict(dest=f"set:{e.alias}", default=argparse.SUPPRESS, help=_flag_help(e))
    if s.parse is not None:
        kw["metavar"] = s.metavar
        if e.path == "world.occlusions":
            kw["action"] = "append"
    elif s.options:
        kw["choices"] = s.options
    elif e.kind in ("float", "int"):
        kw["type"] = _number(float if e.kind == "float" else int, s.inf_ok)
        kw["metavar"] = s.metavar or ("N" if e.kind == "int" else "X")
    elif e.kind == "bool":  # --moving-start alone is true; --moving-start false
        kw.update(nargs="?", const=True, type=_truth, metavar="true|false")
    group.add_argument(e.flag, **kw)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="app.py",
        description="Adaptive binocular visual servoing of an unknown moving target: live browser demo (default), "
        "headless runs (--headless), the paper's Table 1 (--sweep) and studies (--study). "
        "Every setting: --settings.",
    )
    what = p.add_mutually_exclusive_group()
    what.add_argument(
        "--headless", action="store_true", help="run one simulation without a browser and print a summary"
    )
    what.add_argument("--sweep", action="store_true", help="reproduce Table 1: six speeds x seeds x four controllers")
    what.add_argument(
        "--settings", action="store_true", help="list every setting (path, alias, unit, range, default) and exit"
    )

    s = p.add_argument_group("scenario (headless, sweep and the demo's initial state; a flag counts only when given)")
    s.add_argument(
        "--scene",
        dest=f"set:{SCENE}",
        metavar="NAME|FILE",
        default=argparse.SUPPRESS,
        help="the set-up, a file of settings: a preset of assets/scenes/ (default, paper) or a TOML file "
        "(a path with a suffix or a slash); explicit flags override it (default: the default scene)",
    )
    s.add_argument(
        "--set",
        dest="set_texts",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="any setting by its path (controller.null_gain=0.5), alias or field name, in its unit; repeatable",
    )
    h = p.add_argument_group(
        "hardware (the plant of real hardware, docs/hardware.md; the controller is told none of "
        "it; a flag given explicitly overrides the --plant preset)"
    )
    for e in SCHEMA.values():
        if e.alias:
            _add_setting(h if e.path in _HARDWARE else s, e)

    o = p.add_argument_group("output")
    o.add_argument(
        "--json",
        type=Path,
        metavar="FILE",
        help="headless: write the run's summary as JSON to FILE ('-': to standard output, the summary line then "
        "goes to standard error)",
    )
    o.add_argument("--out", type=Path, metavar="DIR", help="sweep: folder for table1.md, table1.json, table1.png")
    o.add_argument(
        "--seeds", type=_number(int), default=3, metavar="N", help="sweep: seeds per cell (default %(default)s)"
    )
    o.add_argument(
        "--jobs", type=_number(int), default=0, metavar="N", help="sweep: worker processes (default: one per core)"
    )

    st = p.add_argument_group("study (a grid of runs from a TOML file, resumable; see assets/studies/)")
    st.add_argument(
        "--study",
        type=Path,
        metavar="FILE",
        help="run the study FILE into --out DIR: rows in "
        "DIR/runs.jsonl as they finish (an interrupted study resumes where it stopped), then DIR/report.md",
    )
    st.add_argument(
        "--report",
        action="store_true",
        help="study: re-render DIR/report.md and its pictures from the "
        "rows in --out DIR without running (the study FILE, or the copy in DIR)",
    )
    st.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="study, sweep: run on the Dask cluster at "
        'ADDRESS (tcp://HOST:PORT) instead of local processes (needs: pip install -e ".[cluster]")',
    )
    st.add_argument(
        "--rerun",
        metavar="KEY",
        default=None,
        help="run the row KEY of --out DIR/runs.jsonl again alone and print its summary",
    )
    st.add_argument(
        "--trace",
        type=Path,
        metavar="FILE.csv",
        default=None,
        help="headless, rerun: write every "
        "tick (time, phase, errors, VSTIF and its truth, Jacobian error, commands, notices) as CSV",
    )

    d = p.add_argument_group("demo")
    d.add_argument(
        "--host", default="127.0.0.1", help="address to bind (default %(default)s; 0.0.0.0 for all interfaces)"
    )
    d.add_argument("--port", type=_number(int), default=8080, help="port (default %(default)s)")
    d.add_argument("--light", action="store_true", help="light scene (collision meshes, no shadows) for software WebGL")
    d.add_argument(
        "--keep-pace",
        action="store_true",
        help="when the loop falls behind real time, refresh the camera images less often first (down to 1 Hz)",
    )
    d.add_argument(
        "--compare",
        nargs="?",
        const=True,
        default=None,
        choices=SCHEMA["controller.mode"].setting.options,
        metavar="MODE",
        help="start with a second, translucent arm running MODE on the same target (a bare --compare: the other mode)",
    )
    return p


def given_settings(args: argparse.Namespace) -> dict:
    """The settings a parsed command line gives: its setting flags (by alias, as given) in
    the parser's order, then the ``--set`` assignments (typed by their settings)."""
    out = {}
    for name in [SCENE, *ALIASES]:
        key = f"set:{name}"
        if hasattr(args, key):
            out[name] = getattr(args, key)
    out.update(texts_to_settings(getattr(args, "set_texts", []) or []))
    return out


def run_config_from_args(args: argparse.Namespace) -> RunConfig:
    """Build (and validate) the run configuration; raises ConfigError on bad values."""
    return resolve(given_settings(args))


def settings_from_args(args: argparse.Namespace) -> dict:
    """The canonical settings a parsed command line gives (``--sweep``'s base)."""
    return canonical(given_settings(args))


def _fail(msg: str) -> int:
    print(f"app.py: error: {msg}", file=sys.stderr)
    return 2


def _progress_bar(label: str):
    """A progress callback ``show(i, n)`` drawing a tqdm bar on stderr (closed at ``i == n``)."""
    from tqdm import tqdm

    bar = None

    def show(i: int, n: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=n, desc=label, file=sys.stderr, dynamic_ncols=True, mininterval=0.2)
        bar.update(i - bar.n)
        if i >= n:
            bar.close()

    return show


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["settings"]:  # `avs-viz settings`
        argv[0] = "--settings"
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.settings:
            print(format_schema())
            return 0
        given = given_settings(args)
        run = resolve(given)
        if args.port is not None and not 0 <= args.port <= 65535:
            return _fail(f"port must be in 0..65535, got {args.port}")
        if args.study is not None or args.report or args.rerun is not None:
            from .experiments.commands import cli_main

            return cli_main(args, given)
        if args.sweep:
            if args.out is None:
                return _fail("--sweep needs --out DIR")
            if not 1 <= args.seeds <= 100:
                return _fail(f"--seeds must be from 1 to 100, got {args.seeds}")
            if args.jobs < 0:
                return _fail(f"--jobs must be >= 0, got {args.jobs}")
            from .experiments.engine import need_distributed
            from .experiments.table1 import run_sweep

            if args.scheduler is not None:
                need_distributed()
            run_sweep(
                canonical(given),
                args.out,
                seeds=args.seeds,
                jobs=args.jobs or None,
                progress=True,
                scheduler=args.scheduler,
            )
            return 0
        if args.headless:
            to_stdout = args.json is not None and str(args.json) == "-"
            if args.json is not None and not to_stdout and args.json.parent and not args.json.parent.exists():
                return _fail(f"folder of --json does not exist: {args.json.parent}")
            from .sim import Simulation

            sim = Simulation(run)
            if args.trace is not None:
                from .experiments.trace import record_trace

                record_trace(sim, args.trace)  # every tick to the CSV as it runs
            result = sim.run(progress=_progress_bar("run") if sys.stderr.isatty() else None)
            if to_stdout:  # stdout is the JSON alone, for a pipe
                print(format_summary(result), file=sys.stderr, flush=True)
                print(dumps(result.to_json()), flush=True)
                return 0
            if args.json is not None:
                args.json.write_text(dumps(result.to_json()) + "\n")
            print(format_summary(result), flush=True)
            return 0
        from .viz.app import serve

        return serve(
            run, host=args.host, port=args.port, light=args.light, compare=args.compare, keep_pace=args.keep_pace
        )
    except AVSError as e:
        return _fail(str(e))
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # stdout's reader went away (e.g. `| head -1`): no traceback at exit either
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
