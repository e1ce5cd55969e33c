"""The demo's compared simulation in its own process, so the two simulations tick side by side.

Each simulation's render-vision tick is mostly Python (OpenCV releases the GIL, the Python
around it does not): two threads of one process take turns, two processes overlap. The
child (``multiprocessing`` "spawn") builds its own :class:`~avs_viz.sim.Simulation` from the
:class:`~avs_viz.config.RunConfig` it is sent and answers requests on a pipe; the parent
talks to :class:`RemoteSimulation`, a stand-in with what the loop, the scene and the
panels use of a simulation: ``tick()`` (or ``send_tick()`` then ``result()``, the main
simulation ticking meanwhile), ``apply(**changes)``, ``run_config``, ``tick_count``,
``exploration_ticks``, ``tracking``, ``phase``, ``records``/``keep_records`` and ``world``
(``t``, and its ``truth``: ``q``, ``arm``, ``target_position()``). Only small pickled objects cross the pipe:
the :class:`~avs_viz.sim.TickRecord`, joint values, the target's position, counters.

Every receive has a timeout; the child ends when told, when the parent's end of the pipe
closes (the parent died), or is terminated by :meth:`RemoteSimulation.close`. The child's
own errors (:class:`~avs_viz.errors.AVSError`: a set-up that cannot start, a refused setting,
a target that left the images) come back as that error; anything else (the child died,
did not answer, raised something unexpected) is :class:`CompareProcessError`.
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
import sys
import traceback

import numpy as np

from ..config import RunConfig
from ..errors import AVSError

START_TIMEOUT_S = 120.0  # [s] the child imports the package and builds its simulation
TICK_TIMEOUT_S = 10.0  # [s] one tick or one settings change


class CompareProcessError(AVSError):
    """The compared simulation's process failed (died, did not answer, or raised unexpectedly)."""


# ---------------------------------------------------------------------------- child
def _state(sim) -> tuple:
    w = sim.world
    return (
        w.truth.q.copy(),
        w.truth.target_position().copy(),
        float(w.t),
        sim.tick_count,
        sim.exploration_ticks,
        sim.controller.phase,
    )


def _portable(e: BaseException) -> BaseException:
    """``e`` if it pickles, else an ``AVSError`` with its text."""
    try:
        pickle.loads(pickle.dumps(e))
        return e
    except Exception:
        return AVSError(str(e))


def _serve(conn, run: RunConfig, camera_thread: bool | None) -> None:
    """The child: build the simulation, then answer ``tick``/``apply``/``close`` until told or orphaned."""
    from ..sim import Simulation

    try:
        sim = Simulation(run, camera_thread=camera_thread)
        sim.keep_records = False  # the parent keeps what it wants
    except AVSError as e:
        conn.send(("error", _portable(e)))
        return
    except BaseException as e:
        conn.send(("fault", f"{type(e).__name__}: {e}", traceback.format_exc()))
        return
    conn.send(("ok", sim.run_config, _state(sim)))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            return
        op = msg[0]
        if op == "close":
            return
        try:
            if op == "tick":
                rec = sim.tick()
                reply = ("ok", rec, _state(sim))
            elif op == "apply":
                reply = ("ok", sim.apply(**msg[1]), _state(sim))
            else:
                reply = ("fault", f"unknown request {op!r}", "")
        except AVSError as e:
            reply = ("error", _portable(e))
        except Exception as e:
            reply = ("fault", f"{type(e).__name__}: {e}", traceback.format_exc())
        try:
            conn.send(reply)
        except (EOFError, OSError):
            return


# ---------------------------------------------------------------------------- parent
class _RemoteTruth:
    """What the scene and the tests read of the compared world's truth: joints, target, arm model."""

    def __init__(self, arm):
        self.arm = arm  # the same robot as the main simulation's (only the mode differs)
        self.q = np.zeros(0)
        self._target = np.zeros(3)

    def target_position(self) -> np.ndarray:
        return self._target.copy()


class _RemoteWorld:
    """What the loop reads of the compared world (:class:`~avs_viz.interface.World`): its clock
    and its truth (:class:`_RemoteTruth`)."""

    def __init__(self, arm):
        self.t = 0.0
        self.truth = _RemoteTruth(arm)


