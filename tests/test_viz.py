"""The live demo without a browser: life cycle, the GUI's request path, faults, loop rate.

A websocket client speaking viser's protocol stands in for a browser where one is needed.
"""

import math
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run from a checkout without installing the package
    sys.path.insert(0, str(ROOT))

from _util import free_port, unbuildable, wait_until  # noqa: E402

from avs_viz.config import MODES, RunConfig  # noqa: E402
from avs_viz.viz.app import DemoApp  # noqa: E402
from avs_viz.viz.panels import PLOTS, filled, series_of, slider_shows  # noqa: E402
from avs_viz.viz.scene import wxyz_of  # noqa: E402
from avs_viz.viz.widgets import LiveSetting  # noqa: E402


def _run(**changes) -> RunConfig:
    return RunConfig().with_(vision="geometric", **changes)


@pytest.fixture(scope="module")
def app():
    """One app shared by the tests that only change live settings."""
    a = DemoApp(_run(), port=free_port(), light=True).start()
    yield a
    fault = a.stats()["fault"]
    a.stop()
    assert fault is None, f"the shared app faulted: {fault}"


def _pose(handle) -> np.ndarray:
    w, x, y, z = handle.wxyz
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, handle.position
    return T


def _world_pose(arm, name: str) -> np.ndarray:
    """World pose of an arm's joint frame: the scene's frames nest as the kinematic tree."""
    T = np.eye(4)
    while name is not None:
        T = _pose(arm.frames[name]) @ T
        name = arm.parent[name]
    return T


# ---------------------------------------------------------------------------- helpers
def test_quaternion_round_trip_and_gap_filling():
    rng = np.random.default_rng(0)  # any seed: 50 random rotations, one batched call and one at a time
    A = np.linalg.qr(rng.normal(size=(50, 3, 3)))[0]
    Rs = A * np.sign(np.linalg.det(A))[:, None, None]
    batched = wxyz_of(Rs)
    for R, q in zip(Rs, batched):

        class H:
            wxyz, position = q, np.zeros(3)

        np.testing.assert_allclose(_pose(H)[:3, :3], R, atol=1e-12)  # the matrix written in the test
        np.testing.assert_allclose(wxyz_of(R), q, atol=1e-15)
    y = np.array([np.nan, np.nan, 1.0, np.nan, 3.0, np.nan])
    np.testing.assert_array_equal(filled(y), [1.0, 1.0, 1.0, 1.0, 3.0, 3.0])
    np.testing.assert_array_equal(filled(np.full(3, np.nan)), np.zeros(3))


def test_every_plot_keeps_a_shown_series_for_any_modes():
    # a plot whose every series is hidden throws in viser's uPlot client (see series_of)
    for key, _ in PLOTS:
        for modes in [(m,) for m in MODES] + [(a, b) for a in MODES for b in MODES if a != b]:
            series = series_of(key, modes)
            assert len(series) == 1 + len(modes) and series[0]["label"] == "t [s]"
            shown = [s["show"] for s in series[1:]]
            assert any(shown), (key, modes)
            for i, (m, s, on) in enumerate(zip(modes, series[1:], shown)):
                no_data = key == "vstif" and m != "extended"  # only extended AVS has a VSTIF
                assert s["label"].endswith(": no VSTIF") == no_data
                assert on == (not no_data or (i == 0 and "extended" not in modes)), (key, modes, m)


def test_a_slider_shows_a_value_it_cannot_hold_at_an_end():
    s = LiveSetting("world.accel_limit", "X [s]", "F", low=0.5, high=50.0, step=0.5)
    assert slider_shows(s, 3.0) == (3.0, "X [s]")
    assert slider_shows(s, math.inf) == (50.0, "X [s] (none)")
    assert slider_shows(s, -math.inf) == (0.5, "X [s] (none)")
    assert slider_shows(s, None) == (0.5, "X [s] (auto)")


