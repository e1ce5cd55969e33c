"""Command line: the live demo (default), ``--headless`` runs and the ``--sweep`` of Table 1.

Bad values exit with status 2 and a one-line message, never a traceback. ``--scene`` loads
the set-up from a TOML file (``avs_viz.scene``); a flag given explicitly overrides it, so
the flags of scene fields default to ``None`` and are resolved after the scene.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from .config import (
    ARMS,
    ESTIMATORS,
    MODELS,
    MODES,
    PATHS,
    PLANTS,
    VISIONS,
    ControllerConfig,
    RunConfig,
    WorldConfig,
    parse_occlusion,
    plant_preset,
)
from .errors import AVSError, ConfigError
from .jsonout import dumps

_W = WorldConfig()
_C = ControllerConfig()


def _number(kind):
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {'whole ' if kind is int else ''}number") from None
        if isinstance(v, float) and not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        return v

    return parse


def _number_or_inf(text: str) -> float:
    """A number, or ``inf`` (none: no bound, an instant reversal)."""
    if text.strip().lower() in ("inf", "infinity", "none"):
        return math.inf
    return _number(float)(text)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="app.py",
        description="Adaptive binocular visual servoing of an unknown moving target: live browser demo (default), "
        "headless runs (--headless) and the paper's Table 1 (--sweep).",
    )
    what = p.add_mutually_exclusive_group()
    what.add_argument(
        "--headless", action="store_true", help="run one simulation without a browser and print a summary"
    )
    what.add_argument("--sweep", action="store_true", help="reproduce Table 1: six speeds x seeds x four controllers")

    s = p.add_argument_group("scenario (headless, sweep and the demo's initial state)")
    s.add_argument(
        "--scene",
        metavar="NAME|FILE",
        default=None,
        help="the set-up (arm, rig, marks, target distance): a preset of assets/scenes/ (default, paper) "
        "or a TOML file (a path with a suffix or a slash); explicit flags override it "
        "(default: the default scene)",
    )
    s.add_argument(
        "--mode", choices=MODES, default=_C.mode, help="conventional AVS or extended AVS (default %(default)s)"
    )
    s.add_argument(
        "--speed",
        type=_number(float),
        default=_W.speed_mm_s,
        metavar="MM_PER_S",
        help="target speed [mm/s] (default %(default)s)",
    )
    s.add_argument(
        "--duration", type=_number(float), default=20.0, metavar="S", help="tracking time [s] (default %(default)s)"
    )
    s.add_argument(
        "--seed", type=_number(int), default=0, metavar="N", help="seed of every random choice (default %(default)s)"
    )
    s.add_argument("--model", choices=MODELS, default=_C.model, help="VSTIF transition model (default %(default)s)")
    s.add_argument(
        "--landmarks",
        type=_number(int),
        default=None,
        metavar="N",
        help=f"stationary landmarks (default {_W.landmarks}, or the scene's)",
    )
    s.add_argument(
        "--vision",
        choices=VISIONS,
        default=_W.vision,
        help="rendered images + template tracking, or projection + noise (default %(default)s)",
    )
    s.add_argument(
        "--noise",
        type=_number(float),
        default=None,
        metavar="PX",
        help="Gaussian noise on every measured pixel coordinate [px] (default 0.3 geometric, 0 render)",
    )
    s.add_argument(
        "--latency",
        type=_number(int),
        default=_C.latency_ticks,
        metavar="N",
        help="ticks from image to command (default %(default)s)",
    )
    s.add_argument("--path", choices=PATHS, default=_W.path, help="target path (default %(default)s)")
    s.add_argument("--arm", choices=ARMS, default=None, help=f"robot arm (default {_W.arm}, or the scene's)")
    s.add_argument(
        "--gain", type=_number(float), default=_C.gain, metavar="K", help="feedback gain K [1/s] (default %(default)s)"
    )
    s.add_argument("--rho", type=_number(float), default=_C.rho, help="RLS forgetting factor (default %(default)s)")
    s.add_argument(
        "--occlude",
        action="append",
        default=[],
        metavar="WHAT:T0-T1",
        help="inject an occlusion: target, landmarks (all) or landmarkN hidden from T0 to T1 s of "
        "tracking time; repeatable (e.g. --occlude target:3-4 --occlude landmark2:5-9)",
    )
    s.add_argument(
        "--moving-landmark",
        metavar="I[@T0]",
        default=None,
        help="fault: landmark I is not stationary, moving at 300 mm/s from T0 s (default 2) on",
    )
    s.add_argument(
        "--estimator", choices=ESTIMATORS, default=_C.estimator, help="Jacobian estimator (default %(default)s)"
    )

    h = p.add_argument_group(
        "hardware (the plant of real hardware, docs/hardware.md; the controller is told none of "
        "it; a flag given explicitly overrides the --plant preset)"
    )
    h.add_argument(
        "--plant",
        choices=PLANTS,
        default=None,
        help="preset of the settings below: ideal (today's world, exactly) or paper (a 30 Hz PA10-class "
        "set-up; docs/hardware.md gives each value's source) (default ideal)",
    )
    h.add_argument(
        "--servo-lag",
        type=_number(float),
        default=None,
        metavar="MS",
        help="time constant of each joint's first-order velocity lag [ms] (ideal 0)",
    )
    h.add_argument(
        "--accel-limit",
        type=_number_or_inf,
        default=None,
        metavar="RAD_S2",
        help="bound on each joint's acceleration [rad/s^2]; inf: none (ideal inf)",
    )
    h.add_argument(
        "--plant-delay",
        type=_number(float),
        default=None,
        metavar="MS",
        help="true time from an image's exposure to its command taking effect [ms], not whole ticks "
        "(default: --latency ticks; --latency is then only what the controller assumes)",
    )
    h.add_argument(
        "--exposure",
        type=_number(float),
        default=None,
        metavar="MS",
        help="exposure time [ms]: motion blur in rendered images, the exposure's midpoint in geometric "
        "vision (ideal 0)",
    )
    h.add_argument(
        "--distortion",
        type=_number(float),
        default=None,
        metavar="K1",
        help="radial lens distortion k1 of both cameras on normalised coordinates (OpenCV's model; "
        "negative: barrel) (ideal 0)",
    )
    h.add_argument(
        "--target-accel",
        type=_number_or_inf,
        default=None,
        metavar="M_S2",
        help="the line path's reversals at this acceleration [m/s^2]; --speed is then the cruise speed "
        "between them; inf: instant (ideal inf)",
    )
    h.add_argument(
        "--frame-drop",
        type=_number(float),
        default=None,
        metavar="P",
        help="probability that an image pair is lost (the tracker and the controller see nothing that tick) (ideal 0)",
    )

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
        "--compare",
        nargs="?",
        const=True,
        default=None,
        choices=MODES,
        metavar="MODE",
        help="start with a second, translucent arm running MODE on the same target (a bare --compare: the other mode)",
    )
    return p


def _moving_landmark(text: str | None) -> tuple[int | None, float]:
    if text is None:
        return None, WorldConfig.moving_landmark_start
    idx, _, t0 = text.partition("@")
    try:
        return int(idx), float(t0) if t0 else WorldConfig.moving_landmark_start
    except ValueError:
        raise ConfigError(f"bad --moving-landmark {text!r}: expected I or I@T0, e.g. 3 or 3@2.5") from None


#: Flags of scene fields: ``None`` unless given, then they override the scene.
_SCENE_FLAGS = {"arm": "arm", "landmarks": "landmarks"}

#: Hardware flags: ``None`` unless given, then they override the ``--plant`` preset; the
#: world field each sets and its factor from the flag's unit to the field's (ms to s).
_PLANT_FLAGS = {
    "servo_lag": ("servo_tau_s", 1e-3),
    "accel_limit": ("accel_limit", 1.0),
    "plant_delay": ("plant_delay_s", 1e-3),
    "exposure": ("exposure_s", 1e-3),
    "distortion": ("distortion_k1", 1.0),
    "target_accel": ("target_accel", 1.0),
    "frame_drop": ("frame_drop", 1.0),
}


def plant_from_args(args: argparse.Namespace) -> dict:
    """The world's plant fields: the ``--plant`` preset with the hardware flags given on top (in seconds)."""
    fields = plant_preset(getattr(args, "plant", None) or "ideal")
    for flag, (name, unit) in _PLANT_FLAGS.items():
        value = getattr(args, flag, None)
        if value is not None:
            fields[name] = value * unit if math.isfinite(value) else value
    return fields


