"""The demo's GUI: the status line, the run controls, one widget per live setting (built from
:data:`avs_viz.viz.widgets.WIDGETS`), the camera images and the plots.

Every callback only queues a request (``request(action, **params)``); the control thread
applies it and then calls :meth:`Panels.show` with what it applied, which puts each widget
to that value. Values the control thread writes do not come back as requests (a
thread-local flag marks them). A folder's sliders sit in a borderless viser form, so Enter
in one of their number boxes sends a ``"resync"``: the boxes then show the applied value
again even when the browser sent nothing (viser's client sends nothing for an empty or
non-numeric box, and a box redraws only when its value changes, so the loop shows a
neighbouring value for :data:`NUDGE_S` first).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from .loop import COMPARE_OFF, compare_choices
from .widgets import WIDGETS

MAIN_COLOR, GHOST_COLOR = "#1f77b4", "#ff7f0e"
PLOTS = (
    ("err", "left-image error |x - x_od| [px]"),
    ("vstif", "VSTIF error [px]"),
    ("jac", "Jacobian error |J_hat - J| / |J|"),
)
#: each plot's y-axis label, with its unit (the Jacobian's error is relative, without one)
Y_LABELS = {"err": "error [px]", "vstif": "error [px]", "jac": "relative error"}
PLOT_HEIGHT = 150  # [px] tall enough for several y ticks under the title and the legend
AXIS_FONT = "10px sans-serif"


def axes_of(key: str) -> tuple[dict, dict]:
    """uPlot axes of plot ``key``: time below, and on the left a y-axis with its label and unit
    and ticks at least 14 px apart (uPlot's default of 30 px left a plot of 100 px with one
    labelled tick, 0). The tick values are uPlot's own, from the auto-ranged scale."""
    x = {"scale": "x", "label": "t [s]", "labelSize": 14, "labelFont": AXIS_FONT, "font": AXIS_FONT, "size": 24}
    y = {
        "scale": "y",
        "label": Y_LABELS[key],
        "labelSize": 14,
        "labelFont": AXIS_FONT,
        "font": AXIS_FONT,
        "size": 44,
        "space": 14,
        "grid": {"show": True, "width": 0.5},
    }
    return x, y


NUDGE_S = 0.3  # [s] a re-sent box shows a neighbouring value this long before the applied one
LEGEND = (
    "<small>yellow box: tracked target · cyan: tracked landmarks (orange: left out of this fit, "
    "red x: rejected as moving, grey x: lost) · green +: desired x_od · magenta ring: predicted VSTIF x' · "
    "white +: true VSTIF (truth)</small>"
)


def filled(y: np.ndarray) -> np.ndarray:
    """Forward- then back-filled copy of ``y`` (zeros when nothing is finite)."""
    ok = np.isfinite(y)
    if not ok.any():
        return np.zeros_like(y)
    idx = np.where(ok, np.arange(len(y)), 0)
    np.maximum.accumulate(idx, out=idx)
    out = y[idx]
    first = int(np.argmax(ok))
    out[:first] = y[first]
    return out


def slider_shows(s, value) -> tuple[float, str]:
    """What the slider of setting ``s`` shows for ``value``: the number and the label. A value
    no slider can hold (``None``: derived from other settings; infinite: no bound) puts the
    slider at its low (``None``, ``-inf``) or high end (``inf``) and says so in the label."""
    if value is None:
        return s.low, f"{s.label} (auto)"
    if math.isinf(value):
        return (s.high, f"{s.label} (none)") if value > 0 else (s.low, f"{s.label} (none)")
    return value, s.label


def series_of(key: str, modes: tuple[str, ...]) -> tuple[dict, ...]:
    """uPlot series of plot ``key``: time, then one per running mode (the main one first).

    Only extended AVS has a VSTIF: another mode's VSTIF series is hidden, but never every
    series of a plot. A y scale with no shown series has no range (``min`` null); when new
    series options hide the last shown one, viser's client keeps the chart and updates it in
    place, uPlot skips the axes' tick pass for the unset scale but still draws them from
    ticks it no longer has (``axis._found`` null), and the page throws "object null is not
    iterable" (seen on the first Mode = conventional pick with no compared arm). So the main
    series then stays shown (its filled data, zeros) and says "no VSTIF".
    """
    out = [{"label": "t [s]"}]
    none = [key == "vstif" and m != "extended" for m in modes]  # nothing to draw for it
    for i, m in enumerate(modes):
        label = m if i == 0 else f"{m} (translucent arm)"
        out.append(
            {
                "label": label + (": no VSTIF" if none[i] else ""),
                "stroke": (MAIN_COLOR, GHOST_COLOR)[min(i, 1)],
                "width": 1.5,
                "show": not none[i] or (i == 0 and all(none)),
            }
        )
    return tuple(out)


