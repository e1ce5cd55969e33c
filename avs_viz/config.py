"""Configuration: small frozen dataclasses, one place for every default.

``ControllerConfig`` is what the controller may know (gains, filter settings, the desired
image feature, the robot's published joint limits). ``WorldConfig`` is the simulated truth
(arm, rig, scene, target path, vision). ``RunConfig`` bundles both with the run length and
seed. The CLI (``avs_viz.cli``) is built from these fields.
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass, field, fields, replace

from .errors import ConfigError

MODES = ("conventional", "extended", "dynamic-broyden")
MODELS = ("paper", "affine", "projective")
MIN_LANDMARKS = {"paper": 3, "affine": 4, "projective": 5}
PATHS = ("line", "circle", "eight", "random")
VISIONS = ("render", "geometric")
ARMS = ("panda", "ur5")
ESTIMATORS = ("rls", "broyden")

#: The six target speeds of the paper's Table 1 [mm/s].
TABLE1_SPEEDS = (150, 300, 600, 750, 900, 1200)

#: The :class:`WorldConfig` fields a scene file sets (``avs_viz.scene``): the physical set-up
#: (arm, stereo rig, marks, the target's start). What the target does, how the cameras are
#: simulated and injected faults are settings of the run, not of the scene.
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


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


def _finite_number(x, name: str) -> None:
    _check(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x),
        f"{name} must be a finite number, got {x!r}",
    )


@dataclass(frozen=True)
class ControllerConfig:
    """What the controller is told. It never sees the world's truth.

    Attributes:
        mode: ``"conventional"`` (estimator fed the whole observed change, no feed-forward)
            or ``"extended"`` (estimator fed the VSTIF self-motion part, eq. 26; the target's
            image motion, eq. 27, fed forward as in eq. 29) or ``"dynamic-broyden"`` (no
            landmarks, no rectification: ``[J | v]`` estimated jointly from the whole observed
            change and the tick's time, ``v`` fed forward; Piepmeier et al.'s dynamic Broyden /
            Gauss-Newton, ``controller.dynamic_broyden``).
        model: stationary-point transition model for the VSTIF (``vstif.MODELS``).
        gain: feedback gain K of eq. 29 (K = gain * I) [1/s].
        rho: RLS forgetting factor, ``0 < rho <= 1`` (in dynamic-broyden mode, of the joint
            ``[J | v]`` estimate).
        estimator: ``"rls"`` or ``"broyden"`` (in dynamic-broyden mode, the RLS or the Broyden
            form of the joint estimate).
        broyden_alpha: Broyden step, used when ``estimator == "broyden"``.
        p0, trace_max: RLS initial covariance scale and bound on trace(P) [1/rad^2].
        damping: damped pseudo-inverse, ``lambda = damping * sigma_max(J)``.
        u_max: joint-speed clamp as a fraction of each joint's velocity limit.
        null_gain: gain of the null-space pull towards the posture at the start [1/s]; 2/s
            (a time constant of 0.5 s) holds the 7-joint arm's redundant directions, along which
            the noise in the commands would otherwise turn the cameras until the tracker's
            templates no longer match (``docs/controller_hardware.md`` Sec. 3).
        null_speed_max: bound on the null-space pull's joint speed [rad/s] (the largest joint's;
            ``inf``: none): within ``null_speed_max / null_gain`` (0.15 rad) of the posture the pull
            is linear, beyond it the posture is brought back at this speed, so that a posture gone
            far does not command speeds that the estimate's error turns into image motion.
        latency_ticks: ticks between an image and the command it produces; the controller
            predicts the feature across them (its own pending commands and, in extended
            mode, the target's motion).
        ff_meas_noise_px: measurement noise [px] of the target-motion tracking filter.
        ff_accel_px_s2: process noise of that filter: the target's image acceleration [px/s^2].
        ff_maneuver_gate: normalised innovation above which the filter re-opens its
            covariance (a reversal of the target's motion).
        landmark_gate_px: residual [rectified px] above which a landmark is left out of the
            transition fit (the gate grows to 4 robust standard deviations under noise).
        explore_step: joint step of the initial exploration [rad].
        explore_cycles: how often the exploration visits every joint (more averages the
            pixel noise out of the initial Jacobian).
        explore_max_cycles, explore_rel_se: after ``explore_cycles`` the exploration goes on,
            a cycle at a time with steps twice as long, each held for two ticks, while the
            initial Jacobian's relative standard error exceeds ``explore_rel_se`` (the images
            are noisy for the steps taken, or a lagging drive shortens them), up to
            ``explore_max_cycles`` cycles in all.
        x_od: desired feature ``[x1, y1, x2, y2]`` [px]; ``None`` is the centre of both images.
        dt: control period T [s].
        drive_id: identify the joint drive online (``controller.predictor.DriveModel``: an
            FIR model from the commands to the joint increments it reads) and predict across
            the latency with it, in every mode; ``False``: the told pipeline (each command
            moves the joints ``latency_ticks`` later, exactly).
        drive_lags: length of that impulse response [ticks]; at least ``latency_ticks + 1`` are used.
        drive_forget: its forgetting factor per tick, ``0 < drive_forget <= 1``.
        drive_prior: weight [(rad/s)^2] of the told pipeline as the identification's prior.
        ff_model: the target-motion filter of extended mode: ``"imm"`` (constant velocity and
            constant acceleration interacting, its noise adapted to the innovations,
            ``controller.target_motion.IMMTargetFilter``), ``"ca"`` (constant acceleration alone,
            ``AdaptiveTargetFilter``) or ``"cv"`` (constant velocity, ``TargetMotionFilter``, the
            paper's feed-forward of velocity only). With ``imm`` and ``ca`` the acceleration is fed
            forward too (``control.servo_command``).
        ff_jerk_px_s3: process noise of the constant-acceleration model: the target's image jerk [px/s^3].
        ff_restart_gate: ``imm``: normalised innovation of both models above which they
            restart from the last two measurements (an instant reversal); a first one implying a
            speed beyond 1.5 times the recent peak is held for a second to confirm it.
        ff_imm_switch: ``imm``: probability per tick of a switch between its two models.
        ff_fill: extended mode, a tick without a plausible VSTIF: the target-motion filter
            measures the target's motion as the observed change less the self-motion the
            Jacobian predicts, ``dx_o - J dtheta``, instead of skipping the tick; its path then
            loses no motion, and the pixel noise of the tick's image still cancels in it; and
            the VSTIF is judged against the observed change less the filtered target motion.
            ``False``: the filter skips such ticks (and drops its estimate after 15), and the
            VSTIF is judged against ``J dtheta``, as before this setting.
        ff_shrink: ``imm``: feed the target's velocity forward weighed by what the filter knows
            of it, ``v v^2 / (v^2 + var(v))`` per coordinate (``AVSController._v_ff``), also in
            the VSTIF's plausibility check; ``False`` (the default): the estimate whole. With
            ``null_gain`` 0.5 it kept the render start-up at 2 px (seeds 6 and 15 of 20) but cost
            the ideal Table 1 up to 0.11 px at 150-300 mm/s (``docs/controller_hardware.md`` Sec. 3).
        guard: scale a command faster than ``u_max`` of the velocity limits as a whole (its
            direction kept) and stop a joint a margin before its limit (``controller.guard``);
            ``False``: the plain joint clamp of the published method, each joint clipped to its
            velocity limit and stopped at its position limit (``u_max`` then unused).
        ff_accel: ``imm``, ``ca``, with ``drive_id``: feed the filtered target acceleration forward
            too (``controller.law.servo_command``); ``False``: its velocity alone.
        ff_filter: extended mode: feed forward the ``ff_model`` filter's estimate of the target's
            image motion; ``False``: the published feed-forward of eq. 29, the last tick's
            ``dx'_ro / T`` unfiltered (``ff_model``, ``ff_accel``, ``ff_shrink`` then unused).
        explore_until_known: explore on past ``explore_cycles`` while the initial Jacobian's
            relative standard error exceeds ``explore_rel_se``; ``False``: exactly
            ``explore_cycles`` cycles.
        vstif_gate: extended mode: a VSTIF whose self-motion disagrees with the self-motion
            expected otherwise (``ff_fill`` says which) by more than 5 px plus half of it is
            rejected, the Jacobian frozen that tick; ``False``: every VSTIF is used.
    """

    mode: str = "extended"
    model: str = "projective"
    gain: float = 8.0
    rho: float = 0.97
    estimator: str = "rls"
    broyden_alpha: float = 0.3
    p0: float = 10.0
    trace_max: float = 1e4
    damping: float = 0.1
    u_max: float = 0.9
    null_gain: float = 2.0
    null_speed_max: float = 0.3
    latency_ticks: int = 1
    ff_meas_noise_px: float = 0.5
    ff_accel_px_s2: float = 300.0
    ff_maneuver_gate: float = 4.0
    landmark_gate_px: float = 1.5
    explore_step: float = 0.02
    explore_cycles: int = 2
    explore_max_cycles: int = 8
    explore_rel_se: float = 0.1
    x_od: tuple[float, float, float, float] | None = None
    dt: float = 1.0 / 30.0
    drive_id: bool = True
    drive_lags: int = 12
    drive_forget: float = 0.99
    drive_prior: float = 0.01
    ff_model: str = "imm"
    ff_jerk_px_s3: float = 2000.0
    ff_restart_gate: float = 4.0
    ff_imm_switch: float = 0.02
    ff_fill: bool = True
    ff_shrink: bool = False
    guard: bool = True
    ff_accel: bool = True
    ff_filter: bool = True
    explore_until_known: bool = True
    vstif_gate: bool = True

    def __post_init__(self):
        _check(self.mode in MODES, f"unknown mode {self.mode!r}; choose one of {', '.join(MODES)}")
        _check(self.model in MODELS, f"unknown model {self.model!r}; choose one of {', '.join(MODELS)}")
        _check(
            self.estimator in ESTIMATORS, f"unknown estimator {self.estimator!r}; choose one of {', '.join(ESTIMATORS)}"
        )
        for name in (
            "gain",
            "rho",
            "broyden_alpha",
            "p0",
            "trace_max",
            "damping",
            "u_max",
            "null_gain",
            "ff_meas_noise_px",
            "ff_accel_px_s2",
            "ff_maneuver_gate",
            "landmark_gate_px",
            "explore_step",
            "explore_rel_se",
            "dt",
            "drive_forget",
            "drive_prior",
            "ff_jerk_px_s3",
            "ff_restart_gate",
            "ff_imm_switch",
        ):
            _finite_number(getattr(self, name), name)
        _check(self.gain >= 0, f"gain must be >= 0, got {self.gain}")
        _check(0 < self.rho <= 1, f"rho must be in (0, 1], got {self.rho}")
        _check(0 < self.broyden_alpha <= 1, f"broyden_alpha must be in (0, 1], got {self.broyden_alpha}")
        _check(self.p0 > 0 and self.trace_max > 0, "p0 and trace_max must be positive")
        _check(self.damping >= 0, f"damping must be >= 0, got {self.damping}")
        _check(0 < self.u_max <= 1, f"u_max must be in (0, 1], got {self.u_max}")
        _check(self.null_gain >= 0, f"null_gain must be >= 0, got {self.null_gain}")
        _check(
            isinstance(self.null_speed_max, (int, float)) and self.null_speed_max > 0,
            f"null_speed_max must be > 0 (inf: no bound), got {self.null_speed_max!r}",
        )
        _check(
            isinstance(self.latency_ticks, int) and 0 <= self.latency_ticks <= 30,
            f"latency must be a whole number of ticks from 0 to 30, got {self.latency_ticks!r}",
        )
        _check(
            self.ff_meas_noise_px > 0 and self.ff_accel_px_s2 > 0 and self.ff_maneuver_gate > 0,
            "feed-forward filter settings must be positive",
        )
        _check(self.landmark_gate_px > 0, f"landmark_gate_px must be positive, got {self.landmark_gate_px}")
        _check(0 < self.explore_step <= 0.2, f"explore_step must be in (0, 0.2] rad, got {self.explore_step}")
        _check(
            isinstance(self.explore_cycles, int) and 1 <= self.explore_cycles <= 10,
            f"explore_cycles must be a whole number from 1 to 10, got {self.explore_cycles!r}",
        )
        _check(
            isinstance(self.explore_max_cycles, int)
            and not isinstance(self.explore_max_cycles, bool)
            and self.explore_cycles <= self.explore_max_cycles <= 20,
            f"explore_max_cycles must be a whole number from explore_cycles ({self.explore_cycles}) to 20, "
            f"got {self.explore_max_cycles!r}",
        )
        _check(self.explore_rel_se > 0, f"explore_rel_se must be positive, got {self.explore_rel_se}")
        _check(self.dt > 0, f"dt must be positive, got {self.dt}")
        _check(isinstance(self.drive_id, bool), f"drive_id must be true or false, got {self.drive_id!r}")
        _check(
            isinstance(self.drive_lags, int) and 1 <= self.drive_lags <= 60,
            f"drive_lags must be a whole number from 1 to 60, got {self.drive_lags!r}",
        )
        _check(0 < self.drive_forget <= 1, f"drive_forget must be in (0, 1], got {self.drive_forget}")
        _check(self.drive_prior > 0, f"drive_prior must be positive, got {self.drive_prior}")
        _check(self.ff_model in ("imm", "ca", "cv"), f"unknown ff_model {self.ff_model!r}; choose imm, ca or cv")
        _check(self.ff_jerk_px_s3 > 0, f"ff_jerk_px_s3 must be positive, got {self.ff_jerk_px_s3}")
        _check(self.ff_restart_gate > 0, f"ff_restart_gate must be positive, got {self.ff_restart_gate}")
        _check(0 < self.ff_imm_switch < 0.5, f"ff_imm_switch must be in (0, 0.5), got {self.ff_imm_switch}")
        _check(isinstance(self.ff_fill, bool), f"ff_fill must be true or false, got {self.ff_fill!r}")
        _check(isinstance(self.ff_shrink, bool), f"ff_shrink must be true or false, got {self.ff_shrink!r}")
        if self.x_od is not None:
            _check(
                len(self.x_od) == 4 and all(math.isfinite(float(v)) for v in self.x_od), "x_od must be 4 finite numbers"
            )
        for name in ("guard", "ff_accel", "ff_filter", "explore_until_known", "vstif_gate"):
            _check(isinstance(getattr(self, name), bool), f"{name} must be true or false, got {getattr(self, name)!r}")


def _plant_number(x, name: str, allow_inf: bool = False) -> float:
    """``x`` as a float, or :class:`ConfigError` naming the setting (NaN never; infinity only if allowed)."""
    ok = isinstance(x, (int, float)) and not isinstance(x, bool) and not math.isnan(x)
    if not ok or (not allow_inf and math.isinf(x)):
        raise ConfigError(f"{name} must be a {'' if allow_inf else 'finite '}number, got {x!r}")
    return float(x)


@dataclass(frozen=True)
class PlantConfig:
    """What the hardware does that an ideal simulation leaves out; the controller is told none of it.

    Attributes:
        servo_tau_s: time constant ``tau`` of the joint-velocity lag [s]; 0: ideal.
        accel_limit: bound ``a_max`` on each joint's acceleration [rad/s^2]; ``inf``: none.
        delay_s: camera-to-command delay [s]: a command computed from an image taken at
            ``t`` takes effect at ``t + delay_s``; ``None``: the controller's
            ``latency_ticks * dt`` (the ideal world, where the controller is told the true delay).
        exposure_s: exposure time [s]: an image taken at ``t`` integrates ``[t - exposure_s, t]``
            (motion blur; its mean time lags ``t`` by ``exposure_s / 2``); 0: instantaneous.
        distortion_k1: radial lens distortion ``k1`` on normalised image coordinates
            (:mod:`avs_viz.world.lens`); 0: pinhole; negative: barrel.
        target_accel: the target's acceleration at the line's reversals [m/s^2]
            (:class:`avs_viz.world.paths.LinePath`); ``inf``: instant reversal.
        frame_drop: probability that an image pair is lost, independently per pair.
    """

    servo_tau_s: float = 0.0
    accel_limit: float = math.inf
    delay_s: float | None = None
    exposure_s: float = 0.0
    distortion_k1: float = 0.0
    target_accel: float = math.inf
    frame_drop: float = 0.0

    def __post_init__(self):
        tau = _plant_number(self.servo_tau_s, "servo lag")
        if not 0.0 <= tau <= 1.0:
            raise ConfigError(f"servo lag time constant must be in [0, 1000] ms, got {tau * 1e3:g} ms")
        a = _plant_number(self.accel_limit, "acceleration limit", allow_inf=True)
        if not a > 0.0:
            raise ConfigError(f"acceleration limit must be positive (inf: none), got {a:g} rad/s^2")
        if self.delay_s is not None:
            d = _plant_number(self.delay_s, "plant delay")
            if not 0.0 <= d <= 1.0:
                raise ConfigError(f"plant delay must be in [0, 1000] ms, got {d * 1e3:g} ms")
        e = _plant_number(self.exposure_s, "exposure")
        if not 0.0 <= e <= 0.1:
            raise ConfigError(f"exposure must be in [0, 100] ms, got {e * 1e3:g} ms")
        k1 = _plant_number(self.distortion_k1, "distortion k1")
        if not -0.5 <= k1 <= 0.5:
            raise ConfigError(f"distortion k1 must be in [-0.5, 0.5], got {k1:g}")
        ta = _plant_number(self.target_accel, "target acceleration", allow_inf=True)
        if not ta > 0.0:
            raise ConfigError(f"target acceleration must be positive (inf: instant reversal), got {ta:g} m/s^2")
        p = _plant_number(self.frame_drop, "frame drop probability")
        if not 0.0 <= p < 1.0:
            raise ConfigError(f"frame drop probability must be in [0, 1), got {p:g}")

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


#: ``ideal``: today's world. ``paper``: a 30 Hz PA10-class set-up; the reasons and sources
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


def fold_radius(k1: float) -> float:
    """Normalised radius where the radial lens ``r (1 + k1 r^2)`` stops increasing: ``1 / sqrt(-3 k1)`` for
    ``k1 < 0``, ``inf`` otherwise (``avs_viz.world.lens``)."""
    return 1.0 / math.sqrt(-3.0 * k1) if k1 < 0 else math.inf


def check_distortion(k1: float, r_max: float) -> None:
    """Raise :class:`ConfigError` unless the lens is monotone out to normalised radius ``r_max``
    (e.g. the image corner, ``hypot(w/2, h/2) / f``)."""
    if r_max >= fold_radius(k1):
        raise ConfigError(
            f"distortion k1 = {k1:g} folds the image back at r = {fold_radius(k1):.3f} "
            f"(the image reaches r = {r_max:.3f}); use k1 >= {-1.0 / (3.0 * r_max**2):.3f}"
        )


#: the plant presets' names (``--plant``, the Hardware folder's dropdown)
PLANTS = tuple(PLANT_PRESETS)

#: :class:`WorldConfig`'s plant fields and the :class:`PlantConfig` field each one sets
PLANT_FIELDS = {
    "servo_tau_s": "servo_tau_s",
    "accel_limit": "accel_limit",
    "plant_delay_s": "delay_s",
    "exposure_s": "exposure_s",
    "distortion_k1": "distortion_k1",
    "target_accel": "target_accel",
    "frame_drop": "frame_drop",
}


def plant_preset(name: str) -> dict:
    """The :class:`WorldConfig` fields of plant preset ``name`` (``plant`` included), to pass to ``with_``."""
    _check(name in PLANT_PRESETS, f"unknown plant {name!r}; choose one of {', '.join(PLANTS)}")
    p = PLANT_PRESETS[name]
    return {"plant": name, **{w: getattr(p, f) for w, f in PLANT_FIELDS.items()}}


@dataclass(frozen=True)
class WorldConfig:
    """The simulated truth: arm, rig, scene, target and vision.

    Attributes:
        arm: ``"panda"`` (7 DOF, redundant like the paper's PA10) or ``"ur5"`` (6 DOF).
        focal_px: focal length [px]; 324 px makes 150 mm/s at 1.5 m project to ~32 px/s.
        width, height: image size [px].
        baseline: stereo baseline [m].
        vergence_m: distance at which the toed-in optical axes cross [m].
        target_distance: target's distance from the rig at the start [m].
        landmark_distance: mean landmark distance from the rig [m].
        landmarks: number of stationary landmarks seen by both cameras.
        calibration_marks: extra marks used once, offline, for the 8-point rectification.
        path: target path, one of ``PATHS``.
        speed_mm_s: target speed along its path [mm/s].
        amplitude_m: half-length of the line / radius of the circle and eight [m].
        vision: ``"render"`` (OpenCV images + template tracking) or ``"geometric"``
            (projection + Gaussian pixel noise).
        noise_px: Gaussian noise added to each measured pixel coordinate [px]; ``None``
            means 0.3 in geometric vision and 0 in render vision (the tracker's own error).
        image_noise_gray: sensor noise of rendered images [grey levels].
        marker_size, target_size: side of landmark/calibration markers and the target [m].
        occlusions: injected faults ``(what, index, t0, t1)``: ``what`` is ``"target"``,
            ``"landmark"`` (landmark ``index``) or ``"landmarks"`` (all); hidden from both
            cameras from ``t0`` to ``t1`` [s of tracking time]. See :func:`parse_occlusion`.
        moving_landmark: index of a landmark that is not stationary after all (a fault),
            or ``None``; it starts to move at ``moving_landmark_start`` [s of tracking time]
            at ``moving_landmark_speed_mm_s`` along the image's x direction.
        plant: the plant preset the plant settings below came from (``PLANTS``: ``"ideal"``
            is the ideal world, ``"paper"`` a 30 Hz PA10-class set-up, ``docs/hardware.md``);
            a name only: :func:`plant_preset` gives its values.
        servo_tau_s, accel_limit, exposure_s, distortion_k1, target_accel, frame_drop: the
            plant of real hardware (:class:`PlantConfig`, same names); the controller is told none of it.
        plant_delay_s: the true camera-to-command delay [s] (``PlantConfig.delay_s``);
            ``None``: the controller's ``latency_ticks * dt`` (it is told the truth).
    """

    arm: str = "panda"
    focal_px: float = 324.0
    width: int = 640
    height: int = 480
    baseline: float = 0.1
    vergence_m: float = 1.5
    target_distance: float = 1.5
    landmark_distance: float = 1.4
    landmarks: int = 12
    calibration_marks: int = 5
    path: str = "line"
    speed_mm_s: float = 150.0
    amplitude_m: float = 0.3
    vision: str = "render"
    noise_px: float | None = None
    image_noise_gray: float = 2.0
    marker_size: float = 0.1
    target_size: float = 0.12
    occlusions: tuple = ()
    moving_landmark: int | None = None
    moving_landmark_start: float = 2.0
    moving_landmark_speed_mm_s: float = 300.0
    plant: str = "ideal"
    servo_tau_s: float = 0.0
    accel_limit: float = math.inf
    plant_delay_s: float | None = None
    exposure_s: float = 0.0
    distortion_k1: float = 0.0
    target_accel: float = math.inf
    frame_drop: float = 0.0

    def __post_init__(self):
        _check(self.arm in ARMS, f"unknown arm {self.arm!r}; choose one of {', '.join(ARMS)}")
        _check(self.path in PATHS, f"unknown path {self.path!r}; choose one of {', '.join(PATHS)}")
        _check(self.vision in VISIONS, f"unknown vision {self.vision!r}; choose one of {', '.join(VISIONS)}")
        for name in (
            "focal_px",
            "baseline",
            "vergence_m",
            "target_distance",
            "landmark_distance",
            "speed_mm_s",
            "amplitude_m",
            "image_noise_gray",
            "marker_size",
            "target_size",
        ):
            _finite_number(getattr(self, name), name)
        _check(self.focal_px > 0, f"focal length must be positive, got {self.focal_px}")
        _check(
            isinstance(self.width, int)
            and isinstance(self.height, int)
            and 64 <= self.width <= 4096
            and 64 <= self.height <= 4096,
            f"image size must be whole numbers from 64 to 4096 px, got {self.width}x{self.height}",
        )
        _check(0.01 <= self.baseline <= 1.0, f"baseline must be in [0.01, 1] m, got {self.baseline}")
        _check(self.vergence_m > 0.2, f"vergence distance must be > 0.2 m, got {self.vergence_m}")
        _check(0.5 <= self.target_distance <= 5.0, f"target distance must be in [0.5, 5] m, got {self.target_distance}")
        _check(
            0.5 <= self.landmark_distance <= 5.0,
            f"landmark distance must be in [0.5, 5] m, got {self.landmark_distance}",
        )
        _check(
            isinstance(self.landmarks, int) and 3 <= self.landmarks <= 100,
            f"landmarks must be a whole number from 3 to 100, got {self.landmarks!r}",
        )
        _check(
            isinstance(self.calibration_marks, int) and 0 <= self.calibration_marks <= 50,
            "calibration_marks must be from 0 to 50",
        )
        _check(
            self.landmarks + self.calibration_marks >= 8,
            "rectification needs >= 8 marks: landmarks + calibration marks = "
            f"{self.landmarks + self.calibration_marks}",
        )
        _check(0 <= self.speed_mm_s <= 5000, f"speed must be in [0, 5000] mm/s, got {self.speed_mm_s}")
        _check(0 < self.amplitude_m <= 1.0, f"path amplitude must be in (0, 1] m, got {self.amplitude_m}")
        if self.noise_px is not None:
            _finite_number(self.noise_px, "noise")
            _check(0 <= self.noise_px <= 20, f"pixel noise must be in [0, 20] px, got {self.noise_px}")
        _check(0 <= self.image_noise_gray <= 50, "image noise must be in [0, 50] grey levels")
        _check(
            0.01 <= self.marker_size <= 0.5 and 0.01 <= self.target_size <= 0.5, "marker sizes must be in [0.01, 0.5] m"
        )

        for occ in self.occlusions:
            _check(
                isinstance(occ, tuple) and len(occ) == 4 and occ[0] in ("target", "landmark", "landmarks"),
                f"bad occlusion {occ!r}: expected (what, index, t0, t1)",
            )
            what, idx, t0, t1 = occ
            _check(
                isinstance(idx, int) and (what != "landmark" or 0 <= idx < self.landmarks),
                f"occluded landmark index {idx} is not one of the {self.landmarks} landmarks",
            )
            _check(
                math.isfinite(t0) and math.isfinite(t1) and 0 <= t0 < t1,
                f"occlusion times need 0 <= t0 < t1, got {t0}, {t1}",
            )
        if self.moving_landmark is not None:
            _check(
                isinstance(self.moving_landmark, int) and 0 <= self.moving_landmark < self.landmarks,
                f"moving landmark index {self.moving_landmark!r} is not one of the {self.landmarks} landmarks",
            )
        _finite_number(self.moving_landmark_start, "moving_landmark_start")
        _finite_number(self.moving_landmark_speed_mm_s, "moving_landmark_speed_mm_s")
        _check(
            self.moving_landmark_start >= 0 and 0 <= self.moving_landmark_speed_mm_s <= 5000,
            "moving landmark start must be >= 0 s and its speed in [0, 5000] mm/s",
        )
        _check(self.plant in PLANT_PRESETS, f"unknown plant {self.plant!r}; choose one of {', '.join(PLANTS)}")
        plant = self.plant_config  # validates each plant setting
        check_distortion(plant.distortion_k1, math.hypot(self.width / 2.0, self.height / 2.0) / self.focal_px)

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


@dataclass(frozen=True)
class LiveSetting:
    """A setting that changes on a running simulation (the demo's widgets), declared once.

    The demo's GUI builds its widget from this entry, :meth:`avs_viz.sim.Simulation.apply`
    accepts exactly these names, and the controller's ``set_params`` those whose ``side``
    is ``"controller"``. Adding a live setting is adding a row to :data:`LIVE_SETTINGS`
    (and, on the controller's side, reading the new value where it is used).

    Attributes:
        name: the field of :class:`WorldConfig` or :class:`ControllerConfig`.
        side: ``"world"`` or ``"controller"``: who owns the value.
        label: the widget's label (units in brackets).
        folder: the GUI folder the widget sits in.
        choices: for a dropdown, the allowed values; empty for a number.
        low, high, step: for a number, the slider's range and step (the config's own
            validation decides what is accepted; the slider widens to show a larger value).
        hint: the widget's tooltip.
    """

    name: str
    side: str
    label: str
    folder: str
    choices: tuple[str, ...] = ()
    low: float = 0.0
    high: float = 1.0
    step: float = 0.1
    hint: str = ""

    @property
    def integer(self) -> bool:
        """A whole-number setting (the value is an ``int``)."""
        return self.name == "latency_ticks"


#: Every live setting, in the order the demo shows them.
LIVE_SETTINGS: tuple[LiveSetting, ...] = (
    LiveSetting(
        "speed_mm_s",
        "world",
        "Speed [mm/s]",
        "Target",
        low=0.0,
        high=1500.0,
        step=10.0,
        hint="target speed along its path",
    ),
    LiveSetting("path", "world", "Path", "Target", choices=PATHS),
    LiveSetting(
        "noise_px",
        "world",
        "Pixel noise [px]",
        "Target",
        low=0.0,
        high=3.0,
        step=0.05,
        hint="Gaussian noise on every measured pixel coordinate",
    ),
    LiveSetting("mode", "controller", "Mode", "Controller", choices=MODES),
    LiveSetting("model", "controller", "Transition model", "Controller", choices=MODELS),
    LiveSetting(
        "gain", "controller", "Gain K [1/s]", "Controller", low=0.0, high=30.0, step=0.5, hint="feedback gain of eq. 29"
    ),
    LiveSetting(
        "rho", "controller", "Forgetting rho", "Controller", low=0.8, high=1.0, step=0.005, hint="RLS forgetting factor"
    ),
    LiveSetting(
        "latency_ticks",
        "controller",
        "Latency [ticks]",
        "Controller",
        low=0,
        high=5,
        step=1,
        hint="ticks from image to command the controller predicts across",
    ),
    LiveSetting(
        "damping",
        "controller",
        "Damping",
        "Advanced",
        low=0.0,
        high=0.5,
        step=0.01,
        hint="damped pseudo-inverse: lambda = damping * sigma_max(J)",
    ),
    LiveSetting(
        "null_gain",
        "controller",
        "Null-space gain [1/s]",
        "Advanced",
        low=0.0,
        high=5.0,
        step=0.1,
        hint="pull towards the start posture in J's null space",
    ),
    LiveSetting(
        "u_max",
        "controller",
        "Speed clamp",
        "Advanced",
        low=0.05,
        high=1.0,
        step=0.05,
        hint="joint-speed clamp as a fraction of each joint's limit",
    ),
    LiveSetting(
        "landmark_gate_px",
        "controller",
        "Landmark gate [px]",
        "Advanced",
        low=0.1,
        high=10.0,
        step=0.1,
        hint="residual above which a landmark is left out of the transition fit",
    ),
    LiveSetting(
        "broyden_alpha",
        "controller",
        "Broyden step",
        "Advanced",
        low=0.05,
        high=1.0,
        step=0.05,
        hint="step of the Broyden estimator (estimator = broyden)",
    ),
    # the plant of real hardware (docs/hardware.md), in the settings' own units (seconds)
    LiveSetting(
        "plant",
        "world",
        "Plant preset",
        "Hardware",
        choices=PLANTS,
        hint="ideal: the ideal world; paper: a 30 Hz PA10-class set-up (sets every value below)",
    ),
    LiveSetting(
        "servo_tau_s",
        "world",
        "Servo lag [s]",
        "Hardware",
        low=0.0,
        high=0.2,
        step=0.002,
        hint="time constant of each joint's first-order velocity lag",
    ),
    LiveSetting(
        "accel_limit",
        "world",
        "Accel limit [rad/s^2]",
        "Hardware",
        low=0.5,
        high=50.0,
        step=0.5,
        hint="bound on each joint's acceleration (ideal: none)",
    ),
    LiveSetting(
        "plant_delay_s",
        "world",
        "Plant delay [s]",
        "Hardware",
        low=0.0,
        high=0.2,
        step=0.001,
        hint="true time from an image to its command taking effect (ideal: the controller's latency)",
    ),
    LiveSetting(
        "exposure_s",
        "world",
        "Exposure [s]",
        "Hardware",
        low=0.0,
        high=0.04,
        step=0.001,
        hint="motion blur (render) / the exposure's midpoint (geometric)",
    ),
    LiveSetting(
        "distortion_k1",
        "world",
        "Distortion k1",
        "Hardware",
        low=-0.2,
        high=0.2,
        step=0.01,
        hint="radial lens distortion of both cameras (negative: barrel)",
    ),
    LiveSetting(
        "target_accel",
        "world",
        "Target accel [m/s^2]",
        "Hardware",
        low=1.0,
        high=50.0,
        step=0.5,
        hint="the line's reversals at this acceleration (ideal: instant); speed is the cruise speed",
    ),
    LiveSetting(
        "frame_drop",
        "world",
        "Frame drop",
        "Hardware",
        low=0.0,
        high=0.5,
        step=0.01,
        hint="probability that an image pair is lost",
    ),
)


def live_names(side: str | None = None) -> tuple[str, ...]:
    """Names of the live settings, of one ``side`` (``"world"``, ``"controller"``) or all."""
    return tuple(s.name for s in LIVE_SETTINGS if side is None or s.side == side)


def parse_occlusion(text: str) -> tuple[str, int, float, float]:
    """Parse ``WHAT:T0-T1`` with WHAT ``target``, ``landmarks`` (all) or ``landmarkN``.

    >>> parse_occlusion("target:2-3.5")
    ('target', 0, 2.0, 3.5)
    >>> parse_occlusion("landmark4:5-8")
    ('landmark', 4, 5.0, 8.0)
    """
    what, sep, span = text.partition(":")
    t0s, sep2, t1s = span.partition("-")
    if not sep or not sep2:
        raise ConfigError(f"bad occlusion {text!r}: expected WHAT:T0-T1, e.g. target:2-3 or landmark4:5-8")
    try:
        t0, t1 = float(t0s), float(t1s)
    except ValueError:
        raise ConfigError(f"bad occlusion times in {text!r}: expected numbers of seconds") from None
    if what == "target":
        occ = ("target", 0, t0, t1)
    elif what == "landmarks":
        occ = ("landmarks", 0, t0, t1)
    elif what.startswith("landmark") and what[8:].isdigit():
        occ = ("landmark", int(what[8:]), t0, t1)
    else:
        raise ConfigError(f"bad occlusion target {what!r}: use target, landmarks or landmarkN")
    if not (math.isfinite(t0) and math.isfinite(t1) and 0 <= t0 < t1):
        raise ConfigError(f"occlusion {text!r} needs 0 <= T0 < T1")
    return occ


def parse_setting(text: str) -> tuple[str, object]:
    """Parse ``KEY=VALUE``, a :meth:`RunConfig.with_` setting by its field name as a command line
    gives it: the value as a Python literal (``0.5``, ``True``, ``(1, 2)``), else a float
    (``inf``), else ``true`` or ``false``, else the text.

    >>> parse_setting("null_gain=0.5"), parse_setting("null_speed_max=inf"), parse_setting("mode=conventional")
    (('null_gain', 0.5), ('null_speed_max', inf), ('mode', 'conventional'))
    """
    key, eq, value = text.partition("=")
    if not eq or not key:
        raise ConfigError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, ast.literal_eval(value)
    except (ValueError, SyntaxError):
        pass
    try:
        return key, float(value)
    except ValueError:
        return key, {"true": True, "false": False}.get(value.lower(), value)


@dataclass(frozen=True)
class RunConfig:
    """One simulated run.

    Attributes:
        world, controller: see their classes.
        duration: tracking time after the exploration [s].
        seed: seeds every random choice of the run (scene, noise, random path).
        settle_s: the metrics skip this much at the start of tracking [s].
    """

    world: WorldConfig = field(default_factory=WorldConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    duration: float = 20.0
    seed: int = 0
    settle_s: float = 1.0

    def __post_init__(self):
        _finite_number(self.duration, "duration")
        _check(0 < self.duration <= 24 * 3600, f"duration must be in (0, 86400] s, got {self.duration}")
        _check(
            isinstance(self.seed, int) and 0 <= self.seed < 2**63,
            f"seed must be a non-negative whole number, got {self.seed!r}",
        )
        _finite_number(self.settle_s, "settle_s")
        _check(0 <= self.settle_s < self.duration, f"settling time must be in [0, duration), got {self.settle_s}")
        need = MIN_LANDMARKS[self.controller.model]
        fit = [m for m, k in MIN_LANDMARKS.items() if k <= self.world.landmarks]
        _check(
            self.world.landmarks >= need,
            f"the {self.controller.model!r} model needs at least {need} landmarks, got {self.world.landmarks}"
            + (f" (models that fit {self.world.landmarks}: {', '.join(fit)})" if fit else ""),
        )

    def with_(self, **changes) -> RunConfig:
        """A copy with fields of the run, the world or the controller changed by name."""
        run_names = {f.name for f in fields(RunConfig)}
        world_names = {f.name for f in fields(WorldConfig)}
        ctrl_names = {f.name for f in fields(ControllerConfig)}
        run_kw, world_kw, ctrl_kw = {}, {}, {}
        for k, v in changes.items():
            if k in run_names:
                run_kw[k] = v
            elif k in world_names:
                world_kw[k] = v
            elif k in ctrl_names:
                ctrl_kw[k] = v
            else:
                raise ConfigError(f"unknown setting {k!r}")
        world = replace(self.world, **world_kw) if world_kw else self.world
        ctrl = replace(self.controller, **ctrl_kw) if ctrl_kw else self.controller
        return replace(self, world=world, controller=ctrl, **run_kw)