# ---------------------------------------------------------------------------- life cycle
def test_starts_on_the_port_and_frees_it_after_stop():
    port = free_port()
    a = DemoApp(_run(), port=port, light=True).start()
    try:
        assert a.port == port and a.url == f"http://127.0.0.1:{port}"
        assert wait_until(lambda: a.stats()["ticks"] >= 5)
        assert a.alive
    finally:
        a.stop()
    assert not a.alive
    with socket.socket() as s:  # the port is free again
        s.bind(("127.0.0.1", port))


def test_scene_shows_the_true_arm_and_camera_poses(app):
    app.request("run", on=False)
    assert wait_until(lambda: not app.applied_settings()["running"])
    time.sleep(0.1)  # the tick in flight, if any, has finished
    w = app.sim.world.truth
    arm = app.scene.arm
    for name, T in zip(arm._moving, w.arm.frame_poses(w.q, arm._moving)):
        np.testing.assert_allclose(_world_pose(arm, name), T, atol=1e-6)
    # frustums hang below the flange joint's frame: their world pose is the true camera pose
    T_joint = _world_pose(arm, arm.joint_frame_of(w.arm, w.arm.spec.flange))
    for frustum, T_cam in zip(app.scene.frustums, w.camera_poses()):
        np.testing.assert_allclose(T_joint @ _pose(frustum), T_cam, atol=1e-6)
    np.testing.assert_allclose(app.scene.target.position, w.target_position(), atol=1e-6)
    app.request("run", on=True)
    assert wait_until(lambda: app.applied_settings()["running"])


def test_every_plot_shows_its_y_scale_with_a_unit(app):
    """Each plot has a y-axis on the y scale with its label and unit, ticks close enough for
    several labelled values in its height, and time labelled below (the client draws what these
    props say; the browser test looks at the page)."""
    units = {"err": "[px]", "vstif": "[px]", "jac": "relative"}
    assert set(app.panels.plots) == {k for k, _ in PLOTS} == set(units)
    for key, plot in app.panels.plots.items():
        x, y = plot.axes
        assert x["scale"] == "x" and x["label"] == "t [s]"
        assert y["scale"] == "y" and units[key] in y["label"] and y.get("show", True)
        assert plot.height >= 4 * y["space"] + 60  # room for 4 ticks under the title and legend
        assert plot.scales["y"]["auto"]


# ---------------------------------------------------------------------------- GUI -> control thread
def test_gui_values_reach_the_control_thread(app):
    h = app.gui_handles
    h["speed_mm_s"].value = 600.0  # as the browser does: triggers on_update, which only queues
    h["mode"].value = "conventional"
    h["gain"].value = 5.0
    h["rho"].value = 0.95
    h["path"].value = "circle"
    h["noise_px"].value = 0.5
    want = dict(speed_mm_s=600.0, mode="conventional", gain=5.0, rho=0.95, path="circle", noise_px=0.5)
    assert wait_until(lambda: all(app.applied_settings()[k] == v for k, v in want.items())), app.applied_settings()
    cfg = app.sim.run_config
    assert (cfg.world.speed_mm_s, cfg.controller.mode, cfg.controller.gain) == (600.0, "conventional", 5.0)
    # and back through the queue path itself
    app.request("set", mode="extended", speed_mm_s=150.0, path="line")
    assert wait_until(lambda: (s := app.applied_settings())["mode"] == "extended" and s["speed_mm_s"] == 150.0)
    assert wait_until(lambda: h["mode"].value == "extended" and h["speed_mm_s"].value == 150.0)  # the GUI shows it


def test_pause_step_and_reset(app):
    app.request("run", on=False)
    assert wait_until(lambda: not app.applied_settings()["running"])
    time.sleep(0.15)
    n0 = app.stats()["ticks"]
    time.sleep(0.3)
    assert app.stats()["ticks"] == n0, "ticks while paused"
    app.gui_handles["step"].value = True  # a button assignment runs its on_click callbacks, as a click does
    assert wait_until(lambda: app.stats()["ticks"] == n0 + 1)
    time.sleep(0.2)
    assert app.stats()["ticks"] == n0 + 1
    assert "paused" in app.status_text()
    app.request("reset")
    assert wait_until(lambda: "re-initialised" in app.status_text())
    assert app.sim.controller.phase == "explore" and app.sim.tick_count == 0
    app.request("run", on=True)
    assert wait_until(lambda: app.stats()["ticks"] > n0 + 5)


