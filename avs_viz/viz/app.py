"""Live browser demo (viser): the arm tracking the target, both camera images, live plots.

:class:`DemoApp` is the viser viewer of the control loop (:mod:`.loop`: life cycle, control
thread, request queue, status); it composes the 3-D scene (:mod:`.scene`), the GUI
(:mod:`.panels`) and the camera images with their overlays (:mod:`.overlays`). viser is
imported in ``viz/`` alone. The scene is built once; per tick only node poses change, in
one ``server.atomic()`` batch, drawn on a scene thread from a copy of the state taken
between ticks (the newest copy wins; paused, the control thread draws it itself). Images
are drawn at 10 Hz on a worker thread the same way, so the control thread waits for
neither; plots refresh at 4 Hz.
Every browser tab sees the same (server-scoped) scene and GUI; opening or closing tabs
never affects the loop.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np
import viser

from ..config import RunConfig
from ..world.config import ENGINES
from .loop import IMAGE_HZ, ControlLoop  # noqa: F401  (IMAGE_HZ: read by bench/run.py)
from .overlays import CameraImages
from .panels import Panels, filled  # noqa: F401  (filled: tests)
from .scene import Scene, SceneFrame, wxyz_of  # noqa: F401  (wxyz_of: tests)

SLOW_EVERY = 3  # while running, the compared arm and the trail move every 3rd tick (10 Hz)


class LatestWorker:
    """One thread that calls ``fn(item)`` on the newest item posted: a post while it works
    replaces the waiting item (the scene shows the latest state; a stale one is dropped).

    An exception in ``fn`` is raised on the posting thread at the next :meth:`post` or
    :meth:`wait_idle` (never swallowed); the worker goes on with later items.
    """

    def __init__(self, fn, name: str, merge=None):
        self._fn = fn
        self._merge = merge  # merge(waiting, newer) -> the item to draw; None: the newer alone
        self._cond = threading.Condition()
        self._item: Any = None
        self._has_item = self._busy = self._closed = False
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _raise(self) -> None:
        if self._error is not None:
            e, self._error = self._error, None
            raise e

    def post(self, item) -> None:
        with self._cond:
            self._raise()
            if self._has_item and self._merge is not None:
                item = self._merge(self._item, item)
            self._item, self._has_item = item, True
            self._cond.notify_all()

    def wait_idle(self) -> None:
        """Wait until every posted item is drawn (or dropped for a newer one)."""
        with self._cond:
            while (self._has_item or self._busy) and not self._closed:
                self._cond.wait()
            self._raise()

    def close(self) -> None:
        """End the thread; an error not yet handed over is printed, not dropped."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join()
        if self._error is not None:
            e, self._error = self._error, None
            print(f"{self._thread.name}: {type(e).__name__}: {e}", file=sys.stderr)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._has_item and not self._closed:
                    self._cond.wait()
                if self._closed:
                    return
                item, self._item, self._has_item, self._busy = self._item, None, False, True
            try:
                self._fn(item)
            except BaseException as e:  # handed to the posting thread (the first, if several)
                with self._cond:
                    self._error = self._error or e
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()


