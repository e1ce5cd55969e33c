"""The demo's request path under random use: the GUI always shows what the control thread runs.

Random sequences of the requests the GUI's callbacks send (every live setting with good,
out-of-range, empty and non-numeric values; run, pause, step, reset, compare with each
choice, rays, Enter in a folder) are drained by the loop's ``tick()``, driven here without
the control thread so the test is deterministic. After every drained batch: each widget
shows the applied value, the simulations run exactly the applied settings, compare agrees
between the dropdown, the plots, the scene and the second simulation, and no refused value
became a fault.
"""

import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run from a checkout without installing the package
    sys.path.insert(0, str(ROOT))

from _util import unbuildable  # noqa: E402

from avs_viz.config import MODES, RunConfig  # noqa: E402
from avs_viz.viz.app import DemoApp  # noqa: E402
from avs_viz.viz.loop import coerce, live_value  # noqa: E402
from avs_viz.viz.panels import NUDGE_S, slider_shows  # noqa: E402
from avs_viz.viz.widgets import LIVE_SETTINGS  # noqa: E402

BAD_TEXT = ("", "   ", "abc", "1,5", "nan", "inf", "-inf", "1e999")


def _value(rng: np.random.Generator, s):
    """A value as a widget (or a hand-typed box) may send for setting ``s``: mostly good, often bad."""
    kind = rng.integers(6)
    if s.choices:
        if kind < 4:
            return str(rng.choice(s.choices))
        return str(rng.choice(["", "bogus", s.choices[0].upper()]))
    if kind == 0:  # on the slider's grid
        return float(s.low + s.step * rng.integers(0, int(round((s.high - s.low) / s.step)) + 1))
    if kind == 1:  # typed as text
        return f"{rng.uniform(s.low, s.high):.3f}"
    if kind == 2:  # out of range (the config decides; some of these are accepted, e.g. a faster target)
        return float(rng.choice([-1.0, s.high * 1e3, 1e9, -1e-3]))
    if kind == 3:
        return str(rng.choice(BAD_TEXT))
    if kind == 4:
        return rng.choice([None, True, float("nan")])
    return float(s.low)


def _requests(rng: np.random.Generator):
    """One batch: 1 to 4 requests as the callbacks send them."""
    out = []
    for _ in range(rng.integers(1, 5)):
        r = rng.random()
        if r < 0.6:
            s = LIVE_SETTINGS[rng.integers(len(LIVE_SETTINGS))]
            out.append(("set", {s.name: _value(rng, s)}))
        elif r < 0.7:
            out.append(("run", {} if rng.random() < 0.3 else {"on": bool(rng.integers(2))}))
        elif r < 0.75:
            out.append(("step", {}))
        elif r < 0.8:
            out.append(("reset", {}))
        elif r < 0.9:
            out.append(("compare", {"mode": str(rng.choice(["off", *MODES, "bogus"]))}))
        elif r < 0.95:
            out.append(("rays", {"on": bool(rng.integers(2))}))
        else:
            out.append(("resync", {"folder": str(rng.choice(sorted({s.folder for s in LIVE_SETTINGS})))}))
    return out


def _check_consistent(app: DemoApp) -> None:
    """What the widgets, the plots, the scene and the simulations show is what was applied."""
    a = app.applied_settings()
    h = app.gui_handles
    nudged = app.panels.nudged  # Enter in a folder: its sliders show a neighbour for a moment
    for s in LIVE_SETTINGS:
        # a slider shows a value it cannot hold (None: derived, inf: no bound) at an end, and says so
        shown, label = (a[s.name], s.label) if s.choices else slider_shows(s, a[s.name])
        if s.name in nudged:
            assert nudged[s.name] == shown, s.name
        else:
            assert h[s.name].value == shown, (s.name, h[s.name].value, a[s.name])
        assert h[s.name].label == label
        assert live_value(app.sim.run_config, s.name) == a[s.name], s.name
        if s.name != "mode" and app.sim2 is not None:
            assert live_value(app.sim2.run_config, s.name) == a[s.name], s.name
        if not s.choices:  # the slider's range shows the value
            assert h[s.name].min <= shown <= h[s.name].max
    assert a["compare"] == (app.sim2 is not None)
    assert h["compare"].value == (a["compare_mode"] or "off")
    assert a["mode"] not in h["compare"].options and set(h["compare"].options) == {"off", *MODES} - {a["mode"]}
    modes = (a["mode"],) + ((a["compare_mode"],) if a["compare"] else ())
    assert app.modes() == modes
    assert app.panels.plot_modes == modes
    for plot in app.panels.plots.values():
        assert len(plot.series) == len(plot.data) == 1 + len(modes)
        assert [s["label"].split(" ")[0].rstrip(":") for s in plot.series[1:]] == list(modes)
    if app.sim2 is not None:
        assert app.sim2.run_config.controller.mode == a["compare_mode"] != a["mode"]
        assert app.sim2.tick_count == app.sim.tick_count  # they started together
    assert app.scene.ghost.visible == a["compare"]
    assert app.scene.rays.visible == a["rays"]
    assert h["run"].label == ("Pause" if a["running"] else "Start")
    assert app.stats()["fault"] is None, app.stats()["fault"]