def test_compare_runs_the_other_mode_on_the_same_target(app):
    assert app.gui_handles["compare"].options == ("off", *(m for m in MODES if m != "extended"))  # any other mode
    app.gui_handles["compare"].value = "conventional"
    assert wait_until(lambda: app.applied_settings()["compare"])
    s = app.applied_settings()
    assert (s["mode"], s["compare_mode"]) == ("extended", "conventional")
    assert app.scene.ghost.visible
    assert wait_until(lambda: app.sim.tick_count > 40, 5)
    app.request("run", on=False)
    assert wait_until(lambda: not app.applied_settings()["running"])
    time.sleep(0.1)
    a, b = app.sim, app.sim2
    assert a.tick_count == b.tick_count
    assert a.exploration_ticks == b.exploration_ticks > 0
    np.testing.assert_array_equal(a.world.truth.target_position(), b.world.truth.target_position())
    assert not np.allclose(a.world.truth.q, b.world.truth.q)  # two controllers, two arms
    # paused, both arms show their true pose (running, the compared one moves every 3rd tick)
    for arm, w in ((app.scene.arm, a.world.truth), (app.scene.ghost, b.world.truth)):
        for name, T in zip(arm._moving, w.arm.frame_poses(w.q, arm._moving)):
            np.testing.assert_allclose(_world_pose(arm, name), T, atol=1e-6)
    # the main mode becoming the compared one swaps them
    app.request("set", mode="conventional")
    assert wait_until(lambda: app.applied_settings()["compare_mode"] == "extended")
    assert wait_until(lambda: app.gui_handles["compare"].value == "extended")
    assert app.gui_handles["compare"].options == ("off", *(m for m in MODES if m != "conventional"))
    app.request("set", mode="extended")
    assert wait_until(lambda: app.gui_handles["compare"].value == "conventional")
    app.gui_handles["compare"].value = "off"
    assert wait_until(lambda: not app.applied_settings()["compare"])
    assert app.sim2 is None and not app.scene.ghost.visible
    app.request("run", on=True)
    n = app.stats()["ticks"]
    assert wait_until(lambda: app.stats()["ticks"] > n + 15)  # a few status refreshes without the second arm
    assert app.stats()["fault"] is None, app.stats()["fault"]


def test_a_model_needing_more_landmarks_is_rejected_with_a_notice():
    a = DemoApp(_run(landmarks=4, calibration_marks=5, model="affine"), port=free_port(), light=True).start()
    try:
        a.gui_handles["model"].value = "projective"  # needs 5 landmarks
        assert wait_until(lambda: "needs at least 5" in a.status_text()), a.status_text()
        assert a.applied_settings()["model"] == "affine"
        assert wait_until(lambda: a.gui_handles["model"].value == "affine")  # the dropdown shows what runs
        assert a.stats()["fault"] is None
    finally:
        a.stop()


# ---------------------------------------------------------------------------- faults
def test_a_fault_in_the_control_thread_is_shown_and_pauses_the_loop(monkeypatch, capsys):
    a = DemoApp(_run(), port=free_port(), light=True).start()
    try:
        assert wait_until(lambda: a.stats()["ticks"] >= 3)

        def broken_tick():
            raise RuntimeError("injected fault")

        # this app's simulation only (the class would also break the module's shared app)
        monkeypatch.setattr(a.sim, "tick", broken_tick)
        assert wait_until(lambda: a.stats()["fault"] is not None)
        assert "injected fault" in a.stats()["fault"]
        text = a.status_text()
        assert "FAULT" in text and "injected fault" in text
        assert a.gui_handles["run"].label == "Start"
        assert not a.applied_settings()["running"]
        n = a.stats()["ticks"]
        time.sleep(0.3)
        assert a.alive and a.stats()["ticks"] == n  # paused, not dead
        assert "injected fault" in capsys.readouterr().err
        monkeypatch.undo()
        a.request("run")  # Start retries
        assert wait_until(lambda: a.stats()["ticks"] > n + 3)
        assert a.stats()["fault"] is None and "FAULT" not in a.status_text()
    finally:
        a.stop()