class DemoApp(ControlLoop):
    """The live demo: a viser server, the scene and GUI, and the control thread.

    Args:
        run: the run's initial configuration (the GUI changes live settings from there).
        host: address to bind; ``127.0.0.1`` unless asked.
        port: port; viser moves to the next free one if it is busy (``.port`` tells
            which), ``0`` lets the OS choose.
        light: light scene for software WebGL (collision meshes, no shadows).
        compare: start with the second, translucent arm: ``True`` for the other mode, or a
            mode name (``None``/``False``: off).
        keep_pace: behind real time, refresh the camera images less often first
            (:meth:`ControlLoop.image_hz`).

    ``start()`` builds everything and starts the loop (running); ``stop()`` ends both.
    """

    def __init__(
        self,
        run: RunConfig,
        host: str = "127.0.0.1",
        port: int = 8080,
        light: bool = False,
        compare: bool | str | None = None,
        compare_in_process: bool = False,
        keep_pace: bool = False,
    ):
        super().__init__(run, compare=compare, compare_in_process=compare_in_process, keep_pace=keep_pace)
        self.host, self._req_port, self.light = host, int(port), bool(light)
        self.server: viser.ViserServer | None = None
        self.port: int | None = None
        self.scene: Scene | None = None
        self.panels: Panels | None = None
        self.images: CameraImages | None = None
        self.gui_world = None  # the World dropdown
        self._world_local = threading.local()  # .writing: the control thread shows the applied world
        self._image_pool: ThreadPoolExecutor | None = None
        self._image_job: Future | None = None
        self._image_ms = 0.0
        self._scene_worker: LatestWorker | None = None

    @property
    def gui_handles(self) -> dict[str, Any]:
        """The widgets by name: every live setting, ``run``, ``step``, ``reset``, ``compare``, ``rays``,
        ``world``."""
        if self.panels is None:
            return {}
        return {**self.panels.handles, **({} if self.gui_world is None else {"world": self.gui_world})}

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("", "0.0.0.0", "::") else self.host
        return f"http://{host}:{self.port}"

    # ------------------------------------------------------------------ view hooks
    def _view_setup(self) -> None:
        w, wc = self.sim.world.truth, self.sim.run_config.world  # the demo draws the truth
        self.images = CameraImages(
            w.camera, w.background_plane(), seed=self.sim.run_config.seed, image_noise_gray=wc.image_noise_gray
        )
        self.server = viser.ViserServer(host=self.host, port=self._req_port, label="avs-viz", verbose=False)
        self.port = int(self.server.get_port())
        try:
            self.scene = Scene(self.server, w, self.trail.maxlen, self.light)
            self.panels = Panels(self.server, self.request, self.applied(), self.images.size)
            self._add_world_choice()
            self._view_tick()
            self._draw_images(self.images.snapshot(self.sim, None))
        except BaseException:
            self.server.stop()
            self.server = None
            raise
        self._image_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="avs-viz-images")
        self._scene_worker = LatestWorker(self._draw_scene, name="avs-viz-scene", merge=SceneFrame.after)

    def _add_world_choice(self) -> None:
        """The World dropdown: kinematic or MuJoCo. Not a live setting: a pick rebuilds the
        simulations in that world as Reset does (the same seed: the same scene)."""
        with self.server.gui.add_folder("World"):
            self.gui_world = self.server.gui.add_dropdown(
                "World",
                ENGINES,
                initial_value=self.sim.run_config.world.engine,
                hint="kinematic: the project's own world; mujoco: MuJoCo's dynamics, cameras and renderer "
                "(rebuilds the run, as Reset does)",
            )

        @self.gui_world.on_update
        def _(event) -> None:
            if not getattr(self._world_local, "writing", False):
                self.request("world", engine=event.target.value)

    def _view_close(self) -> None:
        if self._scene_worker is not None:
            self._scene_worker.close()
            self._scene_worker = None
        if self._image_pool is not None:
            self._image_pool.shutdown(wait=True)
            self._image_pool = None
        if self.server is not None:
            self.server.stop()
            self.server = None

    def _view_tick(self) -> None:
        if self.scene is None:
            return
        rec = self.last_rec
        # while running, the compared arm and the trail move at 10 Hz on different ticks (the
        # main arm and the target every tick); paused (a step, the pause itself) everything
        n = self.ticks_total
        every = not self._running
        self.scene.show(self.sim2 is not None, self.rays)
        frame = self.scene.frame(
            self.sim,
            self.sim2,
            self.trail,
            self.rays,
            lost=rec is not None and not rec.target_ok,
            draw_trail=every or n % SLOW_EVERY == 1,
            draw_ghost=every or n % SLOW_EVERY == 0,
        )
        if self._running and self._scene_worker is not None:
            self._scene_worker.post(frame)  # drawn on the scene thread while the next tick runs
        else:  # paused, a step, a rebuild: shown before the loop goes on
            if self._scene_worker is not None:
                self._scene_worker.wait_idle()
            self._draw_scene(frame)

    def _draw_scene(self, frame: SceneFrame) -> None:
        t0 = time.perf_counter()
        with self.server.atomic():
            self.scene.draw(frame)
        ms = 1e3 * (time.perf_counter() - t0)
        with self._lock:
            self._stats["scene_draw_ms"] = ms

    def _view_images(self) -> None:
        job = self._image_job
        if self._image_pool is None or (job is not None and not job.done()):
            return  # the last pair is still being drawn: skip this one
        if job is not None:
            job.result()  # an error drawing the last pair surfaces here, on the control thread
        frame = self.images.snapshot(self.sim, self.last_rec)  # the copy the worker draws from
        self._image_job = self._image_pool.submit(self._draw_images, frame)

    def _draw_images(self, frame) -> None:
        t0 = time.perf_counter()
        left, right = self.images.draw(frame)
        self.panels.show_images(left, right)
        self.scene.set_frustum_images((left, right))
        self._image_ms = 1e3 * (time.perf_counter() - t0)
        with self._lock:
            self._stats["image_draw_ms"] = self._image_ms

    def _view_plots(self, history: np.ndarray, modes: tuple[str, ...]) -> None:
        self.panels.show_plots(history, modes)

    def _view_status(self, text: str) -> None:
        if self.panels is not None:
            self.panels.show_status(text)

    def _view_applied(self, applied: dict[str, Any], resync: set[str]) -> None:
        if self.panels is not None:
            self.panels.show(applied, resync)
        if self.gui_world is not None and self.gui_world.value != applied["engine"]:
            self._world_local.writing = True
            try:
                self.gui_world.value = applied["engine"]
            finally:
                self._world_local.writing = False

    def _view_poll(self, now: float) -> None:
        if self.panels is not None:
            self.panels.poll(time.monotonic())

    def _view_clients(self) -> int:
        return len(self.server.get_clients()) if self.server is not None else 0

    # the bench (bench/run.py) drives these itself, on its own thread
    def _update_scene(self) -> None:
        rec = self.last_rec
        self._draw_scene(
            self.scene.frame(self.sim, self.sim2, self.trail, self.rays, rec is not None and not rec.target_ok, True)
        )

    @property
    def _ticks_total(self) -> int:
        return self.ticks_total

    @_ticks_total.setter
    def _ticks_total(self, n: int) -> None:
        self.ticks_total = n

    def _update_images(self) -> None:
        self._draw_images(self.images.snapshot(self.sim, self.last_rec))