def run_config_from_args(args: argparse.Namespace) -> RunConfig:
    """Build (and validate) the run configuration; raises ConfigError on bad values.

    The world is the scene (``--scene``, else WorldConfig's defaults) with the flags given
    explicitly on top."""
    from .scene import load_scene

    scene = load_scene(args.scene) if args.scene is not None else {}
    scene.update(
        {field: getattr(args, flag) for flag, field in _SCENE_FLAGS.items() if getattr(args, flag) is not None}
    )
    moving, moving_t0 = _moving_landmark(args.moving_landmark)
    world = WorldConfig(
        **scene,
        speed_mm_s=args.speed,
        vision=args.vision,
        noise_px=args.noise,
        path=args.path,
        occlusions=tuple(parse_occlusion(o) for o in args.occlude),
        moving_landmark=moving,
        moving_landmark_start=moving_t0,
        **plant_from_args(args),
    )
    ctrl = ControllerConfig(
        mode=args.mode,
        model=args.model,
        gain=args.gain,
        rho=args.rho,
        latency_ticks=args.latency,
        estimator=args.estimator,
    )
    return RunConfig(world=world, controller=ctrl, duration=args.duration, seed=args.seed)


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


def _num(v: float, fmt: str) -> str:
    """``v`` formatted, or ``n/a`` where it does not apply (NaN: e.g. the VSTIF of a conventional run)."""
    return format(v, fmt) if math.isfinite(v) else "n/a"


