#!/usr/bin/env python3
"""Where each tick's time goes, how the work scales, and how long a user waits.

    python bench/run.py            # full run, a few minutes
    python bench/run.py --quick    # fewer repeats and shorter runs (CI smoke, < 1 min)
    python bench/run.py --json bench.json
    python bench/run.py --only stages,sweep   # parts: startup, stages, viser, demo, rtf, sweep,
                                              #   plants, mujoco, scaling, peer
    python bench/run.py --only peer --peer-python /work/mvtb-venv/bin/python

Plain Python, ``time.perf_counter`` and no extra service. Every stage is timed on the real
objects: a :class:`~avs_viz.sim.Simulation` is built, explores, tracks for a while, and
the inputs of the calls a tick makes are captured from it (images, tracker states,
controller states, joint values). Each stage then re-runs those captured calls, on fresh
copies where a call changes its object, so every sample is one real call on one real
tick's input. Calls per tick are counted on the running simulation, not assumed.

``startup`` copies the working tree (without byte-code caches, as a fresh clone is) and
launches ``python app.py`` from the copy: the seconds to the ready line, to the page
answering, and to the first live update a websocket client receives (the control loop
ticking). ``demo`` runs the demo in render vision with the compare arm and no client and
reads the control thread's own work per tick from its status. ``rtf`` also reports the
resident memory of headless runs. ``mujoco`` times the whole tick in the MuJoCo world
(``--world mujoco``; render and geometric vision, and render vision on the paper plant) and
its demo's control thread; without the ``mujoco`` extra it says how to install it.

Figures are wall-clock medians with the 10th-90th percentile spread. The machine may be
shared: the load average (and the kernel's CPU pressure, where available) is printed
before and after, so a reader can judge the figures.

``peer`` times a peer's controller step side by side with ours: Corke's Machine Vision
Toolbox ``IBVS.step`` (its canned four-point example, ``bench/mvtb_peer.py``) in a venv of its
own, run as a subprocess (the toolbox brings ``opencv-python``, which would replace our
headless OpenCV), against ``AVSController.step`` replayed on a geometric run's captured
observations, and the whole geometric tick. Without the peer's venv the part says how to make it.

The full run times the default Table 1 sweep (3 seeds x 20 s, geometric vision) on one
worker and on one worker per core; ``--quick`` runs it with 1 seed x 2 s and does not
judge the sweep's goal.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

#: The goals: (label, row key, limit, unit); a row's per-tick figure (else its median) must not exceed the limit.
GOALS = (
    ("launch to ready line, page and ticking loop <= 10 s", "startup/ticking", 10.0, "s"),
    ("estimation + control per tick <= 0.5 ms", "geometric/controller.step", 0.5, "ms"),
    ("whole tick, geometric vision <= 1.0 ms", "geometric/tick", 1.0, "ms"),
    ("whole tick, render vision <= 5 ms", "render/tick", 5.0, "ms"),
    ("default Table 1 sweep (geometric) on one core <= 40 s", "sweep/jobs=1", 40.0, "s"),
    ("resident memory of a headless run <= 120 MB", "rss/geometric", 120.0, "MB"),
    ("demo, render vision + compare, control thread per tick <= 10 ms", "demo/compare_tick", 10.0, "ms"),
    (
        "demo, paper plant, render vision + compare, control thread per tick <= 20 ms",
        "demo/paper/compare_tick",
        20.0,
        "ms",
    ),
    ("MuJoCo world, whole tick, render vision <= 25 ms", "mujoco/render/tick", 25.0, "ms"),
    ("MuJoCo world, whole tick, geometric vision <= 3 ms", "mujoco/geometric/tick", 3.0, "ms"),
    (
        "MuJoCo demo, render vision + compare, control thread per tick <= 33.3 ms (its 30 Hz period)",
        "mujoco/demo/compare_tick",
        1e3 / 30.0,
        "ms",
    ),
)


# ---------------------------------------------------------------------------- timing
@dataclass
class Row:
    """One line of the report."""

    key: str  # unique, e.g. "render/tracking"
    stage: str  # what a reader sees
    median: float  # [ms] (or [s] / [x] for throughput rows, see unit)
    p10: float
    p90: float
    n: int  # samples
    calls_per_tick: float | None = None
    unit: str = "ms"
    note: str = ""

    @property
    def per_tick(self) -> float | None:
        return None if self.calls_per_tick is None else self.median * self.calls_per_tick


def _stats(samples_s: list[float], scale: float = 1e3) -> tuple[float, float, float, int]:
    a = np.asarray(samples_s, dtype=float) * scale
    return float(np.median(a)), float(np.percentile(a, 10)), float(np.percentile(a, 90)), int(a.size)


def time_calls(fn: Callable, inputs: list, repeats: int, setup: Callable | None = None, warmup: int = 1) -> list[float]:
    """Seconds per call of ``fn(setup(x))`` (``setup`` untimed) over ``repeats`` passes of ``inputs``."""
    perf = time.perf_counter
    for x in inputs[:warmup]:
        fn(setup(x) if setup else x)
    out = []
    for _ in range(repeats):
        for x in inputs:
            arg = setup(x) if setup else x
            t0 = perf()
            fn(arg)
            out.append(perf() - t0)
    return out


def make_row(key: str, stage: str, samples_s: list[float], calls: float | None = None, note: str = "") -> Row:
    med, p10, p90, n = _stats(samples_s)
    return Row(key, stage, med, p10, p90, n, calls, "ms", note)


# ---------------------------------------------------------------------------- machine
def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cpu_pressure() -> str:
    try:
        return Path("/proc/pressure/cpu").read_text().splitlines()[0]
    except (OSError, IndexError):
        return "n/a"


def load_now() -> dict:
    la = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {"loadavg_1_5_15": [round(v, 2) for v in la], "cpu_pressure": _cpu_pressure()}


def machine_info() -> dict:
    import cv2

    info = {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "cores_usable": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "opencv_threads": cv2.getNumThreads(),
        "platform": platform.platform(),
    }
    for mod, name in (("scipy", "scipy"), ("pinocchio", "pinocchio"), ("viser", "viser")):
        try:
            info[name] = __import__(mod).__version__
        except Exception:  # a missing optional package is reported, not fatal
            info[name] = "n/a"
    return info


# ---------------------------------------------------------------------------- capture
class _Counter:
    """Counts (and optionally records) calls of one bound method, installed on the instance."""

    def __init__(self, obj, name: str, record: Callable | None = None):
        self.obj, self.name, self.record = obj, name, record
        self.calls = 0
        self.samples: list = []
        self._orig = getattr(obj, name)
        orig = self._orig

        def wrapper(*args, **kwargs):
            self.calls += 1
            if self.record is not None:
                self.samples.append(self.record(*args, **kwargs))
            return orig(*args, **kwargs)

        setattr(obj, name, wrapper)

    def remove(self) -> None:
        self.obj.__dict__.pop(self.name, None)


_WRAPPED = (
    "step",
    "update",
    "track",
    "render",
    "views",
    "fk",
    "_split",
    "split",
    "true_jacobian",
    "true_feature",
    "project",
    "measure",
)


def _clean_copy(obj):
    """A deep copy with the bench's wrappers stripped from the known objects inside."""
    c = copy.deepcopy(obj)
    stack, seen = [c], set()
    while stack:
        o = stack.pop()
        if id(o) in seen or not hasattr(o, "__dict__"):
            continue
        seen.add(id(o))
        for name in _WRAPPED:
            o.__dict__.pop(name, None)
        inside = [x for v in vars(o).values() for x in (v.values() if isinstance(v, dict) else (v,))]
        stack.extend(v for v in inside if hasattr(v, "__dict__") and type(v).__module__.startswith("avs_viz"))
    return c