def serve(
    run: RunConfig,
    host: str = "127.0.0.1",
    port: int = 8080,
    light: bool = False,
    compare: bool | str | None = None,
    keep_pace: bool = False,
) -> int:
    """Start the live demo, print its URL and block until Ctrl-C; returns the exit code (0).

    ``compare``: start with the second arm (``True``: the other mode; or a mode name);
    ``keep_pace``: behind real time, the camera images refresh less often first."""
    app = DemoApp(run, host=host, port=port, light=light, compare=compare, keep_pace=keep_pace)
    app.start()
    if threading.current_thread() is threading.main_thread():
        # SIGTERM (and SIGINT where a background launch ignores it) stop cleanly, like Ctrl-C
        def _interrupt(signum, frame):
            raise KeyboardInterrupt

        signal.signal(signal.SIGTERM, _interrupt)
        signal.signal(signal.SIGINT, _interrupt)
    if app.port != port and port != 0:
        print(f"avs-viz: port {port} was busy, using {app.port}", file=sys.stderr)
    print(f"avs-viz demo running at {app.url}  (Ctrl-C to stop)", flush=True)
    try:
        while app.alive:
            time.sleep(0.5)
        print("avs-viz: the control thread ended unexpectedly", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\navs-viz: stopping", file=sys.stderr)
        return 0
    finally:
        app.stop()
