"""Fault scenarios on the headless runner: what the user sees, what the arm does, recovery.

``python -m avs_viz.faults`` prints the README's fault table (render vision by default).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

from .config import RunConfig
from .sim import Simulation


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
    Fault("9 of 12 landmarks occluded for 2 s",
          dict(occlusions=tuple(("landmark", i, 3.0, 5.0) for i in range(9))), 3.0, 5.0, "usable landmarks"),
    Fault("landmark 3 moves at 300 mm/s", dict(moving_landmark=3, moving_landmark_start=3.0), 3.0, None,
          "rejected: not stationary"),
)


@dataclass
class FaultReport:
    name: str
    notices: list[str]
    max_speed_frac: float  # max |u_i| / velocity limit_i over the run
    finite: bool
    within_limits: bool
    baseline_px: float  # mean error before the fault
    peak_px: float  # max error from the fault on
    recovery_s: float | None  # after the fault ends, until the error is back near the baseline
    rejected_after_s: float | None  # moving landmark: time from its start to its rejection
    rejected: list[int]


def run_fault(fault: Fault, base: RunConfig) -> tuple[FaultReport, Simulation]:
    run = base.with_(**fault.changes)
    sim = Simulation(run)
    sim.keep_records = True
    sim.run()
    w = sim.world
    t0 = sim.exploration_ticks * sim.dt
    recs = [r for r in sim.records if r.phase == "track"]
    t = np.array([r.t - t0 for r in recs])
    err = np.array([r.error_px for r in recs])
    U = np.array([r.u for r in sim.records])
    vmax = w.arm.velocity_limit
    before = err[(t >= 1.0) & (t < fault.start)]
    baseline = float(before.mean()) if before.size else float("nan")
    after = t >= fault.start
    recovery = None
    if fault.end is not None:
        thresh = max(3.0, 3.0 * baseline)
        hold = int(round(0.5 / sim.dt))
        ok = err <= thresh
        for i in np.flatnonzero(t >= fault.end):
            if ok[i:i + hold].all() and i + hold <= len(ok):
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
    rep = FaultReport(
        name=fault.name, notices=notices,
        max_speed_frac=float(np.max(np.abs(U) / vmax)), finite=bool(np.isfinite(U).all()),
        within_limits=bool(all(np.all(r.theta >= w.arm.lower - 1e-9) and np.all(r.theta <= w.arm.upper + 1e-9)
                               for r in sim.records)),
        baseline_px=baseline, peak_px=float(err[after].max()) if after.any() else float("nan"),
        recovery_s=recovery, rejected_after_s=rejected_after,
        rejected=[int(i) for i in np.flatnonzero(sim.controller.rejected)] if sim.controller.rejected is not None else [],
    )
    return rep, sim


def markdown(reports: list[FaultReport], base: RunConfig) -> str:
    lines = [
        f"Measured with `python -m avs_viz.faults --vision {base.world.vision}` ({base.world.vision} vision, "
        f"{base.world.path} path at {base.world.speed_mm_s:g} mm/s, extended AVS, seed {base.seed}).",
        "",
        "| fault | what the user sees | what the arm does | error before / peak | recovery |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in reports:
        seen = "; ".join(r.notices) if r.notices else "nothing: tracking continues"
        arm = (f"max {100 * r.max_speed_frac:.0f}% of a joint's speed limit; commands finite: {r.finite}; "
               f"joints within limits: {r.within_limits}")
        if r.rejected_after_s is not None:
            rec = f"landmark rejected {r.rejected_after_s:.2f} s after it starts to move ({r.rejected_after_s * 30:.0f} ticks)"
        elif r.recovery_s is not None:
            rec = f"{r.recovery_s:.2f} s after the fault ends"
        else:
            rec = "not recovered"
        lines.append(f"| {r.name} | {seen} | {arm} | {r.baseline_px:.2f} / {r.peak_px:.1f} px | {rec} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m avs_viz.faults", description=__doc__.splitlines()[0])
    p.add_argument("--vision", choices=("render", "geometric"), default="render")
    p.add_argument("--speed", type=float, default=300.0)
    p.add_argument("--duration", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    base = RunConfig(duration=a.duration, seed=a.seed).with_(vision=a.vision, speed_mm_s=a.speed)
    reports = [run_fault(f, base)[0] for f in FAULTS]
    print(markdown(reports, base))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