def build_sim(vision: str, seed: int = 0, **world):
    from avs_viz.config import RunConfig
    from avs_viz.sim import Simulation

    changes = dict(vision=vision, **world)
    if changes.get("landmarks", 12) < 5:
        changes.setdefault("model", "paper")  # the projective model needs 5 landmarks
    run = RunConfig(duration=20.0, seed=seed).with_(**changes)
    sim = Simulation(run)
    sim.keep_records = False
    sim.explore(600)
    return sim


@dataclass
class Capture:
    """What one running simulation did over ``ticks`` ticks: call counts and inputs."""

    vision: str
    sim: object
    ticks: int
    counts: dict = field(default_factory=dict)
    controller_states: list = field(default_factory=list)  # (controller copy, obs)
    tracker_states: list = field(default_factory=list)  # (stereo tracker copy, gray)
    render_inputs: list = field(default_factory=list)  # (T_world_cam, markers)
    fk_inputs: list = field(default_factory=list)  # q


def capture(vision: str, ticks: int, warm: int = 15, seed: int = 0) -> Capture:
    """Run a simulation past exploration, then record ``ticks`` ticks' calls and inputs."""
    sim = build_sim(vision, seed)
    for _ in range(warm):
        sim.tick()
    cap = Capture(vision, sim, ticks)
    w, ctrl, vis = sim.world.truth, sim.controller, sim.world.vision
    counters = {
        "controller.step": _Counter(ctrl, "step", lambda obs: (_clean_copy(ctrl), obs)),
        "arm.fk": _Counter(w.arm, "fk", lambda q: np.array(q, dtype=float)),
        "world.true_jacobian": _Counter(w, "true_jacobian"),
        "world.true_feature": _Counter(w, "true_feature"),
        "world.project": _Counter(w, "project"),
        "vision.measure": _Counter(vis, "measure"),
    }
    if ctrl.config.mode == "extended":  # the VSTIF split, a part of the extended mode
        counters["controller._split"] = _Counter(ctrl.mode, "split")
    if ctrl.estimator is not None:
        counters["estimator.update"] = _Counter(ctrl.estimator, "update")
    if vision == "render":
        # RenderVision.measure asks the renderer for both cameras' views at once
        counters["renderer.views"] = _Counter(
            vis.renderer, "views", lambda Ts, markers=(): [(np.array(T), list(markers)) for T in Ts]
        )
        for side in ("left", "right"):
            trk = getattr(vis, side)
            # the image as the tracker gets it (in normal tracking only its search windows are drawn)
            counters[f"tracker.{side}"] = _Counter(
                trk, "track", lambda gray, full_image=None, _t=trk: (_clean_copy(_t), gray)
            )
            for inner in ("near", "wide", "full"):
                if hasattr(trk, inner):
                    counters[f"tracker.{side}.{inner}"] = _Counter(getattr(trk, inner), "track")
    try:
        for _ in range(ticks):
            sim.tick()
    finally:
        for c in counters.values():
            c.remove()
    cap.counts = {k: c.calls / ticks for k, c in counters.items()}
    cap.controller_states = counters["controller.step"].samples
    cap.fk_inputs = counters["arm.fk"].samples
    if vision == "render":
        cap.render_inputs = [pose for call in counters["renderer.views"].samples for pose in call]
        cap.tracker_states = counters["tracker.left"].samples + counters["tracker.right"].samples
    return cap


# ---------------------------------------------------------------------------- stages
def _controller_parts(cap: Capture):
    """Per captured tick: the split's outputs, as the controller computed them (untimed)."""
    parts = []
    for ctrl, obs in cap.controller_states:
        c = _clean_copy(ctrl)
        prev = c._prev
        if prev is None or c.estimator is None or c.phase != "track":
            continue
        sp = c._split(prev, obs) if hasattr(c, "_split") else None
        parts.append((ctrl, obs, prev, sp))
    return parts


def controller_rows(cap: Capture, repeats: int) -> list[Row]:
    """Estimation and control: the whole ``AVSController.step`` and its parts."""
    from avs_viz.controller import control

    v = cap.vision
    rows = []
    states = [s for s in cap.controller_states if s[0].phase == "track"]
    calls = cap.counts.get("controller.step", 1.0)
    rows.append(
        make_row(
            f"{v}/controller.step",
            "estimation + control (AVSController.step)",
            time_calls(lambda a: a[0].step(a[1]), states, repeats, setup=lambda s: (_clean_copy(s[0]), s[1])),
            calls,
        )
    )
    parts = _controller_parts(cap)
    if not parts:
        return rows
    if hasattr(parts[0][0], "_split"):
        rows.append(
            make_row(
                f"{v}/split",
                "  rectification + transition fit (VSTIF split)",
                time_calls(
                    lambda a: a[0]._split(a[1], a[2]), parts, repeats, setup=lambda p: (_clean_copy(p[0]), p[2], p[1])
                ),
                cap.counts.get("controller._split", 1.0),
            )
        )
    rect = parts[0][0].rectifier
    lm = [(p[2], p[1]) for p in parts]

    def _fit(a):
        from avs_viz.controller.vstif import fit_transition

        prev, obs = a
        ok = prev.landmarks_ok & obs.landmarks_ok
        q0 = rect.rectify(prev.landmarks_left[ok], prev.landmarks_right[ok])
        q1 = rect.rectify(obs.landmarks_left[ok], obs.landmarks_right[ok])
        return fit_transition(q0, q1, parts[0][0].config.model)

    rows.append(
        make_row(
            f"{v}/rectify+fit",
            "    for comparison: the public rectify 2x(L) + fit_transition (checked input), once",
            time_calls(_fit, lm, repeats),
            None,
        )
    )
    dxs = [
        (p[0].estimator, p[1].theta - p[2].theta, (p[3].dx_self_epipolar if p[3] is not None else p[1].x_o - p[2].x_o))
        for p in parts
    ]
    rows.append(
        make_row(
            f"{v}/jacobian",
            "  Jacobian update (RLS)",
            time_calls(
                lambda a: a[0].update(a[1], a[2]), dxs, repeats, setup=lambda d: (copy.deepcopy(d[0]), d[1], d[2])
            ),
            cap.counts.get("estimator.update", 1.0),
        )
    )
    flt = [(p[0].filter, p[3].dx_target) for p in parts if p[3] is not None]
    if flt:
        rows.append(
            make_row(
                f"{v}/ff_filter",
                "  target-motion Kalman filter",
                time_calls(lambda a: a[0].update(a[1]), flt, repeats, setup=lambda d: (copy.deepcopy(d[0]), d[1])),
                1.0,
            )
        )
    servo = [
        (
            p[0].config,
            p[0].estimator.J,
            p[0].x_od,
            p[1].x_o,
            p[1].theta,
            p[0].filter.velocity,
            p[0]._pending,
            p[0].theta_home,
        )
        for p in parts
    ]
    rows.append(
        make_row(
            f"{v}/control_law",
            "  control law (eq. 29, damped pinv from the eigh of J J^T)",
            time_calls(lambda a: control.servo_command(*a), servo, repeats),
            1.0,
        )
    )
    rows.append(
        make_row(
            f"{v}/pinv",
            "    damped_pinv alone",
            time_calls(lambda a: control.damped_pinv(a[1], a[0].damping), servo, repeats),
            1.0,
        )
    )
    return rows