class Panels:
    """The GUI of one server.

    Args:
        server: the viser server.
        request: the loop's :meth:`~avs_viz.viz.loop.ControlLoop.request`.
        applied: the applied settings the widgets start from.
        image_size: the shown camera images' size ``(w, h)`` [px].
    """

    def __init__(
        self,
        server: viser.ViserServer,
        request: Callable[..., None],
        applied: dict[str, Any],
        image_size: tuple[int, int],
    ):
        gui = server.gui
        self.server, self._request = server, request
        self._local = threading.local()  # .writing: the control thread is putting widgets to applied values
        self._nudged: dict[str, tuple[float, Any]] = {}  # name -> (restore time, applied value)
        self.folders: dict[str, list[str]] = {}
        self.handles: dict[str, Any] = {}
        gui.configure_theme(control_width="medium", show_share_button=False, brand_color=(31, 119, 180))
        self.status = gui.add_markdown("starting...")
        with gui.add_folder("Run"):
            self.run = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
            self.step = gui.add_button(
                "Step once", icon=viser.Icon.PLAYER_TRACK_NEXT, disabled=True, hint="one tick while paused"
            )
            self.reset = gui.add_button(
                "Reset",
                icon=viser.Icon.REFRESH,
                hint="re-initialise the Jacobian estimate (explore again), as a restart would",
            )
            self.compare = gui.add_dropdown(
                "Compare with",
                compare_choices(applied["mode"]),
                initial_value=applied["compare_mode"] or COMPARE_OFF,
                hint="a second, translucent arm running another mode on the same target",
            )
            self.rays = gui.add_checkbox("Camera rays", applied["rays"], hint="lines from each camera to the target")
        self.run.on_click(lambda _: self._send("run"))
        self.step.on_click(lambda _: self._send("step"))
        self.reset.on_click(lambda _: self._send("reset"))
        self.compare.on_update(lambda e: self._send("compare", mode=e.target.value))
        self.rays.on_update(lambda e: self._send("rays", on=bool(e.target.value)))
        self.settings = {s.name: s for s in WIDGETS}
        for s in WIDGETS:
            self.folders.setdefault(s.folder, []).append(s.name)
        for folder, names in self.folders.items():
            with gui.add_folder(folder):
                form = None
                for s in (x for x in WIDGETS if x.name in names):
                    if s.choices:  # a dropdown needs no form: a pick is sent whole, never half-typed
                        form = None
                        self.handles[s.name] = h = self._widget(gui, s, applied[s.name])
                    else:  # consecutive sliders share a borderless form
                        if form is None:
                            form = gui.add_form(None)
                            form.on_submit(lambda _, f=folder: self._send("resync", folder=f))
                        with form:
                            self.handles[s.name] = h = self._widget(gui, s, applied[s.name])
                    h.on_update(self._setter(s.name))
        self.handles.update(run=self.run, step=self.step, reset=self.reset, compare=self.compare, rays=self.rays)

        # live panels, docked on the left: the camera images above, the plots below
        blank = np.zeros((image_size[1], image_size[0], 3), np.uint8)
        self._panel_cams = gui.add_panel()
        with self._panel_cams.add_tab("Cameras", viser.Icon.CAMERA):
            self.img_left = gui.add_image(blank, label="left camera", format="jpeg", jpeg_quality=75)
            self.img_right = gui.add_image(blank, label="right camera", format="jpeg", jpeg_quality=75)
            gui.add_markdown(LEGEND)
            self.summary = gui.add_markdown("")
        self._panel_plots = gui.add_panel()
        self.plot_modes: tuple[str, ...] = (applied["mode"],)
        with self._panel_plots.add_tab("Plots (last 20 s)", viser.Icon.CHART_LINE):
            self.plots = {
                key: gui.add_uplot(
                    (np.zeros(2), np.zeros(2)),
                    series_of(key, self.plot_modes),
                    title=title,
                    height=PLOT_HEIGHT,
                    legend={"show": True, "live": False},
                    cursor={"show": False},
                    scales={"x": {"time": False, "auto": True}, "y": {"auto": True}},
                    axes=axes_of(key),
                )
                for key, title in PLOTS
            }
        self._panel_cams.dock_left()
        self._panel_cams.set_width(330)
        gui.main_panel.dock_right()
        gui.main_panel.set_width(330)
        self._panel_plots.dock_below(gui.main_panel)

    @staticmethod
    def _widget(gui, s, value):
        """A dropdown for a setting with choices, else a slider (widened to show ``value``)."""
        if s.choices:
            return gui.add_dropdown(s.label, s.choices, initial_value=value, hint=s.hint or None)
        cast = int if s.integer else float
        shown, label = slider_shows(s, value)
        return gui.add_slider(
            label, cast(min(s.low, shown)), cast(max(s.high, shown)), cast(s.step), cast(shown), hint=s.hint or None
        )

    # ------------------------------------------------------------------ GUI -> loop (viser's threads)
    def _send(self, action: str, **params) -> None:
        if not getattr(self._local, "writing", False):  # not a value the control thread is writing back
            self._request(action, **params)

    def _setter(self, name: str):
        def on_update(event) -> None:
            self._send("set", **{name: event.target.value})  # as it came: the loop checks it

        return on_update

    # ------------------------------------------------------------------ loop -> GUI (control thread)
    def _write(self, handle, **props) -> None:
        self._local.writing = True
        try:
            for k, v in props.items():
                if getattr(handle, k) != v:
                    setattr(handle, k, v)
        finally:
            self._local.writing = False

    def show(self, applied: dict[str, Any], resync: set[str] = frozenset()) -> None:
        """Put every widget to the applied value; the boxes of the folders in ``resync`` are
        first shown a neighbouring value for :data:`NUDGE_S` so the browser redraws them."""
        now = time.monotonic()
        running = applied["running"]
        with self.server.atomic():
            self._write(
                self.run,
                label="Pause" if running else "Start",
                icon=viser.Icon.PLAYER_PAUSE if running else viser.Icon.PLAYER_PLAY,
            )
            self._write(self.step, disabled=running)
            choices = compare_choices(applied["mode"])
            if tuple(self.compare.options) != choices:
                self._write(self.compare, options=choices)
            self._write(self.compare, value=applied["compare_mode"] or COMPARE_OFF)
            self._write(self.rays, value=applied["rays"])
            for name, h in ((n, self.handles[n]) for names in self.folders.values() for n in names):
                value = applied[name]
                if isinstance(h, viser.GuiSliderHandle):
                    value, label = slider_shows(self.settings[name], value)
                    value = type(h.value)(value)
                    self._write(h, min=min(h.min, value), max=max(h.max, value), label=label)
                    if any(name in self.folders.get(f, ()) for f in resync):
                        near = value + h.step if value + h.step <= h.max else value - h.step
                        self._write(h, value=type(h.value)(near))
                        self._nudged[name] = (now + NUDGE_S, value)
                        continue
                self._nudged.pop(name, None)
                self._write(h, value=value)

    def poll(self, now_monotonic: float) -> None:
        """Put re-sent boxes back to their applied value once :data:`NUDGE_S` has passed."""
        due = [n for n, (t, _) in self._nudged.items() if now_monotonic >= t]
        for name in due:
            self._write(self.handles[name], value=self._nudged.pop(name)[1])

    @property
    def nudged(self) -> dict[str, Any]:
        """Sliders showing a neighbouring value for a moment: name -> the applied value they return to."""
        return {n: v for n, (_, v) in self._nudged.items()}

    def show_status(self, text: str) -> None:
        self.status.content = text

    def show_images(self, left: np.ndarray, right: np.ndarray) -> None:
        self.img_left.image = left
        self.img_right.image = right

    def show_plots(self, h: np.ndarray, modes: tuple[str, ...]) -> None:
        """Plots from the history ``h`` (N, 1 + 3 * len(modes)): t, then (error, VSTIF, J) per mode;
        with fewer than 2 rows the plots are cleared (their series still follow ``modes``)."""
        empty = len(h) < 2
        if empty:
            h = np.zeros((2, 1 + 3 * len(modes)))
        with self.server.atomic():
            for k, plot in enumerate(self.plots.values()):
                # uPlot loses its y scale on a NaN at either end of a shown series: start at the
                # first finite sample of the main series, fill the gaps (VSTIF and Jacobian
                # errors are not defined on every tick)
                ok = np.flatnonzero(np.isfinite(h[:, 1 + k]))
                rows = h[ok[0] :] if ok.size else h
                if len(rows) < 2:
                    rows = h[-2:]
                plot.data = (rows[:, 0].copy(), *(filled(rows[:, 1 + 3 * i + k]) for i in range(len(modes))))
                if modes != self.plot_modes:
                    plot.series = series_of(list(self.plots)[k], modes)
            self.plot_modes = modes
        if empty:
            self.summary.content = ""
            return
        parts = []
        for i, m in enumerate(modes):
            e = h[:, 1 + 3 * i][np.isfinite(h[:, 1 + 3 * i])]
            if e.size:
                parts.append(f"**{m}** mean {e.mean():.1f} px, max {e.max():.1f} px")
        self.summary.content = f"Left-image error over the last {h[-1, 0] - h[0, 0]:.0f} s: " + " · ".join(parts)