def format_summary(r) -> str:
    lines = [
        f"{r.mode} AVS, {r.model} model, {r.landmarks} landmarks, {r.vision} vision, "
        f"{r.path} path at {r.speed_mm_s:g} mm/s, latency {r.latency}, seed {r.seed}",
        f"  mean error {_num(r.mean_error_px, '.2f')} px, max {_num(r.max_error_px, '.2f')} px "
        "(left image, after settling)" + ("  TARGET LOST" if r.lost else ""),
        f"  VSTIF error {_num(r.vstif_error_px, '.3f')} px, Jacobian rel. error {_num(r.jacobian_rel_error, '.3f')}, "
        f"tracker error {_num(r.tracker_error_px, '.3f')} px",
        f"  {r.steps} steps in {r.wall_s:.2f} s wall ({r.realtime_factor:.1f}x real time)",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        run = run_config_from_args(args)
        if args.port is not None and not 0 <= args.port <= 65535:
            return _fail(f"port must be in 0..65535, got {args.port}")
        if args.study is not None or args.report or args.rerun is not None:
            from .study import cli_main

            return cli_main(args)
        if args.sweep:
            if args.out is None:
                return _fail("--sweep needs --out DIR")
            if not 1 <= args.seeds <= 100:
                return _fail(f"--seeds must be from 1 to 100, got {args.seeds}")
            if args.jobs < 0:
                return _fail(f"--jobs must be >= 0, got {args.jobs}")
            from .study import need_distributed, settings_from_args
            from .sweep import run_sweep

            if args.scheduler is not None:
                need_distributed()
            run_sweep(
                settings_from_args(args),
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
                from .study import record_trace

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

        return serve(run, host=args.host, port=args.port, light=args.light, compare=args.compare)
    except AVSError as e:
        return _fail(str(e))
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # stdout's reader went away (e.g. `| head -1`): no traceback at exit either
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
