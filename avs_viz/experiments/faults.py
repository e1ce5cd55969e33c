"""Fault scenarios on the headless runner: what the user sees, what the arm does, recovery.

``python -m avs_viz.experiments.faults`` prints the README's fault table (render vision by default);
``--json FILE`` also writes the reports as strict JSON.

What the arm does is measured where it can go wrong: on the command that reaches the arm,
before the world's clamps (would ``theta + u T`` leave a joint's limits, is ``|u|`` above
its velocity limit), and on how often the controller's own guard had to scale or stop its
command. The joints themselves are always within their limits (the world clamps them),
so they prove nothing.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..config import RunConfig
from ..errors import AVSError, ConfigError
from ..jsonout import dumps, plain
from ..sim import Simulation


@dataclass(frozen=True)
class Fault:
    name: str
    changes: dict
    start: float  # [s of tracking time]
    end: float | None  # when the fault stops (None: it does not)
    expect: str  # what the user must be told


FAULTS = (
    Fault("target occluded for 1 s", dict(occlusions=(("target", 0, 3.0, 4.0),)), 3.0, 4.0, "target lost"),
    Fault("all landmarks occluded for 2 s", dict(occlusions=(("landmarks", 0, 3.0, 5.0),)), 3.0, 5.0, "no VSTIF"),
    Fault(
        "9 of 12 landmarks occluded for 2 s",
        dict(occlusions=tuple(("landmark", i, 3.0, 5.0) for i in range(9))),
        3.0,
        5.0,
        "usable landmarks",
    ),
    Fault(
        "landmark 3 moves at 300 mm/s",
        dict(moving_landmark=3, moving_landmark_start=3.0),
        3.0,
        None,
        "rejected: not stationary",
    ),
)


@dataclass
class FaultReport:
    name: str
    notices: list[str]
    ticks: int  # ticks of the run (exploration and tracking)
    max_speed_frac: float  # max |u_i| / velocity limit_i of the controller's commands over the run
    finite: bool  # every command finite
    past_limit_ticks: int  # ticks whose command would have moved a joint past its limit (the world stopped it)
    max_past_limit_rad: float  # how far past, at most [rad]
    over_speed_ticks: int  # ticks whose command was above a joint's velocity limit (the world clipped it)
    guard_clipped_ticks: int  # ticks the controller's guard scaled or stopped its command
    max_raw_speed_frac: float  # max |u_i| / velocity limit_i of the finite commands before the guard
    baseline_px: float  # mean error before the fault
    peak_px: float  # max error from the fault on
    recovery_s: float | None  # after the fault ends, until the error is back near the baseline
    rejected_after_s: float | None  # moving landmark: time from its start to its rejection
    rejected: list[int]

    def to_json(self) -> dict:
        """Strict JSON values (``None`` where a number does not apply)."""
        return plain(asdict(self))


def fault_simulation(fault: Fault, base: RunConfig) -> Simulation:
    """The simulation of ``base`` with ``fault`` injected, keeping every tick's record."""
    sim = Simulation(base.with_(**fault.changes))
    sim.keep_records = True
    return sim


def run_fault(fault: Fault, base: RunConfig) -> tuple[FaultReport, Simulation]:
    """Run ``base`` with ``fault`` injected; its report and the finished simulation."""
    sim = fault_simulation(fault, base)
    sim.run()
    return fault_report(fault, sim), sim