# ---------------------------------------------------------------------------- rate with a client
class _WsClient:
    """A minimal viser client: connects, sends one camera message, reads everything."""

    def __init__(self, port: int):
        import msgspec
        import viser
        from viser._messages import ViewerCameraMessage
        from websockets.sync.client import connect

        self.ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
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
        self.ws.send(msgspec.msgpack.encode(msg.as_serializable_dict()))
        self.received = 0
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        try:
            for _ in self.ws:
                self.received += 1
        except Exception:
            pass

    def close(self):
        self.ws.close()
        self._thread.join(timeout=5)


def test_loop_keeps_its_rate_with_a_client_connected():
    a = DemoApp(_run(), port=free_port(), light=True).start()
    client = None
    try:
        client = _WsClient(a.port)
        assert wait_until(lambda: a.stats()["clients"] == 1, 5), "the websocket client was not registered"
        time.sleep(0.5)
        n0, t0 = a.stats()["ticks"], time.perf_counter()
        time.sleep(2.0)
        n1, t1 = a.stats()["ticks"], time.perf_counter()
        rate = (n1 - n0) / (t1 - t0)
        st = a.stats()
        print(
            f"loop {rate:.1f} Hz with a client; {st['mean_tick_ms']:.2f} ms/tick "
            f"(sim {st['mean_sim_ms']:.2f}, scene {st['mean_scene_ms']:.2f}); {client.received} messages received"
        )
        assert rate >= 25.0
        assert st["rate_hz"] >= 25.0 and st["fault"] is None
        assert client.received > 40  # websocket frames (viser batches messages): the updates keep reaching it
        assert math.isfinite(st["mean_scene_ms"]) and st["mean_scene_ms"] < 15.0
    finally:
        if client is not None:
            client.close()
        a.stop()
    # closing the client never stopped the loop before stop(); after it the port is free
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # the closed connection may sit in TIME_WAIT
        s.bind(("127.0.0.1", a.port))


def test_a_lost_target_is_shown_in_the_status_and_the_images(monkeypatch):
    a = DemoApp(_run(), port=free_port(), light=True).start()
    try:
        orig = a.sim.tick

        def lost_tick():
            rec = orig()
            rec.target_ok = False  # as the tracker reports a lost target
            return rec

        monkeypatch.setattr(a.sim, "tick", lost_tick)
        assert wait_until(lambda: "TARGET LOST" in a.status_text()), a.status_text()
        img = a.panels.img_left.image
        assert wait_until(lambda: a.panels.img_left.image is not img)  # the overlays were redrawn
        im = a.panels.img_left.image.astype(int)  # RGB
        lost_red = (im[..., 0] > 245) & (im[..., 1] < 70) & (im[..., 2] < 70)  # the "lost" box and text colour
        assert lost_red.sum() > 50
        assert a.stats()["fault"] is None
    finally:
        a.stop()


# ---------------------------------------------------------------------------- the compared simulation's process
def _same_records(a, b) -> None:
    """Two runs' TickRecords agree in everything but the wall time of their ticks."""
    import dataclasses

    assert len(a) == len(b) > 0
    for ra, rb in zip(a, b):
        for f in dataclasses.fields(ra):
            if f.name != "tick_s":
                np.testing.assert_array_equal(np.asarray(getattr(ra, f.name)), np.asarray(getattr(rb, f.name)), f.name)


def test_the_compared_simulation_in_its_process_runs_as_one_in_this_process():
    from avs_viz.errors import ConfigError
    from avs_viz.sim import Simulation
    from avs_viz.viz.remote import RemoteSimulation

    run = _run(mode="conventional")
    here = Simulation(run)
    there = RemoteSimulation(run, arm=here.world.truth.arm).wait_ready()
    try:
        assert there.run_config == here.run_config and there.alive
        for i in range(80):
            if i == 40:  # a live change on both, between ticks
                assert there.apply(gain=5.0, speed_mm_s=450.0) == here.apply(gain=5.0, speed_mm_s=450.0)
            here.tick()
            there.tick()
        with pytest.raises(ConfigError):  # refused here, before anything is sent: nothing changed
            there.apply(gain=-1.0)
        here.tick()
        there.send_tick()
        there.result()
        _same_records(there.records, here.records)
        assert (there.tick_count, there.exploration_ticks, there.tracking) == (
            here.tick_count,
            here.exploration_ticks,
            here.tracking,
        ) and there.tracking
        np.testing.assert_array_equal(there.world.truth.q, here.world.truth.q)
        np.testing.assert_array_equal(there.world.truth.target_position(), here.world.truth.target_position())
        assert there.run_config == here.run_config
    finally:
        there.close()
    assert not there.alive


