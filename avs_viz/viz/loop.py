"""The demo's control loop: life cycle, control thread, request queue and status (as mjlab's
``viewer/base.py``). No viser here: the viewer (:class:`avs_viz.viz.app.DemoApp`) fills in
the ``_view_*`` hooks.

One control thread owns every :class:`~avs_viz.sim.Simulation` and ticks it at real time
(``T = run.controller.dt``, 30 Hz). A compared simulation runs in a child process
(:class:`~avs_viz.viz.remote.RemoteSimulation`, ticking while the main one ticks here; a
failed child is a notice and the compare goes off), or with ``compare_in_process`` on a
worker thread. GUI callbacks run on viser's thread pool and never touch
simulation state: they put requests into a queue that :meth:`ControlLoop.tick` drains at its
top, so a setting changed in the browser acts on the next tick. :meth:`ControlLoop.run` is
``tick()`` at real time, closed in ``finally``; tests call ``tick()`` themselves.

The GUI always shows what runs. A request is checked before anything changes; a refused one
(an empty or non-numeric box, a value out of range, a model the landmarks do not allow, a
reset or compare whose new simulation cannot start) changes nothing and leaves a one-line
notice in the status line; after every drained batch the viewer puts every widget to the
applied value. A reset or compare builds its new simulations first and swaps them in only
once they started. The project's own errors (:class:`~avs_viz.errors.AVSError`) are notices;
an unexpected exception is a fault: printed with its traceback, shown, the loop paused.

One concept (and over 500 lines for it): the loop, its queue and what it drains are one piece
of state that one thread owns; the widget values it checks are ``viz.widgets``'.
"""

from __future__ import annotations

import math
import queue
import sys
import threading
import time
import traceback
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from ..config import MODES, RunConfig
from ..errors import AVSError, ConfigError
from ..sim import Simulation
from .remote import CompareProcessError, RemoteSimulation
from .widgets import WIDGETS, Widget

PLOT_WINDOW_S = 20.0  # [s] history shown in the plots
TRAIL_S = 2.0  # [s] length of the target's trail
IMAGE_HZ = 10.0  # camera images (GUI and frustums)
MIN_IMAGE_HZ = 1.0  # the least the images drop to with keep_pace
PLOT_HZ = 4.0
STATUS_HZ = 4.0
NOTICE_S = 8.0  # [s] a notice stays this long in the status line
BEHIND_PACE = 0.95  # the status line says the pace when the simulation runs slower than this x real time
COMPARE_OFF = "off"

_SETTINGS = {s.name: s for s in WIDGETS}


def compare_choices(mode: str) -> tuple[str, ...]:
    """What the "Compare with" dropdown offers beside main mode ``mode``: off, or any other mode."""
    return (COMPARE_OFF, *(m for m in MODES if m != mode))


def compare_mode_of(mode: str, compare) -> str | None:
    """The compared mode asked for by ``compare`` (``None``/``False``/``"off"``: none; ``True``:
    the first other mode; or a mode name) beside main mode ``mode``. Raises ``ConfigError``."""
    if compare is None or compare is False or compare == COMPARE_OFF:
        return None
    others = compare_choices(mode)[1:]
    if compare is True:
        if not others:
            raise ConfigError("there is no other mode to compare with")
        return others[0]
    if compare not in others:
        raise ConfigError(f"cannot compare {mode} with {compare!r}; choose one of {', '.join(compare_choices(mode))}")
    return compare


def live_value(run: RunConfig, name: str):
    """The value live setting ``name`` has in ``run`` (the effective pixel noise for ``noise_px``)."""
    if name == "noise_px":
        return run.world.pixel_noise
    owner = run.world if _SETTINGS[name].side == "world" else run.controller
    return getattr(owner, name)


def coerce(setting: Widget, value):
    """A widget's value as the setting's type, or ``ConfigError`` with a one-line reason.

    Numbers may come as text (a typed box): empty or non-numeric text is refused here; the
    range is the configuration's own check (``RunConfig.with_``).
    """
    if setting.choices:
        if not isinstance(value, str) or value not in setting.choices:
            raise ConfigError(f"choose one of {', '.join(setting.choices)}, got {value!r}")
        return value
    if isinstance(value, str):
        text = value.strip()
        if not text:
            raise ConfigError("the box is empty; enter a number")
        try:
            value = float(text)
        except ValueError:
            raise ConfigError(f"{value!r} is not a number") from None
    if value is None:
        raise ConfigError("the box is empty; enter a number")
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{value!r} is not a number")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{value!r} is not a finite number")
    if setting.integer:
        if value != round(value):
            raise ConfigError(f"{value:g} is not a whole number")
        return int(round(value))
    return value