def fault_report(fault: Fault, sim: Simulation) -> FaultReport:
    """What the user was told, what the arm was commanded and how tracking recovered, from
    a finished run's records."""
    t0 = sim.exploration_ticks * sim.dt
    recs = [r for r in sim.records if r.phase == "track"]
    t = np.array([r.t - t0 for r in recs])
    err = np.array([r.error_px for r in recs])
    U = np.array([r.u for r in sim.records])
    vmax = sim.world.joint_limits().velocity  # the spec sheet: any world has one
    before = err[(t >= 1.0) & (t < fault.start)]
    baseline = float(before.mean()) if before.size else float("nan")
    after = t >= fault.start
    recovery = None
    if fault.end is not None:
        thresh = max(3.0, 3.0 * baseline)
        hold = int(round(0.5 / sim.dt))
        ok = err <= thresh
        for i in np.flatnonzero(t >= fault.end):
            if ok[i : i + hold].all() and i + hold <= len(ok):
                recovery = float(t[i] - fault.end)
                break
    rejected_after = None
    if "moving_landmark" in fault.changes:
        for r in recs:
            if "rejected" in r.notice:
                rejected_after = float(r.t - t0 - fault.start)
                break
    notices = []
    for r in recs:
        if r.notice and r.notice not in notices:
            notices.append(r.notice)
    excess = np.array([r.limit_excess_rad for r in sim.records])
    raw = np.array([r.u_raw for r in sim.records if r.u_raw is not None and np.isfinite(r.u_raw).all()])
    rejected = sim.controller.rejected
    return FaultReport(
        name=fault.name,
        notices=notices,
        ticks=len(sim.records),
        max_speed_frac=float(np.max(np.abs(U) / vmax)),
        finite=bool(np.isfinite(U).all()),
        past_limit_ticks=int(np.count_nonzero(excess > 0.0)),
        max_past_limit_rad=float(excess.max(initial=0.0)),
        over_speed_ticks=int(sum(r.speed_frac > 1.0 for r in sim.records)),
        guard_clipped_ticks=int(sum(r.guard_clipped for r in sim.records)),
        max_raw_speed_frac=float(np.max(np.abs(raw) / vmax)) if raw.size else float("nan"),
        baseline_px=baseline,
        peak_px=float(err[after].max()) if after.any() else float("nan"),
        recovery_s=recovery,
        rejected_after_s=rejected_after,
        rejected=[int(i) for i in np.flatnonzero(rejected)] if rejected is not None else [],
    )


def _px(v: float, digits: int) -> str:
    return f"{v:.{digits}f}" if math.isfinite(v) else "n/a"


def markdown(reports: list[FaultReport], base: RunConfig) -> str:
    lines = [
        f"Measured with `python -m avs_viz.experiments.faults --vision {base.world.vision}` "
        f"({base.world.vision} vision, "
        f"{base.world.path} path at {base.world.speed_mm_s:g} mm/s, extended AVS, seed {base.seed}).",
        "",
        "| fault | what the user sees | what the arm does | error before / peak | recovery |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in reports:
        seen = "; ".join(r.notices) if r.notices else "nothing: tracking continues"
        arm = (
            f"max {100 * r.max_speed_frac:.0f}% of a joint's speed limit; commands finite: {r.finite}; "
            f"commands past a joint limit: {r.past_limit_ticks} ticks, above a speed limit: {r.over_speed_ticks}; "
            f"guard clipped {r.guard_clipped_ticks} of {r.ticks} ticks (before it: max "
            f"{_px(100 * r.max_raw_speed_frac, 0)}%)"
        )
        if r.rejected_after_s is not None:
            rec = (
                f"landmark rejected {r.rejected_after_s:.2f} s after it starts to move "
                f"({r.rejected_after_s / base.controller.dt:.0f} ticks)"
            )
        elif r.recovery_s is not None:
            rec = f"{r.recovery_s:.2f} s after the fault ends"
        else:
            rec = "not recovered"
        lines.append(f"| {r.name} | {seen} | {arm} | {_px(r.baseline_px, 2)} / {_px(r.peak_px, 1)} px | {rec} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m avs_viz.experiments.faults", description=__doc__.splitlines()[0])
    p.add_argument("--vision", choices=("render", "geometric"), default="render")
    p.add_argument("--speed", type=float, default=300.0)
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, metavar="FILE", help="also write the reports as JSON")
    a = p.parse_args(argv)
    try:
        base = RunConfig(duration=a.duration, seed=a.seed).with_(vision=a.vision, speed_mm_s=a.speed)
        if a.json is not None and not a.json.parent.is_dir():
            raise ConfigError(f"folder of --json does not exist: {a.json.parent}")
        reports = [run_fault(f, base)[0] for f in FAULTS]
    except AVSError as e:
        print(f"{p.prog}: error: {e}", file=sys.stderr)
        return 2
    print(markdown(reports, base))
    if a.json is not None:
        a.json.write_text(
            dumps(
                {
                    "settings": {"vision": a.vision, "speed_mm_s": a.speed, "duration_s": a.duration, "seed": a.seed},
                    "faults": [r.to_json() for r in reports],
                }
            )
            + "\n"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
