"""The simulated truth's settings: the world (arm, rig, scene, target, vision) and its plant.

Every field is declared once with :func:`avs_viz.settings.setting`; its dotted path is
``world.<field>`` (``avs_viz.config.SCHEMA``). The plant of real hardware is declared on
:class:`PlantConfig` (what :class:`~avs_viz.world.plant.JointPlant` runs) and mirrored, under
the same declaration, by :class:`WorldConfig`'s flat fields (``world.servo_tau_s``, ...);
``world.plant`` names the preset they came from (:data:`PLANT_PRESETS`). The controller is
told none of this.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

from ..errors import ConfigError
from ..settings import check_fields, parse_occlusion, setting
from .lens import check_distortion

#: the worlds a run can happen in: avs-viz's own (Pinocchio kinematics under the plant model) and MuJoCo's
ENGINES = ("kinematic", "mujoco")
PATHS = ("line", "circle", "eight", "random", "depth", "lissajous")
VISIONS = ("render", "geometric")
ARMS = ("panda", "ur5")

#: The :class:`WorldConfig` fields of the physical set-up (arm, stereo rig, marks, the
#: target's start): what ``assets/scenes/default.toml`` spells out. A scene file may hold any
#: setting (``avs_viz.config``); these are the ones every scene describes.
SCENE_FIELDS = (
    "arm",
    "focal_px",
    "width",
    "height",
    "baseline",
    "vergence_m",
    "landmarks",
    "calibration_marks",
    "landmark_distance",
    "marker_size",
    "target_distance",
    "target_size",
)


@dataclass(frozen=True)
class PlantConfig:
    """What the hardware does that an ideal simulation leaves out; the controller is told none of it.

    ``delay_s``: a command computed from an image taken at ``t`` takes effect at
    ``t + delay_s``; ``None`` is the controller's ``latency_ticks * dt`` (the ideal world,
    where the controller is told the true delay). ``exposure_s``: an image taken at ``t``
    integrates ``[t - exposure_s, t]`` (its mean time lags ``t`` by half of it).
    ``distortion_k1``: OpenCV's radial ``k1`` on normalised coordinates
    (:mod:`avs_viz.world.lens`). ``target_accel``: the line's reversals
    (:class:`avs_viz.world.paths.LinePath`).
    """

    servo_tau_s: float = setting(
        0.0,
        help="time constant of each joint's first-order velocity lag (0: ideal)",
        unit="s",
        low=0.0,
        high=1.0,
        alias="servo_lag",
        alias_unit="ms",
        alias_scale=1e-3,
        unset=True,
        live=True,
        metavar="MS",
    )
    accel_limit: float = setting(
        math.inf,
        help="bound on each joint's acceleration (inf: none)",
        unit="rad/s^2",
        low=0.0,
        low_open=True,
        inf_ok=True,
        alias="accel_limit",
        unset=True,
        live=True,
        metavar="RAD_S2",
    )
    delay_s: float | None = setting(
        None,
        help="true time from an image's exposure to its command taking effect, not whole ticks",
        unit="s",
        low=0.0,
        high=1.0,
        alias="plant_delay",
        alias_unit="ms",
        alias_scale=1e-3,
        unset=True,
        live=True,
        none_means="the controller's latency_ticks * dt (it is told the truth)",
        metavar="MS",
    )
    exposure_s: float = setting(
        0.0,
        help="exposure time: motion blur in rendered images, the exposure's midpoint in geometric vision",
        unit="s",
        low=0.0,
        high=0.1,
        alias="exposure",
        alias_unit="ms",
        alias_scale=1e-3,
        unset=True,
        live=True,
        metavar="MS",
    )
    distortion_k1: float = setting(
        0.0,
        help="radial lens distortion k1 of both cameras on normalised coordinates (negative: barrel)",
        low=-0.5,
        high=0.5,
        alias="distortion",
        unset=True,
        live=True,
        metavar="K1",
    )
    target_accel: float = setting(
        math.inf,
        help="the line path's reversals at this acceleration; speed is then the cruise speed (inf: instant)",
        unit="m/s^2",
        low=0.0,
        low_open=True,
        inf_ok=True,
        alias="target_accel",
        unset=True,
        live=True,
        metavar="M_S2",
    )
    frame_drop: float = setting(
        0.0,
        help="probability that an image pair is lost (the tracker and the controller see nothing that tick)",
        low=0.0,
        high=1.0,
        high_open=True,
        alias="frame_drop",
        unset=True,
        live=True,
        metavar="P",
    )

    def __post_init__(self):
        check_fields(self)

    @property
    def ideal_drive(self) -> bool:
        """No lag and no acceleration bound: the joints move at the (clipped) command."""
        return self.servo_tau_s == 0.0 and math.isinf(self.accel_limit)

    def delay(self, dt: float, latency_ticks: int) -> float:
        """The true camera-to-command delay [s]: ``delay_s``, or ``latency_ticks * dt`` when it is ``None``."""
        return latency_ticks * dt if self.delay_s is None else float(self.delay_s)

    def with_(self, **changes) -> PlantConfig:
        """A copy with ``changes`` (validated); an unknown name is a :class:`ConfigError`."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ConfigError(f"unknown plant setting {', '.join(sorted(unknown))}")
        return replace(self, **changes)