class RemoteSimulation:
    """A :class:`~avs_viz.sim.Simulation` of ``run`` ticking in a child process.

    Args:
        run: the compared simulation's configuration (its mode already set).
        arm: the robot model the scene draws it with (the main simulation's ``world.arm``);
            may be given later to :meth:`wait_ready`.
        camera_thread: passed to the child's ``Simulation``.
        start_timeout_s: how long the child may take to start.

    The constructor only starts the process; :meth:`wait_ready` waits for the child's
    simulation (raising its ``AVSError``, e.g. a set-up that cannot start, or
    :class:`CompareProcessError`) so the parent can build its own simulation meanwhile.
    """

    def __init__(
        self,
        run: RunConfig,
        arm=None,
        camera_thread: bool | None = False,
        start_timeout_s: float = START_TIMEOUT_S,
        tick_timeout_s: float = TICK_TIMEOUT_S,
    ):
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, run, camera_thread), name="avs-viz-compare", daemon=True)
        self._proc.start()
        child.close()  # the child holds its end: its death closes the pipe here
        self._start_timeout, self._timeout = float(start_timeout_s), float(tick_timeout_s)
        self.run_config = run
        self.world = _RemoteWorld(arm)
        self.tick_count = self.exploration_ticks = 0
        self.phase = "explore"
        self.records: list = []
        self.keep_records = run.duration <= 600
        self._ready = self._closed = self._pending = False
        self._early = None  # a prefetched tick's answer, collected early by apply()

    # ------------------------------------------------------------------ pipe
    def _recv(self, timeout: float):
        if self._closed:
            raise CompareProcessError("the compared simulation was closed")
        try:
            if not self._conn.poll(timeout):
                alive = self._proc.is_alive()
                self.close()
                raise CompareProcessError(
                    f"the compared simulation did not answer in {timeout:g} s"
                    + ("" if alive else " (its process ended)")
                )
            msg = self._conn.recv()
        except (EOFError, OSError) as e:
            code = self._proc.exitcode
            self.close()
            raise CompareProcessError(f"the compared simulation's process ended (exit code {code})") from e
        if msg[0] == "error":
            raise msg[1]
        if msg[0] == "fault":
            print(f"avs-viz: the compared simulation failed: {msg[1]}\n{msg[2]}", file=sys.stderr)
            self.close()
            raise CompareProcessError(f"the compared simulation failed: {msg[1]}")
        return msg[1:]

    def _send(self, msg) -> None:
        if self._closed:
            raise CompareProcessError("the compared simulation was closed")
        try:
            self._conn.send(msg)
        except (EOFError, OSError) as e:
            self.close()
            raise CompareProcessError("the compared simulation's process ended") from e

    def _take(self, state) -> None:
        w = self.world
        w.truth.q, w.truth._target, w.t, self.tick_count, self.exploration_ticks, self.phase = state

    # ------------------------------------------------------------------ the simulation's interface
    def wait_ready(self, arm=None) -> RemoteSimulation:
        """Wait for the child's simulation to start; raises its ``AVSError`` (and ends the child)."""
        if arm is not None:
            self.world.truth.arm = arm
        if not self._ready:
            try:
                self.run_config, state = self._recv(self._start_timeout)
            except BaseException:
                self.close()
                raise
            self._take(state)
            self._ready = True
        return self

    @property
    def tracking(self) -> bool:
        return self.phase == "track"

    @property
    def dt(self) -> float:
        return self.run_config.controller.dt

    def send_tick(self) -> None:
        """Start the child's tick; :meth:`result` collects it (tick the main simulation in between)."""
        self.wait_ready()
        self._send(("tick",))
        self._pending = True

    @property
    def pending(self) -> bool:
        """A tick started by :meth:`send_tick` (or :meth:`prefetch`) is not collected yet."""
        return self._pending

    def prefetch(self) -> None:
        """Start the next tick now, so that the child computes it while this process waits for
        its own next tick; :meth:`result` collects it then. A change :meth:`apply` sends in
        between reaches the child after that tick (the compared arm takes it one tick later)."""
        if not self._pending:
            self.send_tick()

    def result(self):
        """The :class:`~avs_viz.sim.TickRecord` of the tick :meth:`send_tick` started."""
        if self._early is not None:
            rec, state = self._early
            self._early = None
        else:
            if not self._pending:
                raise CompareProcessError("no tick of the compared simulation is under way")
            rec, state = self._recv(self._timeout)
        self._pending = False
        self._take(state)
        if self.keep_records:
            self.records.append(rec)
        return rec

    def tick(self):
        """One tick of the child's simulation; returns its ``TickRecord``."""
        self.send_tick()
        return self.result()

    def apply(self, **changes) -> RunConfig:
        """Change live settings: checked here first (``RunConfig.with_``: nothing is sent on a
        refusal), then applied by the child, whose own refusal raises here unchanged."""
        self.wait_ready()
        self.run_config.with_(**changes)
        if self._pending and self._early is None:  # a prefetched tick's answer comes first
            self._early = self._recv(self._timeout)
        self._send(("apply", changes))
        new, state = self._recv(self._timeout)
        self.run_config = new
        if self._early is None:  # else the state shown stays that of the last collected tick
            self._take(state)
        return new

    @property
    def alive(self) -> bool:
        return not self._closed and self._proc.is_alive()

    def close(self, timeout: float = 2.0) -> None:
        """End the child (asked first, then terminated, then killed); idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._pending:  # a tick is under way: let it finish so the child reads "close"
                self._conn.poll(timeout)
            self._conn.send(("close",))
        except (EOFError, OSError):
            pass
        self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(timeout)
        self._conn.close()
        try:
            self._proc.close()
        except ValueError:
            pass