class ControlLoop:
    """Life cycle, control thread and request queue of the demo; the viewer subclasses it.

    Args:
        run: the run's initial configuration (live settings change from there).
        compare: the mode of a second simulation run side by side on the same target
            (``None`` for none, ``True`` for the other mode, or a mode name).
        compare_in_process: tick the compared simulation on a worker thread of this
            process (the fallback; tests) instead of in a child process
            (:class:`~avs_viz.viz.remote.RemoteSimulation`, the default: the two
            simulations' Python then runs on two cores at once). Also an attribute, read
            whenever a compared simulation is built.

    ``start()`` builds the simulation(s) (a bad configuration raises here), the view, and the
    control thread; ``stop()`` ends them. ``request()`` is the one way in, from any thread;
    ``applied_settings()``, ``stats()`` and ``status_text()`` are thread-safe snapshots of
    what the control thread runs.
    """

    def __init__(
        self,
        run: RunConfig,
        compare: bool | str | None = None,
        compare_in_process: bool = False,
        keep_pace: bool = False,
    ):
        self.initial_run = run
        self.keep_pace = bool(keep_pace)
        self.compare_in_process = bool(compare_in_process)
        self._compare_initial = compare_mode_of(run.controller.mode, compare)
        self.dt = float(run.controller.dt)
        self._requests: queue.SimpleQueue = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._pool: ThreadPoolExecutor | None = None  # ticks the compared simulation beside the main one
        self._closed = False
        self._applied: dict[str, Any] = {}
        self._stats: dict[str, Any] = {
            "ticks": 0,
            "rate_hz": 0.0,
            "mean_tick_ms": 0.0,
            "mean_sim_ms": 0.0,
            "mean_scene_ms": 0.0,
            "mean_image_ms": 0.0,
            "fault": None,
            "running": False,
        }
        self._status = ""
        # control-thread state (touched by the control thread only, once started)
        self.sim: Simulation | None = None
        self.sim2: Simulation | RemoteSimulation | None = None
        self.rays = False
        self._running = True
        self._step_once = False
        self._fault: str | None = None
        self._notice, self._notice_until = "", 0.0
        self._batches = self._notice_batch = 0  # drained batches; the batch the notice is from
        self._resync: set[str] = set()  # folders whose boxes are re-sent to the browser
        self.history: deque = deque(maxlen=int(round(PLOT_WINDOW_S / self.dt)))  # rows: t, then (err, VSTIF, J) per sim
        self.trail: deque = deque(maxlen=max(int(round(TRAIL_S / self.dt)), 2))
        self.last_rec = self.last_rec2 = None
        self.ticks_total = 0
        self._j_fill = [math.nan, math.nan]
        self._tick_times: deque = deque(maxlen=60)
        self._timing: deque = deque(maxlen=60)  # (sims, scene, images, whole) [s] per tick
        self._next_image = self._next_plot = self._next_status = 0.0
        self._dirty = False

    # ------------------------------------------------------------------ view hooks (the viewer fills them in)
    def _view_setup(self) -> None:
        """Build the view of ``self.sim`` (called once, before the first tick)."""

    def _view_close(self) -> None:
        """Release the view (idempotent)."""

    def _view_tick(self) -> None:
        """Show the simulations' new state (every tick, and after a swap)."""

    def _view_images(self) -> None:
        """Refresh the camera images (``IMAGE_HZ``)."""

    def _view_plots(self, history: np.ndarray, modes: tuple[str, ...]) -> None:
        """Refresh the plots from ``history`` (N, 1 + 3 * len(modes)), N >= 0 (``PLOT_HZ``)."""

    def _view_status(self, text: str) -> None:
        """Show the status line (``STATUS_HZ``, and at once after a request)."""

    def _view_applied(self, applied: dict[str, Any], resync: set[str]) -> None:
        """Put every widget to ``applied`` (after each drained batch); re-send the boxes of
        the folders in ``resync`` to the browser even where the server's value is unchanged."""

    def _view_poll(self, now: float) -> None:
        """Called on every pass of the loop, also while paused (timers of the view)."""

    def _view_clients(self) -> int:
        return 0

    # ------------------------------------------------------------------ life cycle
    def start(self, thread: bool = True) -> ControlLoop:
        """Build the simulation(s) (errors raise here), then the view; with ``thread``, start
        the control thread (without, call :meth:`tick` yourself and :meth:`close` at the end).

        With ``thread`` the building happens on the control thread itself, which then ticks:
        the thread that builds a simulation is the one that ticks it (MuJoCo's renderer, a GL
        context, belongs to the thread that made it). This call waits until it is built."""
        if not thread:
            self._setup()
            return self
        ready = threading.Event()
        failed: list[BaseException] = []

        def body() -> None:
            try:
                self._setup()
            except BaseException as e:  # handed to the caller of start()
                failed.append(e)
                try:
                    self._close_sims()  # what was built, released on the thread that built it
                except Exception as e2:
                    print(f"avs-viz: could not release the simulations: {e2}", file=sys.stderr)
                return
            finally:
                ready.set()
            self._loop()

        self._thread = threading.Thread(target=body, name="avs-viz-control", daemon=True)
        self._thread.start()
        ready.wait()
        if failed:
            self._thread.join()
            self._thread = None
            raise failed[0]
        return self

    def _setup(self) -> None:
        self.sim, self.sim2 = self._build(self.initial_run, self._compare_initial)
        self._view_setup()
        self._publish()
        self._refresh(time.perf_counter(), force=True)

    def _loop(self) -> None:
        self.run()

    def run(self, num_steps: int | None = None) -> None:
        """Call :meth:`tick` at real time until :meth:`stop` (or ``num_steps`` passes); closes in ``finally``."""
        next_t = time.perf_counter()
        n = 0
        try:
            while not self._stop.is_set() and (num_steps is None or n < num_steps):
                self.tick()
                n += 1
                next_t += self.dt
                delay = next_t - time.perf_counter()
                if delay < -self.dt:  # fell behind by more than a tick: do not burst to catch up
                    next_t, delay = time.perf_counter(), 0.0
                if delay > 0:
                    self._stop.wait(delay)
        finally:
            self.close()

    def stop(self) -> None:
        """Stop the control thread, then close (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None
        self.close()

    def close(self) -> None:
        """End the compared simulation's process, release the worker thread and the view (idempotent)."""
        if self._closed:
            return
        self._closed = True
        _end(self.sim2)
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        self._view_close()
        self._close_sims()

    def _close_sims(self) -> None:
        """Release the simulations' worlds (threads, MuJoCo's GL contexts: on the thread that
        ticked them, when the control thread ends)."""
        for sim in (self.sim, self.sim2):
            _release(sim)

    def __enter__(self) -> ControlLoop:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def alive(self) -> bool:
        """The control thread is running (a fault pauses it, it does not end it)."""
        return self._thread is not None and self._thread.is_alive()

    # ------------------------------------------------------------------ thread-safe accessors
    def applied_settings(self) -> dict[str, Any]:
        """What the control thread runs with (after the last drained request)."""
        with self._lock:
            return dict(self._applied)

    def stats(self) -> dict[str, Any]:
        """Loop statistics: ``ticks`` (simulation ticks since start), ``rate_hz`` (over the
        last ~2 s), ``pace`` (simulated seconds per wall second over the same ticks: 1 at real
        time, below when a tick takes longer than its period), the control thread's work per
        tick ``mean_tick_ms`` and its parts ``mean_sim_ms`` (the simulations), ``mean_scene_ms``
        (the scene's state copied, or drawn when paused) and ``mean_image_ms`` (handing the
        images over); ``scene_draw_ms``
        and ``image_draw_ms`` (the last drawing of each, off the control thread while
        running), ``running``, ``fault`` (message or None), ``clients``."""
        with self._lock:
            s = dict(self._stats)
        if time.perf_counter() - s.pop("last_tick", 0.0) > 0.5:
            s["rate_hz"] = 0.0  # paused or faulted: no ticks
            s.pop("pace", None)
        s["clients"] = self._view_clients()
        return s

    def status_text(self) -> str:
        """The status line as last shown (markdown)."""
        with self._lock:
            return self._status

    def modes(self) -> tuple[str, ...]:
        """The modes running: the main simulation's, then the compared one's."""
        return tuple(s.run_config.controller.mode for s in (self.sim, self.sim2) if s is not None)

    # ------------------------------------------------------------------ requests (any thread)
    def request(self, action: str, **params) -> None:
        """Queue a request for the control thread: the path every GUI callback takes.

        ``request("set", speed_mm_s=600)`` (any of ``viz.widgets.WIDGETS``; a number may
        come as text), ``"run"`` (``on=True/False``, or toggle without it), ``"step"``,
        ``"reset"``, ``"compare"`` (``mode="off"`` or a mode name; ``on=True/False``),
        ``"rays"`` (``on=...``), ``"resync"`` (``folder=...``: show the applied values again),
        ``"world"`` (``engine="kinematic"`` or ``"mujoco"``: the simulations rebuilt in that
        world, as a reset does; not a live setting).
        """
        self._requests.put((action, params))

    # ------------------------------------------------------------------ the tick
    def tick(self) -> None:
        """One pass of the loop: drain the requests, advance the simulation(s) one tick unless
        paused or faulted, refresh status, plots and images when due."""
        try:
            self._drain()
            if (self._running or self._step_once) and self._fault is None:
                self._step_once = False
                self._advance()
            now = time.perf_counter()
            self._refresh(now, force=self._dirty)
            self._dirty = False
            self._view_poll(now)
        except AVSError as e:  # the project's own error: a one-line notice, paused
            self._on_fault(e, with_traceback=False)
        except Exception as e:  # never swallowed: printed with its traceback, shown, paused
            self._on_fault(e)

    def _tick_sims(self):
        if self.sim2 is None:
            return self.sim.tick(), None
        if isinstance(self.sim2, RemoteSimulation):
            return self._tick_remote()
        if "mujoco" in (self.sim.run_config.world.engine, self.sim2.run_config.world.engine):
            return self.sim.tick(), self.sim2.tick()  # MuJoCo renders on the thread that built it: this one
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="avs-viz-compare")
        other = self._pool.submit(self.sim2.tick)  # side by side: OpenCV and numpy release the GIL
        try:
            rec = self.sim.tick()
        finally:
            rec2 = other.result()  # never leave it running while this thread goes on
        return rec, rec2

    def _tick_remote(self):
        """The child ticks the compared simulation while this process ticks the main one. A failed
        child (died, no answer, unexpected error) is a notice and the compare goes off."""
        sim2 = self.sim2
        try:
            if not sim2.pending:  # else started at the end of the last tick (prefetched)
                sim2.send_tick()
        except CompareProcessError as e:
            return self.sim.tick(), self._compare_failed(e)
        try:
            rec = self.sim.tick()
        finally:
            try:
                rec2 = sim2.result()  # always collected: the pipe stays in step
            except CompareProcessError as e:
                rec2 = self._compare_failed(e)
        if rec2 is not None and self._running:
            # the child computes its next tick while this process waits for the next period
            # (a woken-up process is slower than a busy one: this keeps the child's tick off
            # the control thread's critical path); a change in between reaches it a tick later
            try:
                sim2.prefetch()
            except CompareProcessError as e:
                self._compare_failed(e)
        return rec, rec2

    def _compare_failed(self, e: CompareProcessError) -> None:
        self._notice_set(f"compare off: {e}")
        self._swap(self.sim, None)
        self._dirty = True
        self._publish()
        return None

    def _advance(self) -> None:
        perf = time.perf_counter
        t0 = perf()
        rec, rec2 = self._tick_sims()
        t1 = perf()
        self._record(rec, rec2)
        self._view_tick()
        t2 = perf()
        if t2 >= self._next_image:
            self._next_image = t2 + 1.0 / self.image_hz()
            self._view_images()
        t3 = perf()
        self.ticks_total += 1
        self._tick_times.append(t3)
        self._timing.append((t1 - t0, t2 - t1, t3 - t2, t3 - t0))
        tt = self._tick_times
        rate = (len(tt) - 1) / (tt[-1] - tt[0]) if len(tt) > 1 and tt[-1] > tt[0] else 0.0
        ms = 1e3 * np.mean(self._timing, axis=0)
        with self._lock:
            self._stats.update(
                ticks=self.ticks_total,
                rate_hz=float(rate),
                pace=float(rate * self.dt),  # simulated seconds per wall second (each tick advances dt)
                last_tick=t3,
                mean_sim_ms=float(ms[0]),
                mean_scene_ms=float(ms[1]),
                mean_image_ms=float(ms[2]),
                mean_tick_ms=float(ms[3]),
            )

    def image_hz(self) -> float:
        """The camera images' refresh rate: :data:`IMAGE_HZ`; with ``keep_pace`` and the loop
        behind real time, ``IMAGE_HZ`` times its pace (not below :data:`MIN_IMAGE_HZ`), so the
        images give up their time to the simulations first. It only helps as far as the images
        are what costs the time: a simulation slower than its period stays behind."""
        pace = self._stats.get("pace")
        if not self.keep_pace or pace is None or not 0.0 < pace < BEHIND_PACE:
            return IMAGE_HZ
        return max(MIN_IMAGE_HZ, IMAGE_HZ * pace)

    def _record(self, rec, rec2) -> None:
        self.last_rec, self.last_rec2 = rec, rec2
        row = [rec.t]
        for i, r in enumerate((rec, rec2)):
            if r is None:
                row += [math.nan] * 3
                continue
            if math.isfinite(r.jacobian_rel_error):  # computed every few ticks: hold the last one
                self._j_fill[i] = r.jacobian_rel_error
            row += [r.error_px, r.vstif_error_px, self._j_fill[i]]
        self.history.append(row)
        self.trail.append(self.sim.world.truth.target_position())

    # ------------------------------------------------------------------ requests (control thread)
    def _drain(self) -> None:
        changes: dict[str, Any] = {}
        actions: list[tuple[str, dict]] = []
        while True:
            try:
                action, params = self._requests.get_nowait()
            except queue.Empty:
                break
            if action == "set":
                changes.update(params)  # continuous settings: the last value wins
            else:
                actions.append((action, params))
        if not changes and not actions:
            return
        self._dirty = True  # show the new state at once, not at the next status refresh
        self._batches += 1
        for name, value in changes.items():
            self._set(name, value)
        for action, params in actions:
            try:
                self._act(action, params)
            except AVSError as e:
                self._notice_set(f"{action} refused: {e}")
        self._publish()

    def _set(self, name: str, raw) -> None:
        """Apply live setting ``name`` to both simulations, or refuse it (nothing changes)."""
        setting = _SETTINGS.get(name)
        if setting is None:
            self._notice_set(f"{name!r} is not a live setting; ignored")
            return
        try:
            value = coerce(setting, raw)
            if value == live_value(self.sim.run_config, name):
                return
            new = {name: value}
            new2 = dict(new)
            if self.sim2 is not None and name == "mode":
                mode2 = self.sim2.run_config.controller.mode
                new2 = {"mode": self.sim.run_config.controller.mode if value == mode2 else mode2}  # swap when equal
            self.sim.run_config.with_(**new)  # both checked before either changes
            if self.sim2 is not None:
                self.sim2.run_config.with_(**new2)
            self.sim.apply(**new)
            if self.sim2 is not None:
                self.sim2.apply(**new2)
        except AVSError as e:
            text = raw if isinstance(raw, str) else f"{raw!r}"
            self._notice_set(f"{setting.label} = {text} refused: {e}")
            return
        if name == "path":
            self.trail.clear()

    def _act(self, action: str, params: dict) -> None:
        if action == "run":
            on = bool(params.get("on", not self._running))
            if on:
                self._fault = None  # Start retries after a fault
            self._running = on
            if not on:
                self._view_tick()  # the paused scene shows every node's last state
        elif action == "step":
            if not self._running:
                self._step_once = True
                self._fault = None
        elif action == "reset":
            compare = None if self.sim2 is None else self.sim2.run_config.controller.mode
            self._swap(*self._build(self.sim.run_config, compare))  # builds first: a failure changes nothing
            self._fault = None
            self._notice_set("Jacobian estimate re-initialised: exploring again")
        elif action == "world":  # another world: rebuilt as a reset, the same seed (the same scene)
            engine = params.get("engine")
            if engine == self.sim.run_config.world.engine:
                return
            run = self.sim.run_config.with_(engine=engine)
            compare = None if self.sim2 is None else self.sim2.run_config.controller.mode
            self._swap(*self._build(run, compare))  # builds first: a failure changes nothing
            self._fault = None
            self._notice_set(f"world: {engine} (rebuilt, exploring again)")
        elif action == "compare":
            mode = self.sim.run_config.controller.mode
            want = compare_mode_of(mode, params["mode"] if "mode" in params else params.get("on", self.sim2 is None))
            have = None if self.sim2 is None else self.sim2.run_config.controller.mode
            if want == have:
                return
            if want is None:
                self._swap(self.sim, None)
            else:  # both arms start exploring together: identical target motion
                self._swap(*self._build(self.sim.run_config, want))
        elif action == "rays":
            self.rays = bool(params.get("on", not self.rays))
            self._view_tick()  # draws them now, also while paused
        elif action == "resync":
            self._resync.add(str(params.get("folder", "")))
        else:
            self._notice_set(f"unknown request {action!r} ignored")

    def _build(self, run: RunConfig, compare: str | None) -> tuple[Simulation, Simulation | None]:
        """New simulation(s) from ``run``: the main one and, with ``compare``, one in that mode.
        Raises (``AVSError``: a set-up that cannot start) before anything is replaced."""
        # with a compared arm the two simulations tick side by side (the compared one in a child
        # process, or on a worker thread in process); each draws its cameras one after the other
        # (a second camera thread each would contend for the two cores)
        threads = None if compare is None else False
        remote = None
        if compare is not None and not self.compare_in_process:  # the child starts while the main one builds here
            remote = RemoteSimulation(run.with_(mode=compare), camera_thread=threads)
        try:
            sims = [Simulation(run, camera_thread=threads)]
            if remote is not None:
                sims.append(remote.wait_ready(arm=sims[0].world.truth.drawing_arm))
            elif compare is not None:
                sims.append(Simulation(run.with_(mode=compare), camera_thread=threads))
        except BaseException:
            _end(remote)
            raise
        for s in sims:
            s.keep_records = False  # the loop keeps its own bounded history
        return sims[0], (sims[1] if compare is not None else None)

    def _swap(self, sim: Simulation, sim2: Simulation | RemoteSimulation | None) -> None:
        restarted = sim is not self.sim
        if sim2 is not self.sim2:
            _release(self.sim2)  # the compared simulation's process (or world) ends with it
        if restarted:
            _release(self.sim)  # its world's threads and GL context, on this (the control) thread
        self.sim, self.sim2 = sim, sim2
        self.last_rec2 = None
        self._j_fill[1] = math.nan
        if restarted:
            self.history.clear()
            self.trail.clear()
            self._j_fill[0] = math.nan
            self.last_rec = None
        else:  # compare off: the main run goes on, its history without the second columns
            for row in self.history:
                row[4:] = [math.nan] * 3
        self._view_tick()

    # ------------------------------------------------------------------ applied state, faults, notices
    def applied(self) -> dict[str, Any]:
        """The applied settings (control thread): every live setting, then the loop's own state."""
        rc = self.sim.run_config
        out: dict[str, Any] = {s.name: live_value(rc, s.name) for s in WIDGETS}
        out.update(
            vision=rc.world.vision,
            engine=rc.world.engine,
            landmarks=rc.world.landmarks,
            running=self._running,
            compare=self.sim2 is not None,
            compare_mode=None if self.sim2 is None else self.sim2.run_config.controller.mode,
            rays=self.rays,
        )
        return out

    def _publish(self) -> None:
        applied = self.applied()
        with self._lock:
            self._applied = applied
            self._stats["running"] = self._running
            self._stats["fault"] = self._fault
        resync, self._resync = self._resync, set()
        self._view_applied(applied, resync)

    def _notice_set(self, text: str) -> None:
        """Show ``text`` for :data:`NOTICE_S`; notices of one drained batch share the line."""
        if self._notice_batch == self._batches and time.monotonic() < self._notice_until:
            text = f"{self._notice} · {text}"
        self._notice, self._notice_until, self._notice_batch = text, time.monotonic() + NOTICE_S, self._batches

    def _on_fault(self, e: BaseException, with_traceback: bool = True) -> None:
        msg = f"{type(e).__name__}: {e}"
        what = "fault in the control loop" if with_traceback else "stopped"
        print(f"avs-viz: {what}, paused: {msg}", file=sys.stderr)
        if with_traceback:
            traceback.print_exception(e, file=sys.stderr)
        self._fault = msg
        self._running = False
        self._step_once = False
        try:
            self._refresh(time.perf_counter(), force=True)  # the status shows it before stats() reports it
            self._publish()
        except Exception as e2:  # the view itself is broken: say so, keep the loop alive
            print(f"avs-viz: could not show the fault: {type(e2).__name__}: {e2}", file=sys.stderr)

    # ------------------------------------------------------------------ throttled refresh
    def _refresh(self, now: float, force: bool = False) -> None:
        if force or now >= self._next_status:
            self._next_status = now + 1.0 / STATUS_HZ
            text = self.status_lines()
            with self._lock:
                self._status = text
            self._view_status(text)
        if force or now >= self._next_plot:  # also with no history yet: the plots' series follow the modes at once
            self._next_plot = now + 1.0 / PLOT_HZ
            modes = self.modes()
            h = np.asarray(self.history, dtype=np.float64).reshape(-1, 7)[:, : 1 + 3 * len(modes)]
            self._view_plots(h, modes)

    def status_lines(self) -> str:
        """The status line (markdown): state, timing, errors, notices, fault."""
        rc = self.sim.run_config
        st = self.stats()
        rec, rec2 = self.last_rec, self.last_rec2
        lines = [
            f"**{'running' if self._running else 'paused'}** · phase **{self.sim.controller.phase}** · "
            f"{rc.controller.mode} AVS · {rc.controller.model} model · {rc.world.vision} vision"
            + (f" · compared with **{self.sim2.run_config.controller.mode}**" if self.sim2 is not None else ""),
            f"loop {st['rate_hz']:.1f} Hz · {st['mean_tick_ms']:.1f} ms/tick (sim {st['mean_sim_ms']:.1f}, "
            f"scene {st['mean_scene_ms']:.1f}, images {st['mean_image_ms']:.1f}) · t = {self.sim.world.t:.1f} s"
            + pace_text(st.get("pace"))
            + (f" (images at {self.image_hz():.1f} Hz to keep pace)" if self.image_hz() < IMAGE_HZ else "")
            + (
                f" · drawn on their threads: scene {st['scene_draw_ms']:.1f}, images {st['image_draw_ms']:.1f} ms"
                if "scene_draw_ms" in st and "image_draw_ms" in st
                else ""
            ),
        ]
        if rec is not None:
            err = f"error {rec.error_px:.1f} px"
            if math.isfinite(rec.vstif_error_px):
                err += f" · VSTIF err {rec.vstif_error_px:.2f} px"
            if rec2 is not None and self.sim2 is not None:
                err += f" · {self.sim2.run_config.controller.mode}: {rec2.error_px:.1f} px"
            lines.append(err)
            if not rec.target_ok:
                lines.append("⚠️ **TARGET LOST** (not tracked in both images)")
        if rec2 is not None and self.sim2 is not None and not rec2.target_ok:
            lines.append(f"⚠️ **{self.sim2.run_config.controller.mode}: target lost**")
        notice = self.sim.controller.status.notice
        if notice and (rec is None or rec.target_ok):
            lines.append(f"ℹ️ {notice}")
        if self._notice and time.monotonic() < self._notice_until:
            lines.append(f"⚠️ {self._notice}")
        if self._fault is not None:
            lines.append(f"⛔ **FAULT, loop paused**: `{self._fault}` (Start retries, Reset rebuilds)")
        return "  \n".join(lines)


def pace_text(pace: float | None) -> str:
    """The status line's note of a loop behind real time: `` · ⏱ **0.53x real time** (simulated
    time)`` when ``pace`` (simulated seconds per wall second) is below :data:`BEHIND_PACE`, else
    nothing (also without a pace: paused, or before two ticks). The plots' time axis is the
    simulated time (the records' ``t``) either way."""
    if pace is None or not (0.0 < pace < BEHIND_PACE):
        return ""
    return f" · ⏱ **{pace:.2f}x real time** (the plots' time is simulated)"


def _release(sim) -> None:
    """End a compared simulation's process, or release a simulation's world (both idempotent)."""
    if sim is not None:
        sim.close()


def _end(sim) -> None:
    """End ``sim``'s process if it has one (a :class:`RemoteSimulation`)."""
    if isinstance(sim, RemoteSimulation):
        sim.close()