#: ``ideal``: the ideal world. ``paper``: a 30 Hz PA10-class set-up; the reasons and sources
#: for each value are in ``docs/hardware.md`` (what is sourced, what is assumed).
PLANT_PRESETS: dict[str, PlantConfig] = {
    "ideal": PlantConfig(),
    "paper": PlantConfig(
        servo_tau_s=0.016,
        accel_limit=7.5,
        delay_s=0.050,
        exposure_s=1.0 / 60.0,
        distortion_k1=-0.05,
        target_accel=5.0,
        frame_drop=0.0,
    ),
}

#: the plant presets' names (``world.plant``, ``--plant``, the Hardware folder's dropdown)
PLANTS = tuple(PLANT_PRESETS)

#: :class:`WorldConfig`'s plant fields and the :class:`PlantConfig` field each one mirrors
PLANT_FIELDS = {
    "servo_tau_s": "servo_tau_s",
    "accel_limit": "accel_limit",
    "plant_delay_s": "delay_s",
    "exposure_s": "exposure_s",
    "distortion_k1": "distortion_k1",
    "target_accel": "target_accel",
    "frame_drop": "frame_drop",
}

_PLANT_DECL = {f.name: f for f in fields(PlantConfig)}


def _plant_field(name: str):
    """A :class:`WorldConfig` field mirroring :class:`PlantConfig`'s ``name``: its default and declaration."""
    f = _PLANT_DECL[name]
    return field(default=f.default, metadata=f.metadata)


def plant_preset(name: str) -> dict:
    """The :class:`WorldConfig` fields of plant preset ``name`` (``plant`` included), to pass to ``with_``."""
    if name not in PLANT_PRESETS:
        raise ConfigError(f"unknown plant {name!r}; choose one of {', '.join(PLANTS)}")
    p = PLANT_PRESETS[name]
    return {"plant": name, **{w: getattr(p, f) for w, f in PLANT_FIELDS.items()}}


def _occlusions(texts) -> dict:
    """``--occlude`` values (one text or a list of them) as ``occlusions``."""
    items = [texts] if isinstance(texts, str) else list(texts)
    if not all(isinstance(t, str) for t in items):
        raise ConfigError(f"occlude takes WHAT:T0-T1 texts, e.g. target:2-3, got {texts!r}")
    return {"occlusions": tuple(parse_occlusion(t) for t in items)}


def _moving_landmark(text) -> dict:
    """``--moving-landmark I[@T0]`` as ``moving_landmark`` and ``moving_landmark_start``."""
    idx, _, t0 = str(text).partition("@")
    try:
        return {
            "moving_landmark": int(idx),
            "moving_landmark_start": float(t0) if t0 else WorldConfig.moving_landmark_start,
        }
    except ValueError:
        raise ConfigError(f"bad moving_landmark {text!r}: expected I or I@T0, e.g. 3 or 3@2.5") from None


