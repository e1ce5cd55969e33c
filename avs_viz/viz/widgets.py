"""The demo's widget table: which live settings the page shows, where, and how.

Each row refers to a setting of the schema by its path (``avs_viz.config.SCHEMA``): its
meaning, type, range and choices are the schema's; the row adds only what a page needs (a
label, a folder, a slider's range and step). The schema knows nothing of widgets; a setting
is live (may change on a running simulation) by its own declaration, and every live
setting has a row here (``tests/test_viz.py`` checks both ways).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..config import SCHEMA


@dataclass(frozen=True)
class Widget:
    """One widget of the demo's controls.

    Attributes:
        path: the setting's path (``world.speed_mm_s``).
        label: the widget's label (units in brackets).
        folder: the GUI folder the widget sits in.
        low, high, step: for a number, the slider's range and step (the configuration's own
            validation decides what is accepted; the slider widens to show a larger value).
        hint: the widget's tooltip (default: the setting's help).
    """

    path: str
    label: str
    folder: str
    low: float = 0.0
    high: float = 1.0
    step: float = 0.1
    hint: str = ""

    def __post_init__(self):
        e = SCHEMA.get(self.path)
        if e is None or not e.setting.live:
            raise ValueError(f"widget {self.label!r}: {self.path} is not a live setting of the schema")
        if not self.hint:
            object.__setattr__(self, "hint", e.setting.help)

    @property
    def name(self) -> str:
        """The setting's field name (what ``Simulation.apply`` takes)."""
        return SCHEMA[self.path].name

    @property
    def side(self) -> str:
        """Who owns the value: ``"world"`` or ``"controller"``."""
        return SCHEMA[self.path].owner

    @property
    def choices(self) -> tuple:
        """For a dropdown, the allowed values; empty for a number."""
        return SCHEMA[self.path].setting.options

    @property
    def integer(self) -> bool:
        """A whole-number setting (the value is an ``int``)."""
        return SCHEMA[self.path].kind == "int"


#: Every widget, in the order the demo shows them.
WIDGETS: tuple[Widget, ...] = (
    Widget("world.speed_mm_s", "Speed [mm/s]", "Target", low=0.0, high=1500.0, step=10.0),
    Widget("world.path", "Path", "Target"),
    Widget("world.noise_px", "Pixel noise [px]", "Target", low=0.0, high=3.0, step=0.05),
    Widget("controller.mode", "Mode", "Controller"),
    Widget("controller.model", "Transition model", "Controller"),
    Widget("controller.gain", "Gain K [1/s]", "Controller", low=0.0, high=30.0, step=0.5),
    Widget("controller.rho", "Forgetting rho", "Controller", low=0.8, high=1.0, step=0.005),
    Widget("controller.latency_ticks", "Latency [ticks]", "Controller", low=0, high=5, step=1),
    Widget("controller.damping", "Damping", "Advanced", low=0.0, high=0.5, step=0.01),
    Widget("controller.null_gain", "Null-space gain [1/s]", "Advanced", low=0.0, high=5.0, step=0.1),
    Widget("controller.u_max", "Speed clamp", "Advanced", low=0.05, high=1.0, step=0.05),
    Widget("controller.landmark_gate_px", "Landmark gate [px]", "Advanced", low=0.1, high=10.0, step=0.1),
    Widget("controller.broyden_alpha", "Broyden step", "Advanced", low=0.05, high=1.0, step=0.05),
    # the plant of real hardware (docs/hardware.md), in the settings' own units (seconds)
    Widget(
        "world.plant",
        "Plant preset",
        "Hardware",
        hint="ideal: the ideal world; paper: a 30 Hz PA10-class set-up (sets every value below)",
    ),
    Widget("world.servo_tau_s", "Servo lag [s]", "Hardware", low=0.0, high=0.2, step=0.002),
    Widget("world.accel_limit", "Accel limit [rad/s^2]", "Hardware", low=0.5, high=50.0, step=0.5),
    Widget("world.plant_delay_s", "Plant delay [s]", "Hardware", low=0.0, high=0.2, step=0.001),
    Widget("world.exposure_s", "Exposure [s]", "Hardware", low=0.0, high=0.04, step=0.001),
    Widget("world.distortion_k1", "Distortion k1", "Hardware", low=-0.2, high=0.2, step=0.01),
    Widget("world.target_accel", "Target accel [m/s^2]", "Hardware", low=1.0, high=50.0, step=0.5),
    Widget("world.frame_drop", "Frame drop", "Hardware", low=0.0, high=0.5, step=0.01),
)

#: the older name of :data:`WIDGETS`
LIVE_SETTINGS = WIDGETS
#: the older name of :class:`Widget`
LiveSetting = Widget