def test_compare_on_off_and_reset_start_and_end_the_child_process():
    import os

    from avs_viz.viz.loop import ControlLoop
    from avs_viz.viz.remote import RemoteSimulation

    def gone(pid: int) -> bool:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        return False

    loop = ControlLoop(_run(), compare="conventional").start(thread=False)
    pids = []
    try:
        steps = [(None, {}), ("reset", {}), ("compare", {"mode": "off"}), ("compare", {"mode": "dynamic-broyden"})]
        for action, params in steps:
            if action is not None:
                loop.request(action, **params)
            for _ in range(5):
                loop.tick()
            if action == "compare" and params["mode"] == "off":
                assert loop.sim2 is None and loop.modes() == ("extended",)
            else:
                assert isinstance(loop.sim2, RemoteSimulation) and loop.sim2.alive
                assert loop.sim2.tick_count == loop.sim.tick_count == 5  # started together
                np.testing.assert_array_equal(
                    loop.sim2.world.truth.target_position(), loop.sim.world.truth.target_position()
                )
                pids.append(loop.sim2._proc.pid)
            current = None if loop.sim2 is None else loop.sim2._proc.pid
            assert all(gone(p) for p in pids if p != current)  # a replaced or switched-off child has ended
            assert loop.stats()["fault"] is None, loop.stats()["fault"]
        assert loop.modes() == ("extended", "dynamic-broyden") and len(set(pids)) == 3
    finally:
        loop.close()
    assert all(gone(p) for p in pids)  # the last one ends with the loop


def test_a_failed_child_turns_the_compare_off_with_a_notice():
    import os
    import signal

    from avs_viz.viz.loop import ControlLoop

    loop = ControlLoop(_run(), compare="conventional").start(thread=False)
    try:
        loop.tick()
        proc = loop.sim2._proc
        os.kill(proc.pid, signal.SIGKILL)
        proc.join(timeout=10)  # dead before the next tick asks it
        n = loop.sim.tick_count
        # the child may have answered the tick already sent before it died: that answer is read
        # first, and the death is seen at the next tick (one tick at most)
        for k in range(1, 3):
            loop.tick()
            assert loop.sim.tick_count == n + k  # the main simulation goes on every tick
            if loop.sim2 is None:
                break
        assert loop.sim2 is None
        assert "compare off" in loop.status_text() and "ended" in loop.status_text()
        assert not loop.applied_settings()["compare"] and loop.stats()["fault"] is None
        loop.tick()
        assert loop.applied_settings()["running"]
    finally:
        loop.close()


