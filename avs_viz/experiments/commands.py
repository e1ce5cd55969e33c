"""The command line's study branch: ``--study``, ``--report`` and ``--rerun``."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import ConfigError
from ..jsonout import dumps
from ..sim import format_summary
from .engine import need_distributed, rerun, run_study
from .report import report_from_dir
from .rows import RUNS_FILE
from .studyfile import load_study


def cli_main(args, given: dict) -> int:
    """The command line's study branch: ``--study FILE --out DIR [--jobs N] [--scheduler ADDRESS]``,
    ``--report`` (re-render from the rows), ``--rerun KEY`` (one row alone, with ``--trace``).
    Bad input raises ConfigError (the command line exits 2)."""
    if args.headless or args.sweep:
        raise ConfigError("--study, --report and --rerun do not go with --headless or --sweep")
    if args.out is None:
        raise ConfigError("--study, --report and --rerun need --out DIR")
    given = [k for k, v in given.items() if not (k == "seed" and v == 0)]
    if given and args.rerun is None:
        names = ", ".join(k if "." in k else "--" + k.replace("_", "-") for k in given)
        raise ConfigError(
            f"scenario flags ({names}) do not go with --study or --report: put them in the study's [base]"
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