@pytest.mark.parametrize("seed, in_process", [(0, False), (1, True)])
def test_random_requests_leave_the_gui_showing_what_runs(seed, in_process):
    """Seeds 0 and 1: two independent sequences, any seed must pass; the first with the compared
    simulation in its own process (the demo's way), the second on a thread of this one (the fallback)."""
    from avs_viz.viz.remote import RemoteSimulation

    rng = np.random.default_rng(seed)
    app = DemoApp(RunConfig(seed=seed).with_(vision="geometric"), port=0, light=True)
    app.compare_in_process = in_process
    app.start(thread=False)
    try:
        refused = compared = 0
        for _ in range(250):
            for action, params in _requests(rng):
                app.request(action, **params)
            app.tick()
            refused += "refused" in app.status_text()
            _check_consistent(app)
            compared += app.sim2 is not None
            assert app.sim2 is None or isinstance(app.sim2, RemoteSimulation) != in_process
            for _ in range(rng.integers(0, 3)):  # a few plain ticks between batches
                app.tick()
        assert refused > 20  # the sequence did try bad values
        assert compared > 20  # and ran with a compared simulation
        time.sleep(NUDGE_S + 0.05)
        app.tick()
        assert not app.panels.nudged  # every re-sent box is back on its applied value
        _check_consistent(app)
    finally:
        app.close()


def test_coerce_refuses_what_is_not_a_number_of_the_setting():
    speed = next(s for s in LIVE_SETTINGS if s.name == "speed_mm_s")
    latency = next(s for s in LIVE_SETTINGS if s.name == "latency_ticks")
    assert coerce(speed, " 600 ") == 600.0 and coerce(speed, 600) == 600.0
    assert coerce(latency, 2.0) == 2 and isinstance(coerce(latency, "3"), int)
    for bad in (*BAD_TEXT, None, True, float("nan"), [1.0]):
        with pytest.raises(Exception, match="number|empty") as e:
            coerce(speed, bad)
        assert e.type.__name__ == "ConfigError"
    with pytest.raises(Exception, match="whole number"):
        coerce(latency, 2.5)


def test_a_reset_or_compare_that_cannot_start_leaves_the_running_simulation(monkeypatch):
    from avs_viz.viz import loop as loop_module

    app = DemoApp(RunConfig().with_(vision="geometric"), port=0, light=True)
    app.start(thread=False)
    try:
        for _ in range(5):
            app.tick()
        # from now on every new simulation, here or in the compare's child, cannot start
        real_sim, real_remote = loop_module.Simulation, loop_module.RemoteSimulation
        monkeypatch.setattr(loop_module, "Simulation", lambda run, **kw: real_sim(unbuildable(run), **kw))

        class BrokenChild(real_remote):
            def __init__(self, run, **kw):
                super().__init__(unbuildable(run), **kw)

        monkeypatch.setattr(loop_module, "RemoteSimulation", BrokenChild)
        sim, n = app.sim, app.sim.tick_count
        app.request("reset")
        app.tick()
        assert app.sim is sim and app.sim.tick_count == n + 1  # not replaced, still ticking
        assert "reset refused" in app.status_text()
        assert app.stats()["fault"] is None
        app.gui_handles["compare"].value = "conventional"  # as the browser does: the callback queues it
        app.tick()
        assert app.sim is sim and app.sim2 is None
        assert app.gui_handles["compare"].value == "off"  # the dropdown is put back
        assert "compare refused" in app.status_text()
        assert app.stats()["fault"] is None and app.applied_settings()["running"]
        _check_consistent(app)
    finally:
        app.close()


def test_an_unexpected_exception_is_a_fault_with_its_traceback(capsys, monkeypatch):
    app = DemoApp(RunConfig().with_(vision="geometric"), port=0, light=True)
    app.start(thread=False)
    try:
        app.tick()

        def broken(*a, **k):
            raise RuntimeError("injected")

        monkeypatch.setattr(app.sim, "apply", broken)
        app.request("set", gain=5.0)
        app.tick()
        assert "injected" in (app.stats()["fault"] or "")
        assert "Traceback" in capsys.readouterr().err
        assert not app.applied_settings()["running"] and "FAULT" in app.status_text()
    finally:
        app.close()


def test_a_project_error_in_a_tick_is_a_one_line_notice(capsys, monkeypatch):
    from avs_viz.errors import AVSError

    app = DemoApp(RunConfig().with_(vision="geometric"), port=0, light=True)
    app.start(thread=False)
    try:
        monkeypatch.setattr(app.sim, "tick", lambda: (_ for _ in ()).throw(AVSError("the target left the images")))
        app.tick()
        err = capsys.readouterr().err
        assert "the target left the images" in err and "Traceback" not in err
        assert "the target left the images" in app.status_text() and not app.applied_settings()["running"]
        assert math.isfinite(app.stats()["mean_tick_ms"])
    finally:
        app.close()