def world_rows(cap: Capture, repeats: int) -> list[Row]:
    """The world's side of a tick: arm kinematics and the truth the metrics need."""
    v, w = cap.vision, cap.sim.world.truth
    rows = [
        make_row(
            f"{v}/fk",
            "arm forward kinematics (flange pose)",
            time_calls(w.arm.fk, cap.fk_inputs, repeats),
            cap.counts.get("arm.fk"),
        )
    ]
    k = max(1, len(cap.fk_inputs) // 20)
    rows.append(
        make_row(
            f"{v}/true_jacobian",
            "world truth: true_jacobian (metric)",
            time_calls(lambda _: w.true_jacobian(), [0] * k, repeats),
            cap.counts.get("world.true_jacobian"),
        )
    )
    rows.append(
        make_row(
            f"{v}/project",
            "world truth: project all marks",
            time_calls(lambda _: w.project(), [0] * (4 * k), repeats),
            cap.counts.get("world.project"),
        )
    )
    if v == "geometric":
        rows.append(
            make_row(
                f"{v}/measure",
                "geometric vision: measure (projection + noise)",
                time_calls(lambda _: cap.sim.world.vision.measure(), [0] * (4 * k), repeats),
                cap.counts.get("vision.measure"),
            )
        )
    return rows


def render_rows(cap: Capture, repeats: int) -> list[Row]:
    """Rendering both images and template tracking (render vision)."""
    from avs_viz.world.camera import inv_T

    vis = cap.sim.world.vision
    r = vis.renderer
    rng = np.random.default_rng(1)
    ins = cap.render_inputs
    pairs = [(ins[i], ins[i + 1]) for i in range(0, len(ins) - 1, 2)]
    rows = [
        make_row(
            "render/render2",
            "  rendering both whole grey images, one after the other",
            time_calls(lambda p: (r.render(p[0][0], p[0][1], rng), r.render(p[1][0], p[1][1], rng)), pairs, repeats),
            None,
        )
    ]
    # what a tick draws while every feature is found: the near search windows only
    size = (vis.world.camera.width, vis.world.camera.height)
    left = cap.tracker_states[: len(cap.tracker_states) // 2]
    windowed = [(r.views([T], m)[0], left[i][0].windows(size)) for i, (T, m) in enumerate(ins[::2]) if i < len(left)]
    if windowed:
        rows.append(
            make_row(
                "render/windows",
                "  drawing one image's search windows only (what a tick draws)",
                time_calls(lambda a: r.draw(a[0], 0, a[1]), windowed, repeats),
                None,
                note=f"{np.mean([len(w) for _, w in windowed]):.0f} windows, merged where they overlap",
            )
        )
    poses = [(inv_T(T), m) for T, m in ins]
    bg = time_calls(lambda p: r._render_background(p[0][:3, :3], p[0][:3, 3]), poses, repeats)
    rows.append(make_row("render/background", "    background warp (one image)", bg, None))
    imgs = [(r._render_background(T[:3, :3], T[:3, 3]), T, m) for T, m in poses]
    rows.append(
        make_row(
            "render/markers",
            "    markers (one image)",
            time_calls(lambda p: r._draw_markers(p[0], p[1][:3, :3], p[1][:3, 3], p[2]), imgs, repeats),
            None,
        )
    )
    rows.append(
        make_row(
            "render/noise",
            "    sensor noise (one image)",
            time_calls(lambda p: r.add_noise(p[0], rng), imgs, repeats),
            None,
        )
    )
    c = cap.counts
    tr = cap.tracker_states
    rows.append(
        make_row(
            "render/tracking",
            "  template tracking (one image, all features)",
            time_calls(lambda a: a[0].track(a[1]), tr, repeats, setup=lambda s: (_clean_copy(s[0]), s[1])),
            None,
            note=f"{len(tr[0][0].uv)} features; near tracker radius {tr[0][0].near.search_radius} px; "
            f"{c.get('tracker.left', 1.0) + c.get('tracker.right', 1.0):g} per tick",
        )
    )
    near = [(s[0].near, s[1], s[0].pred) for s in tr]
    per = time_calls(lambda a: a[0].track(a[1], a[2]), near, repeats, setup=lambda s: (copy.deepcopy(s[0]), s[1], s[2]))
    nf = len(tr[0][0].uv)
    rows.append(
        make_row("render/track_feature", "    one feature, one image (near search)", [t / nf for t in per], None)
    )
    wide_calls = c.get("tracker.left.wide", 0.0) + c.get("tracker.right.wide", 0.0)
    rows[-1].note = f"wide re-acquisition searches: {wide_calls:.2f} per tick"
    return rows


def measure_row(cap: Capture, repeats: int) -> Row:
    """Both cameras as a tick measures them, on the captured run's last state (run after the
    tick rows: the repeated measurements leave the world where it was)."""
    vis = cap.sim.world.vision
    how = "the right one on a second thread" if vis.camera_thread else "one after the other (one usable core)"
    n = max(1, cap.ticks // 2)
    return make_row(
        "render/measure",
        f"both cameras: render + track, {how}",
        time_calls(lambda _: vis.measure(), [0] * n, repeats),
        cap.counts.get("vision.measure", 1.0),
        note="RenderVision.measure on the captured run's last state",
    )


def tick_rows(cap: Capture, n_ticks: int) -> list[Row]:
    """The whole tick, continuing the captured simulation."""
    sim = cap.sim
    samples = time_calls(lambda _: sim.tick(), [0] * n_ticks, 1, warmup=2)
    return [make_row(f"{cap.vision}/tick", f"whole tick, {cap.vision} vision", samples, 1.0)]


# ---------------------------------------------------------------------------- peer
#: the environment variable naming the peer's python (Machine Vision Toolbox installed)
PEER_ENV = "AVS_MVTB_PYTHON"
#: where the peer's venv is looked for when neither --peer-python nor the variable names one
PEER_VENVS = (ROOT / ".mvtb-venv", ROOT.parent / "mvtb-venv")
PEER_HOWTO = (
    "python3 -m venv {venv} && {venv}/bin/pip install machinevision-toolbox-python roboticstoolbox-python\n"
    "then: python bench/run.py --only peer --peer-python {venv}/bin/python (or set {env})"
)


def peer_python(given: str | None = None) -> Path | None:
    """The peer's python: ``given``, else ``$AVS_MVTB_PYTHON``, else a venv of :data:`PEER_VENVS` that exists."""
    if given:
        return Path(given)
    if os.environ.get(PEER_ENV):
        return Path(os.environ[PEER_ENV])
    for venv in PEER_VENVS:
        if (venv / "bin" / "python").exists():
            return venv / "bin" / "python"
    return None


def run_peer(python: Path, steps: int, warmup: int) -> dict:
    """``bench/mvtb_peer.py`` in the peer's python: its JSON line (median, p10, p90 [ms], versions)."""
    import subprocess

    out = subprocess.run(
        [str(python), str(ROOT / "bench" / "mvtb_peer.py"), str(steps), str(warmup)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tempfile.gettempdir(),  # not the project's tree: the peer imports nothing of ours
    )
    if out.returncode != 0:
        raise RuntimeError(f"the peer's bench failed ({python}):\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def peer_rows(python: Path | None, steps: int, rounds: int, capture_ticks: int, repeats: int, log=print) -> list[Row]:
    """Our ``AVSController.step`` and the geometric tick against the peer's ``IBVS.step``, one run.

    Both are medians of many steps after a warm-up; ``rounds`` alternations (the peer, then
    ours) so that a change of the machine's load shows in both. Ours replays a geometric
    run's captured tracking ticks on fresh copies of the controller (as ``stages`` does).
    """
    if python is None or not python.exists():
        venv = PEER_VENVS[-1]
        how = PEER_HOWTO.format(venv=venv, env=PEER_ENV)
        log(f"peer: no Machine Vision Toolbox venv found; make one with\n  {how}")
        return []
    cap = capture("geometric", capture_ticks)
    states = [x for x in cap.controller_states if x[0].phase == "track"]
    peer, ours, info = [], [], {}
    for _ in range(rounds):
        info = run_peer(python, steps, warmup=max(50, steps // 10))
        peer.append(info)
        ours += time_calls(lambda a: a[0].step(a[1]), states, repeats, setup=lambda x: (_clean_copy(x[0]), x[1]))
    tick = time_calls(lambda _: cap.sim.tick(), [0] * max(capture_ticks, 100), 1, warmup=5)
    versions = ", ".join(f"{k} {v}" for k, v in info["versions"].items())
    p_med = statistics.median(r["median_ms"] for r in peer)
    p10 = statistics.median(r["p10_ms"] for r in peer)
    p90 = statistics.median(r["p90_ms"] for r in peer)
    n = sum(r["n"] for r in peer)
    rows = [
        Row(
            "peer/mvtb_ibvs.step",
            "Machine Vision Toolbox IBVS.step (canned 4-point example, its own venv)",
            p_med,
            p10,
            p90,
            n,
            note=f"{versions}; per round: " + ", ".join(f"{r['median_ms']:.3f}" for r in peer) + " ms",
        ),
        make_row("peer/avs.step", "AVSController.step, geometric run", ours),
        make_row("peer/geometric_tick", "whole tick, geometric vision", tick),
    ]
    for key, label in (("peer/avs.step", "AVSController.step"), ("peer/geometric_tick", "geometric tick")):
        r = next(x for x in rows if x.key == key)
        ratio = r.median / p_med
        rows.append(Row(f"{key}/ratio", f"{label} / IBVS.step (medians)", ratio, ratio, ratio, 1, unit="x"))
    return rows


# ---------------------------------------------------------------------------- viser
def viser_rows(repeats: int, ticks: int) -> list[Row]:
    """The demo's scene update with one client-free server (no browser attached)."""
    try:
        return _viser_demo_rows(repeats, ticks)
    except Exception as e:  # the demo's API is still moving: fall back to a representative update
        rows = _viser_representative_rows(repeats, ticks)
        for r in rows:
            r.note = f"representative update (DemoApp unavailable: {type(e).__name__}: {e})"[:160]
        return rows


def _viser_demo_rows(repeats: int, ticks: int) -> list[Row]:
    import contextlib
    import io

    from avs_viz.config import RunConfig
    from avs_viz.viz.app import DemoApp

    class _NoLoop(DemoApp):
        def _loop(self) -> None:  # the bench drives the ticks itself
            return

    run = RunConfig(duration=20.0).with_(vision="geometric")
    app = _NoLoop(run, host="127.0.0.1", port=0, light=True)
    with contextlib.redirect_stdout(io.StringIO()):
        app.start()
    try:
        sim = app.sim
        sim.explore()
        upd, img = [], []
        perf = time.perf_counter
        for i in range(repeats * ticks):
            rec = sim.tick()
            app._record(rec, None)
            app._ticks_total += 1
            t0 = perf()
            app._update_scene()
            upd.append(perf() - t0)
            if i % 3 == 0:
                t0 = perf()
                app._update_images()
                img.append(perf() - t0)
        from avs_viz.viz import app as viz

        hz = getattr(viz, "IMAGE_HZ", 10.0)
        return [
            make_row(
                "viser/scene",
                "viser scene update (DemoApp, no client)",
                upd,
                1.0,
                note="arm link frames, target, trail",
            ),
            make_row(
                "viser/images",
                f"viser images + overlays (DemoApp, {hz:g} Hz)",
                img,
                hz * run.controller.dt,
                note="geometric vision: rendered at half size for display",
            ),
        ]
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            app.stop()


def _viser_representative_rows(repeats: int, ticks: int) -> list[Row]:
    import contextlib
    import io

    import viser
    import viser.transforms as vtf

    from avs_viz.world.robot import Arm

    def _wxyz(R: np.ndarray) -> np.ndarray:
        return vtf.SO3.from_matrix(R).wxyz

    arm = Arm("panda")
    names = [arm.model.names[j] for j in range(1, arm.model.njoints)]
    with contextlib.redirect_stdout(io.StringIO()):  # the banner prints even with verbose=False
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        frames = [server.scene.add_frame(f"/arm/{n}", show_axes=False) for n in names]
        frames += [server.scene.add_frame(f"/extra/{i}", show_axes=False) for i in range(12 - len(frames))]
        pts = np.zeros((17, 3), np.float32)
        cloud = server.scene.add_point_cloud("/marks", pts, colors=(30, 120, 220), point_size=0.02)
        frus = [server.scene.add_camera_frustum(f"/cam{i}", fov=1.0, aspect=4 / 3, scale=0.1) for i in range(2)]
        rng = np.random.default_rng(0)
        qs = [rng.uniform(arm.lower, arm.upper) for _ in range(repeats * ticks)]
        perf = time.perf_counter
        out = []
        for q in qs:
            t0 = perf()
            Ts = arm.frame_poses(q, names)
            with server.atomic():
                for f, T in zip(frames, Ts + Ts[: len(frames) - len(Ts)]):
                    f.wxyz = _wxyz(T[:3, :3])
                    f.position = T[:3, 3]
                cloud.points = pts + q[0] * 1e-3
                for fr in frus:
                    fr.position = Ts[-1][:3, 3]
                    fr.wxyz = _wxyz(Ts[-1][:3, :3])
            out.append(perf() - t0)
        return [make_row("viser/scene", "viser scene update (12 frames + cloud + 2 frustums)", out, 1.0)]
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()


# ---------------------------------------------------------------------------- throughput
def realtime_rows(duration: float, repeats: int) -> list[Row]:
    """Headless real-time factor: simulated time over wall time of ``Simulation.run``."""
    from avs_viz.config import RunConfig
    from avs_viz.sim import Simulation

    rows = []
    for vision in ("geometric", "render"):
        rtf, walls = [], []
        for i in range(repeats):
            r = Simulation(RunConfig(duration=duration, seed=i).with_(vision=vision)).run()
            rtf.append(r.realtime_factor)
            walls.append(r.wall_s)
        med, p10, p90, n = _stats(rtf, scale=1.0)
        rows.append(
            Row(
                f"rtf/{vision}",
                f"headless real-time factor, {vision} vision",
                med,
                p10,
                p90,
                n,
                None,
                "x",
                note=f"{duration:g} s tracking + exploration per run; median wall {np.median(walls):.2f} s",
            )
        )
    return rows


def rss_rows(duration: float) -> list[Row]:
    """Resident memory at the end of a headless run, each in a fresh process (as a user runs it)."""
    import subprocess

    rows = []
    for vision in ("geometric", "render"):
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run.json"
            cmd = [
                sys.executable,
                str(ROOT / "app.py"),
                "--headless",
                "--vision",
                vision,
                "--duration",
                str(duration),
                "--json",
                str(out),
            ]
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
            if proc.returncode != 0:
                raise RuntimeError(f"headless run failed: {proc.stderr.strip()[-300:]}")
            r = json.loads(out.read_text())
        mb = r.get("rss_mb_end")
        mb = float("nan") if mb is None else float(mb)
        rows.append(
            Row(
                f"rss/{vision}",
                f"resident memory at the end of a headless run, {vision} vision",
                mb,
                mb,
                mb,
                1,
                None,
                "MB",
                note=f"{duration:g} s of tracking; at its start {r.get('rss_mb_start')} MB",
            )
        )
    return rows


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def startup_rows(repeats: int, timeout_s: float = 120.0) -> list[Row]:
    """Launch ``python app.py`` from a fresh copy of the working tree (no byte-code caches, as
    a fresh clone) and time the ready line, the page answering and the first live update."""
    import shutil
    import subprocess
    import threading
    import urllib.request

    ready, page, ticking = [], [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            tree = Path(tmp) / "avs-viz"
            shutil.copytree(
                ROOT,
                tree,
                ignore=shutil.ignore_patterns(".git", ".venv", "__pycache__", "*.pyc", "*.egg-info", "docs", "out"),
            )
            port = _free_port()
            env = dict(os.environ, PYTHONUNBUFFERED="1")
            t0 = time.perf_counter()
            proc = subprocess.Popen(
                [sys.executable, "app.py", "--port", str(port), "--light"],
                cwd=tree,
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
            try:
                lines: list[str] = []
                got_ready = threading.Event()

                def read(proc=proc, lines=lines, got_ready=got_ready):
                    for line in proc.stdout:
                        lines.append(line)
                        if "running at" in line:
                            got_ready.set()

                threading.Thread(target=read, daemon=True).start()
                if not got_ready.wait(timeout_s):
                    raise RuntimeError("the demo printed no ready line: " + "".join(lines)[-400:])
                ready.append(time.perf_counter() - t0)
                while True:
                    try:
                        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2) as resp:
                            if resp.status == 200:
                                break
                    except OSError:
                        time.sleep(0.02)
                    if time.perf_counter() - t0 > timeout_s:
                        raise RuntimeError("the page did not answer")
                page.append(time.perf_counter() - t0)
                ticking.append(_first_live_update(port, t0, timeout_s))
            finally:
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()

    def row(key, stage, v):
        med, p10, p90, n = _stats(v, scale=1.0)
        return Row(key, stage, med, p10, p90, n, None, "s")

    return [
        row("startup/ready", "launch to the ready line", ready),
        row("startup/page", "launch to the page answering", page),
        row("startup/ticking", "launch to a live update from the control loop (websocket client)", ticking),
    ]


def _first_live_update(port: int, t0: float, timeout_s: float, listen_s: float = 1.5) -> float:
    """Seconds from ``t0`` to the start of the live stream a websocket client receives: the
    first message after the last pause (> 0.2 s) in ``listen_s`` of listening, provided
    messages keep coming to the end (the control loop ticks and the scene follows it)."""
    import msgspec
    import viser
    from viser._messages import ViewerCameraMessage
    from websockets.sync.client import connect

    with connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:
        msg = ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0),
            position=(0.0, -3.0, 1.5),
            fov=1.0,
            near=0.01,
            far=100.0,
            image_height=800,
            image_width=1280,
            look_at=(1.0, 0.0, 0.7),
            up_direction=(0.0, 0.0, 1.0),
        )
        ws.send(msgspec.msgpack.encode(msg.as_serializable_dict()))
        start = time.perf_counter()
        times = []
        while time.perf_counter() - start < listen_s:
            try:
                ws.recv(timeout=max(0.01, listen_s - (time.perf_counter() - start)))
            except TimeoutError:
                break
            times.append(time.perf_counter())
    end = start + listen_s
    if not times or end - times[-1] > 0.2:
        raise RuntimeError("the demo's control loop sends no live updates")
    live = times[0]
    for before, after in zip(times, times[1:]):
        if after - before > 0.2:
            live = after
    return live - t0


def demo_rows(seconds: float) -> list[Row]:
    """The demo's control thread in render vision with the compare arm, no client: its own
    work per tick (``DemoApp.stats()``), read after ``seconds`` of running; on the ideal
    plant (``demo/...``) and on the paper plant (``demo/paper/...``, ``--plant paper``)."""
    from avs_viz.config import RunConfig
    from avs_viz.world.config import plant_preset

    run = RunConfig(duration=20.0).with_(vision="render")
    rows = _demo_rows(run, seconds, "demo")
    paper = _demo_rows(run.with_(**plant_preset("paper")), seconds, "demo/paper")
    for r in paper:
        r.stage = r.stage.replace("control thread", "paper plant: control thread", 1)
    return rows + paper


def _demo_rows(run, seconds: float, prefix: str) -> list[Row]:
    import contextlib
    import io

    from avs_viz.viz.app import DemoApp

    with contextlib.redirect_stdout(io.StringIO()):
        app = DemoApp(run, host="127.0.0.1", port=0, light=True, compare="conventional").start()
    try:
        time.sleep(seconds)
        st = app.stats()
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            app.stop()
    # the demo reports means over its recent ticks, not samples: one figure each
    tick = st["mean_tick_ms"]
    rows = [
        Row(
            f"{prefix}/compare_tick",
            "control thread work per tick (simulations + scene + images)",
            tick,
            tick,
            tick,
            int(st.get("ticks", 0)),
            1.0,
            "ms",
            note=f"loop rate {st.get('rate_hz', float('nan')):.1f} Hz, pace {st.get('pace', float('nan')):.2f}x real "
            f"time; {st.get('ticks', 0)} ticks in {seconds:g} s",
        )
    ]
    for key, label in (
        ("mean_sim_ms", "  simulations"),
        ("mean_scene_ms", "  scene state handed to the scene thread"),
        ("scene_draw_ms", "  for comparison: the scene drawn on its thread (last tick, not in the sum)"),
    ):
        if key in st:
            rows.append(Row(f"{prefix}/{key}", label, st[key], st[key], st[key], int(st.get("ticks", 0)), 1.0, "ms"))
    return rows


def _sweep_base(duration: float):
    from avs_viz import cli

    try:  # exactly what `python app.py --sweep --vision geometric` builds
        args = cli.build_parser().parse_args(["--sweep", "--vision", "geometric", "--duration", str(duration)])
        return cli.run_config_from_args(args)
    except (SystemExit, Exception):
        from avs_viz.config import RunConfig

        return RunConfig(duration=duration).with_(vision="geometric")


def sweep_rows(seeds: int, duration: float, jobs_list: list[int], speeds: tuple | None = None) -> list[Row]:
    """Wall time of the Table 1 sweep (``avs_viz.experiments.table1.run_sweep``), geometric vision."""
    from avs_viz.config import TABLE1_SPEEDS
    from avs_viz.experiments.table1 import run_sweep

    base = _sweep_base(duration)
    speeds = TABLE1_SPEEDS if speeds is None else tuple(speeds)
    rows = []
    for jobs in jobs_list:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            doc = run_sweep(base, Path(tmp), seeds=seeds, jobs=jobs, speeds=speeds)
            wall = time.perf_counter() - t0
        n_runs = len(doc.get("runs", []))
        failed = sum(1 for r in doc.get("runs", []) if r.get("error"))
        rows.append(
            Row(
                f"sweep/jobs={jobs}",
                f"Table 1 sweep, geometric, {jobs} worker{'s' if jobs > 1 else ''}",
                wall,
                wall,
                wall,
                1,
                None,
                "s",
                note=f"{n_runs} runs x {duration:g} s, {seeds} seed(s); "
                f"run_sweep's own wall {doc.get('wall_s', wall):.1f} s" + (f"; {failed} runs raised" if failed else ""),
            )
        )
    return rows


# ---------------------------------------------------------------------------- plants
#: The plant factors timed one at a time (``python bench/run.py --only plants``): the paper
#: preset's settings for each (``frame_drop``, 0 in the preset, at 0.1), then all of the preset.
PLANT_FACTORS = (
    ("ideal", {}),
    ("exposure", {"exposure_s": 1.0 / 60.0}),
    ("distortion", {"distortion_k1": -0.05}),
    ("frame drops", {"frame_drop": 0.1}),
    ("lag", {"servo_tau_s": 0.016, "accel_limit": 7.5, "plant_delay_s": 0.050}),
    ("paper", None),
)


def plant_rows(ticks: int, speed_mm_s: float = 900.0, block: int = 10) -> list[Row]:
    """The render-vision tick on the ideal plant, with each plant factor alone and on the paper
    plant (all of them), at ``speed_mm_s``: one simulation per plant, all built first, then
    ticked in turns of ``block`` ticks so that a change in the machine's load reaches all alike."""
    from avs_viz.world.config import plant_preset

    sims = []
    for name, changes in PLANT_FACTORS:
        world = plant_preset("paper") if changes is None else changes
        sim = build_sim("render", speed_mm_s=speed_mm_s, **world)
        for _ in range(5):
            sim.tick()
        sims.append((name, sim, []))
    perf, cpu_time = time.perf_counter, time.process_time
    cpu = {name: 0.0 for name, _, _ in sims}  # the process's CPU time (both camera threads) per plant [s]
    for _ in range(max(1, ticks // block)):
        for name, sim, samples in sims:
            c0 = cpu_time()
            for _ in range(block):
                t0 = perf()
                sim.tick()
                samples.append(perf() - t0)
            cpu[name] += cpu_time() - c0
    rows = []
    ideal_mean = float(np.mean(sims[0][2]))
    ideal_cpu = cpu["ideal"] / len(sims[0][2])
    for name, sim, samples in sims:
        mean = float(np.mean(samples))
        cpu_tick = cpu[name] / len(samples)
        what = {"ideal": "the ideal plant", "paper": "the paper plant (all together)"}.get(name, f"{name} alone")
        row = make_row(
            f"plant/{name.replace(' ', '_')}",
            f"render tick at {speed_mm_s:g} mm/s, {what}",
            samples,
            1.0,
            note=f"mean {1e3 * mean:.2f} ms ({mean / ideal_mean:.2f}x the ideal's), real-time factor "
            f"{sim.dt / mean:.2f}; CPU {1e3 * cpu_tick:.2f} ms per tick ({cpu_tick / ideal_cpu:.2f}x)",
        )
        rows.append(row)
        sim.world.close()
    return rows


# ---------------------------------------------------------------------------- MuJoCo
MUJOCO_HOWTO = 'pip install -e ".[mujoco]" (and Debian\'s libegl1 libgl1-mesa-dri for render vision)'


def mujoco_rows(ticks: int, demo_seconds: float, speed_mm_s: float = 900.0, log=print) -> list[Row]:
    """The MuJoCo world (``--world mujoco``): the whole tick (command, physics, both renders and
    the tracking, control) in render and geometric vision on the ideal plant and in render
    vision on the paper plant, each run past its exploration first; then the demo's control
    thread in render vision with the compare arm and no client. Without MuJoCo it says how to
    install it and gives no row."""
    import importlib.util

    if importlib.util.find_spec("mujoco") is None:
        log(f"mujoco: MuJoCo is not installed; {MUJOCO_HOWTO}")
        return []
    rows = []
    for key, vision, world in (
        ("render", "render", {}),
        ("geometric", "geometric", {}),
        ("paper/render", "render", {"plant": "paper"}),
    ):
        sim = build_sim(vision, speed_mm_s=speed_mm_s, world="mujoco", **world)
        try:
            samples = time_calls(lambda _, sim=sim: sim.tick(), [0] * ticks, 1, warmup=5)
        finally:
            sim.world.close()
        mean = float(np.mean(samples))
        rows.append(
            make_row(
                f"mujoco/{key}/tick",
                f"MuJoCo world, whole tick, {vision} vision" + (", paper plant" if world else ""),
                samples,
                1.0,
                note=f"mean {1e3 * mean:.2f} ms, real-time factor {sim.dt / mean:.2f}",
            )
        )
    from avs_viz.config import RunConfig

    demo = _demo_rows(RunConfig(duration=20.0).with_(vision="render", world="mujoco"), demo_seconds, "mujoco/demo")
    for r in demo:
        r.stage = r.stage.replace("control thread", "MuJoCo: control thread", 1)
    return rows + demo


# ---------------------------------------------------------------------------- scaling
def scaling_rows(landmarks: tuple, sizes: tuple, ticks: int, visions=("geometric", "render")) -> list[Row]:
    """Tick time against the number of landmarks and the image size."""
    rows = []
    for vision in visions:
        for L in landmarks:
            sim = build_sim(vision, landmarks=L)
            s = time_calls(lambda _, sim=sim: sim.tick(), [0] * ticks, 1, warmup=3)
            note = "paper 3x3 model (projective needs 5)" if L < 5 else ""
            rows.append(make_row(f"scale/{vision}/landmarks={L}", f"tick, {vision}, {L} landmarks", s, 1.0, note))
        for wpx, hpx in sizes:
            f = 324.0 * wpx / 640.0
            sim = build_sim(vision, width=wpx, height=hpx, focal_px=f)
            s = time_calls(lambda _, sim=sim: sim.tick(), [0] * ticks, 1, warmup=3)
            rows.append(
                make_row(f"scale/{vision}/size={wpx}x{hpx}", f"tick, {vision}, {wpx}x{hpx} (f = {f:g} px)", s, 1.0)
            )
    return rows


def lever_rows(cap: Capture, repeats: int, radii=(10, 20, 30)) -> list[Row]:
    """What-if rows for the two settings that dominate render mode (not used by the sim)."""
    from avs_viz.tracker import TemplateTracker, to_gray
    from avs_viz.world.render import SceneRenderer

    rows = []
    vis, w = cap.sim.world.vision, cap.sim.world.truth
    # whole images of the captured poses (the simulation draws only its search windows)
    full = [vis.renderer.render(T, m) for T, m in cap.render_inputs]
    gray0 = to_gray(full[0])
    uv0 = cap.tracker_states[0][0].uv
    for r in radii:
        t = TemplateTracker(search_radius=r)
        t.init(gray0, uv0)
        grays = [to_gray(im) for im in full[::2]]
        rows.append(
            make_row(
                f"lever/radius={r}",
                f"what-if: tracking one image, search radius {r} px",
                time_calls(lambda g, t=t: t.track(g, uv0), grays, repeats),
                2.0,
                note=f"{len(uv0)} features",
            )
        )
    markers = cap.render_inputs[0][1]
    for k, gray in ((1, False), (1, True), (2, True)):
        rr = SceneRenderer(
            w.camera,
            w.background_plane(),
            seed=0,
            image_noise_gray=w.config.image_noise_gray,
            background_downscale=k,
            gray=gray,
        )
        rng = np.random.default_rng(0)
        what = f"{'grey' if gray else 'colour (BGR)'}, background_downscale={k}"
        rows.append(
            make_row(
                f"lever/{'gray' if gray else 'bgr'}_bg_downscale={k}",
                f"what-if: render one image, {what}",
                time_calls(
                    lambda T, rr=rr, rng=rng: rr.render(T, markers, rng), [T for T, _ in cap.render_inputs], repeats
                ),
                2.0,
            )
        )
    return rows


# ---------------------------------------------------------------------------- report
@dataclass
class Settings:
    quick: bool
    capture_ticks: int
    repeats: int
    tick_samples: int
    rtf_duration: float
    rtf_repeats: int
    sweep_seeds: int
    sweep_duration: float
    scale_landmarks: tuple
    scale_sizes: tuple
    scale_ticks: int
    viser_ticks: int
    startup_repeats: int = 1
    demo_seconds: float = 10.0
    warm_ticks: int = 15  # tracking ticks before the capture starts
    sweep_speeds: tuple | None = None  # None: the six of Table 1
    sweep_jobs: tuple | None = None  # None: 1 and every core
    plant_ticks: int = 300  # render ticks timed per plant factor
    peer_steps: int = 3000  # the peer's timed steps per round
    peer_rounds: int = 2  # alternations of the peer's and our timing
    mujoco_ticks: int = 150  # MuJoCo-world ticks timed per vision

    @classmethod
    def make(cls, quick: bool) -> Settings:
        if quick:
            return cls(
                True,
                12,
                2,
                40,
                2.0,
                1,
                1,
                2.0,
                (3, 12, 50),
                ((320, 240), (640, 480)),
                10,
                10,
                startup_repeats=1,
                demo_seconds=4.0,
                plant_ticks=20,
                peer_steps=500,
                peer_rounds=1,
                mujoco_ticks=15,
            )
        return cls(
            False,
            60,
            5,
            300,
            20.0,
            3,
            3,
            20.0,
            (3, 6, 12, 25, 50),
            ((320, 240), (640, 480), (1280, 960)),
            60,
            60,
            startup_repeats=3,
            demo_seconds=15.0,
        )


def run_all(
    settings: Settings,
    parts=("startup", "stages", "viser", "demo", "rtf", "sweep", "plants", "mujoco", "scaling", "peer"),
    log=print,
    peer: str | None = None,
) -> dict:
    """Run the chosen parts; returns the report dict (machine, settings, rows, goals)."""
    t_start = time.perf_counter()
    report = {"machine": machine_info(), "load_before": load_now(), "settings": asdict(settings), "rows": []}
    rows: list[Row] = report["rows"]
    s = settings
    if "startup" in parts:
        log("launching the demo from a fresh copy of the working tree ...")
        rows += startup_rows(s.startup_repeats)
    if "stages" in parts:
        for vision in ("render", "geometric"):
            log(f"capturing {s.capture_ticks} ticks of a {vision}-vision run ...")
            cap = capture(vision, s.capture_ticks, warm=s.warm_ticks)
            first = len(rows)
            if vision == "render":
                rows += render_rows(cap, s.repeats)
            rows += controller_rows(cap, s.repeats)
            rows += world_rows(cap, s.repeats)
            rows += tick_rows(cap, s.tick_samples)
            if vision == "render":
                rows.insert(first, measure_row(cap, s.repeats))  # listed first, measured last
            if vision == "render":
                rows += lever_rows(cap, max(1, s.repeats // 2))
    if "viser" in parts:
        log("viser scene update ...")
        rows += viser_rows(max(1, s.repeats // 2), s.viser_ticks)
    if "demo" in parts:
        log("demo control thread, render vision with the compare arm ...")
        rows += demo_rows(s.demo_seconds)
    if "rtf" in parts:
        log("headless real-time factor and resident memory ...")
        rows += realtime_rows(s.rtf_duration, s.rtf_repeats)
        rows += rss_rows(s.rtf_duration)
    if "sweep" in parts:
        jobs = sorted({1, os.cpu_count() or 1}) if s.sweep_jobs is None else list(s.sweep_jobs)
        log(f"Table 1 sweep ({s.sweep_seeds} seed(s), {s.sweep_duration:g} s runs, jobs {jobs}) ...")
        rows += sweep_rows(s.sweep_seeds, s.sweep_duration, jobs, s.sweep_speeds)
    if "plants" in parts:
        log(f"render tick on each plant factor ({s.plant_ticks} ticks each) ...")
        rows += plant_rows(s.plant_ticks)
    if "mujoco" in parts:
        log(f"the MuJoCo world: ticks ({s.mujoco_ticks} each) and the demo's control thread ...")
        rows += mujoco_rows(s.mujoco_ticks, s.demo_seconds, log=log)
    if "scaling" in parts:
        log("scaling with landmarks and image size ...")
        rows += scaling_rows(s.scale_landmarks, s.scale_sizes, s.scale_ticks)
    if "peer" in parts:
        log("the controller step against Machine Vision Toolbox's IBVS.step ...")
        rows += peer_rows(peer_python(peer), s.peer_steps, s.peer_rounds, s.capture_ticks, max(s.repeats, 10), log=log)
    report["load_after"] = load_now()
    report["bench_wall_s"] = time.perf_counter() - t_start
    report["goals"] = check_goals(rows, s)
    report["rows"] = [asdict(r) | {"per_tick": r.per_tick} for r in rows]
    return report


def check_goals(rows: list[Row], s: Settings) -> list[dict]:
    by_key = {r.key: r for r in rows}
    out = []
    for label, key, limit, unit in GOALS:
        r = by_key.get(key)
        if r is None:
            continue
        value = r.per_tick if r.per_tick is not None else r.median
        met: bool | None = bool(value < limit)
        note = ""
        if key.startswith("sweep/") and ((s.sweep_seeds, s.sweep_duration) != (3, 20.0) or s.sweep_speeds is not None):
            met, note = None, f"not the default sweep: {s.sweep_seeds} seed(s) x {s.sweep_duration:g} s runs"
        out.append({"goal": label, "value": value, "limit": limit, "unit": unit, "met": met, "note": note})
    return out


def _fmt(v: float | None, unit: str = "ms") -> str:
    if v is None or not math.isfinite(v):
        return ""
    if unit == "x":
        return f"{v:.2f}x" if v < 10 else f"{v:.1f}x"
    if unit in ("s", "MB"):
        return f"{v:.1f} {unit}"
    return f"{v:.3f}" if v < 10 else f"{v:.1f}"


#: Report sections: key prefix -> heading.
SECTIONS = (
    ("render/", "Render vision (rendered images + template tracking): one tick"),
    ("geometric/", "Geometric vision (projection + noise): one tick"),
    ("startup/", "Start-up: launch to a served page and a ticking loop"),
    ("viser/", "Demo scene update (viser server, no client)"),
    ("demo/", "Demo control thread (render vision, compare arm on, no client)"),
    ("rss/", "Resident memory of a headless run"),
    ("rtf/", "Headless throughput"),
    ("sweep/", "Table 1 sweep wall time"),
    ("plant/", "Render vision on each plant: the cost of each plant factor"),
    ("scale/", "Scaling: tick time against landmarks and image size"),
    ("peer/", "The controller step against a peer (Machine Vision Toolbox IBVS.step), one run"),
    ("lever/", "What-if: the settings that dominate render mode (not what the simulation runs)"),
)


def markdown(report: dict) -> str:
    m, lb, la = report["machine"], report["load_before"], report["load_after"]
    lines = [
        f"Machine: {m['cpu']}, {m['cores']} cores ({m['cores_usable']} usable), Python {m['python']}, "
        f"numpy {m['numpy']}, "
        f"OpenCV {m['opencv']} ({m['opencv_threads']} threads), scipy {m['scipy']}, pinocchio {m['pinocchio']}, "
        f"viser {m['viser']}.",
        f"Load average (1/5/15 min) {lb['loadavg_1_5_15']} before, {la['loadavg_1_5_15']} after; "
        f"CPU pressure before: {lb['cpu_pressure']}.",
        f"Mode: {'quick' if report['settings']['quick'] else 'full'}; bench wall time {report['bench_wall_s']:.0f} s. "
        "Wall-clock medians with the 10th-90th percentile over n samples; 'per tick' = median x calls per tick "
        "(counted on the running simulation). Indented rows are parts of the row above.",
    ]
    rows = report["rows"]
    for prefix, heading in SECTIONS:
        sec = [r for r in rows if r["key"].startswith(prefix) and r["calls_per_tick"] != 0]
        if not sec:
            continue
        lines += [
            "",
            f"**{heading}**",
            "",
            "| stage | median | p10-p90 | calls/tick | per tick | n | note |",
            "| --- | ---: | ---: | ---: | ---: | ---: | --- |",
        ]
        for r in sec:
            unit = r["unit"]
            spread = "" if r["n"] < 2 else f"{_fmt(r['p10'], unit)}-{_fmt(r['p90'], unit)}"
            calls = "" if r["calls_per_tick"] is None else f"{r['calls_per_tick']:.2f}".rstrip("0").rstrip(".")
            depth = (len(r["stage"]) - len(r["stage"].lstrip(" "))) // 2
            stage = "&nbsp;&nbsp;" * (2 * depth) + r["stage"].lstrip(" ")
            med = _fmt(r["median"], unit) + (" ms" if unit == "ms" else "")
            per = _fmt(r["per_tick"], unit) + (" ms" if r["per_tick"] is not None else "")
            lines.append(f"| {stage} | {med} | {spread} | {calls} | {per} | {r['n']} | {r['note']} |")
    if report.get("goals"):
        lines += ["", "**Goals**", "", "| goal | measured | met |", "| --- | ---: | --- |"]
        for g in report["goals"]:
            val = f"{g['value']:.3f} ms" if g["unit"] == "ms" else f"{g['value']:.1f} {g['unit']}"
            met = {True: "yes", False: "no", None: "n/a"}[g["met"]]
            lines.append(f"| {g['goal']} | {val} | {met}{' (' + g['note'] + ')' if g['note'] else ''} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench/run.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer repeats and shorter runs (CI smoke test, < 1 min)")
    p.add_argument("--json", type=Path, metavar="FILE", help="also write the report as JSON")
    p.add_argument(
        "--only",
        default="startup,stages,viser,demo,rtf,sweep,plants,mujoco,scaling,peer",
        help="comma-separated parts to run (default: %(default)s)",
    )
    p.add_argument(
        "--peer-python",
        metavar="PATH",
        help=f"the python of a venv with machinevision-toolbox-python and roboticstoolbox-python "
        f"(default: ${PEER_ENV}, else {PEER_VENVS[0]} or {PEER_VENVS[1]} if it exists)",
    )
    args = p.parse_args(argv)
    parts = tuple(x.strip() for x in args.only.split(",") if x.strip())
    report = run_all(
        Settings.make(args.quick), parts, log=lambda msg: print(msg, file=sys.stderr, flush=True), peer=args.peer_python
    )
    print(markdown(report))
    if args.json:
        from avs_viz.jsonout import dumps

        args.json.write_text(dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