def test_a_child_that_does_not_answer_is_given_up_not_waited_for():
    import os
    import signal

    from avs_viz.viz.remote import CompareProcessError, RemoteSimulation

    sim = RemoteSimulation(_run(), tick_timeout_s=0.5).wait_ready()
    pid = sim._proc.pid
    try:
        sim.tick()
        os.kill(pid, signal.SIGSTOP)  # alive, but never answers
        with pytest.raises(CompareProcessError, match="did not answer"):
            sim.tick()
        assert not sim.alive
        with pytest.raises(CompareProcessError):
            sim.tick()
    finally:
        sim.close()
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_a_child_whose_simulation_cannot_start_is_refused_with_its_message(monkeypatch):
    from avs_viz.errors import AVSError
    from avs_viz.sim import Simulation
    from avs_viz.viz import loop as loop_module
    from avs_viz.viz.remote import RemoteSimulation

    bad = unbuildable(RunConfig().with_(vision="geometric", mode="conventional"))
    with pytest.raises(AVSError) as here:
        Simulation(bad)
    child = RemoteSimulation(bad)
    with pytest.raises(AVSError) as there:  # the child's error, as it is raised in this process
        child.wait_ready()
    assert type(there.value) is type(here.value) and str(there.value) == str(here.value) and not child.alive

    class BrokenChild(RemoteSimulation):  # only the child's run is the one that cannot start
        def __init__(self, run, **kw):
            super().__init__(unbuildable(run), **kw)

    monkeypatch.setattr(loop_module, "RemoteSimulation", BrokenChild)
    loop = loop_module.ControlLoop(RunConfig().with_(vision="geometric")).start(thread=False)
    try:
        loop.tick()
        sim = loop.sim
        loop.request("compare", mode="conventional")
        loop.tick()
        assert loop.sim is sim and loop.sim2 is None and loop.sim.tick_count == 2  # nothing replaced, still ticking
        assert f"compare refused: {here.value}" in loop.status_text()
        assert loop.stats()["fault"] is None and not loop.applied_settings()["compare"]
    finally:
        loop.close()


def test_a_loop_behind_real_time_says_its_pace_and_plots_simulated_time():
    """A tick that takes longer than its period: the status line says the simulation's pace
    (simulated over wall seconds) as "0.NNx real time"; the plots' time stays simulated time."""
    from avs_viz.viz.loop import ControlLoop, pace_text

    loop = ControlLoop(_run()).start(thread=False)
    sim_tick = loop.sim.tick
    slow = 2.0 * loop.dt  # each tick takes two periods of wall time

    def tick():
        t_end = time.perf_counter() + slow
        out = sim_tick()
        time.sleep(max(t_end - time.perf_counter(), 0.0))
        return out

    loop.sim.tick = tick
    t0 = time.perf_counter()
    loop.run(num_steps=25)  # paced by run(): behind, it does not wait
    wall = time.perf_counter() - t0
    st = loop.stats()
    expected = 25 * loop.dt / wall  # simulated over wall seconds
    assert 0.4 < st["pace"] < 0.55 and abs(st["pace"] - expected) < 0.05, (st["pace"], expected)
    line = loop.status_lines()
    assert f"{st['pace']:.2f}x real time" in line
    h = np.asarray(loop.history)
    np.testing.assert_allclose(np.diff(h[:, 0]), loop.dt, rtol=1e-9)  # the plots' x: simulated seconds
    assert pace_text(1.0) == pace_text(None) == "" and "0.53x real time" in pace_text(0.53)


def test_keep_pace_drops_the_images_rate_first_when_behind_real_time():
    """With ``keep_pace`` a loop behind real time refreshes its camera images at IMAGE_HZ
    times its pace (and says so); without it, at IMAGE_HZ whatever the pace."""
    from avs_viz.viz.loop import IMAGE_HZ, ControlLoop

    refreshes = {}
    for keep in (False, True):
        loop = ControlLoop(_run(), keep_pace=keep).start(thread=False)
        sim_tick, n = loop.sim.tick, [0]

        def tick(sim_tick=sim_tick, dt=loop.dt):
            t_end = time.perf_counter() + 2.0 * dt  # each tick takes two periods
            out = sim_tick()
            time.sleep(max(t_end - time.perf_counter(), 0.0))
            return out

        def images(n=n):
            n[0] += 1

        loop.sim.tick, loop._view_images = tick, images
        try:
            loop.run(num_steps=30)
            pace = loop.stats()["pace"]
            assert 0.05 < pace < 0.9, pace  # about 0.5 (slower under load)
            if keep:
                assert loop.image_hz() == pytest.approx(IMAGE_HZ * pace)
                assert f"images at {IMAGE_HZ * pace:.1f} Hz to keep pace" in loop.status_lines()
            else:
                assert loop.image_hz() == IMAGE_HZ and "to keep pace" not in loop.status_lines()
            refreshes[keep] = n[0]
        finally:
            loop.close()
    assert refreshes[True] < 0.8 * refreshes[False], refreshes