@dataclass(frozen=True)
class WorldConfig:
    """The simulated truth: arm, rig, scene, target and vision (each field's meaning: its :func:`setting`)."""

    engine: str = setting(
        "kinematic",
        help="the world the run happens in: kinematic (avs-viz's own: Pinocchio kinematics under the plant "
        'model, its renderer) or mujoco (MuJoCo\'s dynamics, cameras and renderer; pip install -e ".[mujoco]"). '
        "In mujoco the true delay, frame drops, pixel and image noise, target paths, speeds and reversals, "
        "lens distortion (MuJoCo's images remapped) and exposure (sub-frame renders) apply; the servo lag "
        "and the acceleration bound are the arm's own dynamics there (world.mujoco_tau_s, world.mujoco_armature)",
        choices=ENGINES,
        alias="world",
        unset=True,
    )
    mujoco_tau_s: float = setting(
        0.008,
        help="mujoco: the joint velocity loops' time constant at the start posture (their gains)",
        unit="s",
        low=1e-4,
        high=1.0,
    )
    mujoco_armature: float = setting(
        0.1, help="mujoco: the rotor inertia assumed at every joint (the URDF gives none)", unit="kg m^2", low=0.0
    )
    arm: str = setting(
        "panda",
        help="the robot arm: panda (7 joints, redundant like the paper's PA10) or ur5 (6 joints)",
        choices=ARMS,
        alias="arm",
        unset=True,
    )
    focal_px: float = setting(
        324.0, help="focal length; 324 px puts 150 mm/s at 1.5 m at 32.4 px/s", unit="px", low=0.0, low_open=True
    )
    width: int = setting(640, help="image width", unit="px", low=64, high=4096)
    height: int = setting(480, help="image height", unit="px", low=64, high=4096)
    baseline: float = setting(0.1, help="distance between the optical centres", unit="m", low=0.01, high=1.0)
    vergence_m: float = setting(
        1.5, help="distance at which the toed-in optical axes cross", unit="m", low=0.2, low_open=True
    )
    target_distance: float = setting(
        1.5, help="the target's distance from the rig at the start", unit="m", low=0.5, high=5.0
    )
    landmark_distance: float = setting(1.4, help="mean distance of the marks from the rig", unit="m", low=0.5, high=5.0)
    landmarks: int = setting(
        12, help="stationary landmarks seen by both cameras", low=3, high=100, alias="landmarks", unset=True
    )
    calibration_marks: int = setting(5, help="extra marks seen once, offline, for the rectification", low=0, high=50)
    path: str = setting(
        "line",
        help="the target's path: line (the paper's), circle, eight, random curves, depth (towards and away "
        "from the rig), lissajous (a 3-D curve)",
        choices=PATHS,
        alias="path",
        live=True,
    )
    speed_mm_s: float = setting(
        150.0,
        help="target speed along its path",
        unit="mm/s",
        low=0.0,
        high=5000.0,
        alias="speed",
        live=True,
        metavar="MM_PER_S",
    )
    amplitude_m: float = setting(
        0.3,
        help="half-length of the line, radius of the circle and the eight",
        unit="m",
        low=0.0,
        low_open=True,
        high=1.0,
    )
    vision: str = setting(
        "render",
        help="rendered images and template tracking, or projection and Gaussian pixel noise",
        choices=VISIONS,
        alias="vision",
    )
    noise_px: float | None = setting(
        None,
        help="Gaussian noise on every measured pixel coordinate",
        unit="px",
        low=0.0,
        high=20.0,
        alias="noise",
        unset=True,
        live=True,
        none_means="0.3 px in geometric vision, 0 in render vision (the tracker's own error)",
        metavar="PX",
    )
    image_noise_gray: float = setting(
        2.0, help="sensor noise of rendered images", unit="grey levels", low=0.0, high=50.0
    )
    marker_size: float = setting(0.1, help="side of a landmark or calibration marker", unit="m", low=0.01, high=0.5)
    target_size: float = setting(0.12, help="side of the target's marker", unit="m", low=0.01, high=0.5)
    occlusions: tuple = setting(
        (),
        help="injected faults: the target, landmarks (all) or landmarkN hidden from both cameras from T0 to T1 "
        "s of tracking time (WHAT:T0-T1, repeatable)",
        alias="occlude",
        parse=_occlusions,
        metavar="WHAT:T0-T1",
    )
    moving_landmark: int | None = setting(
        None,
        help="fault: a landmark that is not stationary after all (I@T0: landmark I from T0 s on)",
        low=0,
        alias="moving_landmark",
        parse=_moving_landmark,
        none_means="none",
        metavar="I[@T0]",
    )
    moving_landmark_start: float = setting(2.0, help="when the moving landmark starts to move", unit="s", low=0.0)
    moving_landmark_speed_mm_s: float = setting(
        300.0, help="the moving landmark's speed along the image's x direction", unit="mm/s", low=0.0, high=5000.0
    )
    plant: str = setting(
        "ideal",
        help="preset of the plant settings: ideal (the ideal world) or paper (a 30 Hz PA10-class set-up, "
        "docs/hardware.md); a setting given with it overrides the preset's",
        choices=PLANTS,
        alias="plant",
        unset=True,
        live=True,
    )
    vary_scene: bool = setting(
        False,
        help="a seed varies the scene too: the start posture, the path's phase and direction, the landmarks' "
        "layout, the target's distance (world.scenario.RANGES), from a stream of its own",
        alias="vary_scene",
    )
    moving_start: bool = setting(
        False,
        help="the target moves from the first tick: the exploration, calibration and start-up happen while "
        "it moves (false: it waits until the exploration has ended)",
        alias="moving_start",
    )
    servo_tau_s: float = _plant_field("servo_tau_s")
    accel_limit: float = _plant_field("accel_limit")
    plant_delay_s: float | None = _plant_field("delay_s")
    exposure_s: float = _plant_field("exposure_s")
    distortion_k1: float = _plant_field("distortion_k1")
    target_accel: float = _plant_field("target_accel")
    frame_drop: float = _plant_field("frame_drop")

    def __post_init__(self):
        check_fields(self)
        if self.landmarks + self.calibration_marks < 8:
            raise ConfigError(
                "rectification needs >= 8 marks: landmarks + calibration marks = "
                f"{self.landmarks + self.calibration_marks}"
            )
        for occ in self.occlusions:
            if not (isinstance(occ, tuple) and len(occ) == 4 and occ[0] in ("target", "landmark", "landmarks")):
                raise ConfigError(f"bad occlusion {occ!r}: expected (what, index, t0, t1)")
            what, idx, t0, t1 = occ
            if not (isinstance(idx, int) and (what != "landmark" or 0 <= idx < self.landmarks)):
                raise ConfigError(f"occluded landmark index {idx} is not one of the {self.landmarks} landmarks")
            if not (math.isfinite(t0) and math.isfinite(t1) and 0 <= t0 < t1):
                raise ConfigError(f"occlusion times need 0 <= t0 < t1, got {t0}, {t1}")
        if self.moving_landmark is not None and not self.moving_landmark < self.landmarks:
            raise ConfigError(
                f"moving landmark index {self.moving_landmark!r} is not one of the {self.landmarks} landmarks"
            )
        check_distortion(self.distortion_k1, math.hypot(self.width / 2.0, self.height / 2.0) / self.focal_px)

    @property
    def plant_config(self) -> PlantConfig:
        """The plant's settings (``servo_tau_s`` ... ``frame_drop``) as a :class:`PlantConfig`."""
        return PlantConfig(**{f: getattr(self, w) for w, f in PLANT_FIELDS.items()})

    def hidden(self, what: str, index: int, t: float) -> bool:
        """Is the target (``what="target"``) or landmark ``index`` occluded at tracking time ``t``?"""
        for kind, idx, t0, t1 in self.occlusions:
            if not t0 <= t < t1:
                continue
            if what == "target" and kind == "target":
                return True
            if what == "landmark" and (kind == "landmarks" or (kind == "landmark" and idx == index)):
                return True
        return False

    @property
    def pixel_noise(self) -> float:
        """The effective pixel noise [px]."""
        if self.noise_px is not None:
            return float(self.noise_px)
        return 0.3 if self.vision == "geometric" else 0.0
