"""What the controller is told: its settings, each declared once (:func:`avs_viz.settings.setting`).

The controller never sees the world's truth: these are gains, filter settings, the desired
image feature and what it assumes of its own pipeline (the latency). Every setting has the
dotted path ``controller.<field>`` (``avs_viz.config.SCHEMA``; ``python app.py --settings``
lists them with units, ranges and defaults).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ConfigError
from ..settings import check_fields, setting

MODES = ("conventional", "extended", "dynamic-broyden")
MODELS = ("paper", "affine", "projective")
#: the fewest landmarks each transition model fits (``controller.vstif``)
MIN_LANDMARKS = {"paper": 3, "affine": 4, "projective": 5}
ESTIMATORS = ("rls", "broyden")
FF_MODELS = ("imm", "ca", "cv")


@dataclass(frozen=True)
class ControllerConfig:
    """What the controller is told (each field's meaning, unit and range: its :func:`setting`).

    ``mode``: ``conventional`` feeds the estimator the whole observed change and feeds
    nothing forward; ``extended`` feeds it the VSTIF's self-motion part (eq. 26) and feeds the
    target's image motion (eq. 27) forward (eq. 29); ``dynamic-broyden`` estimates ``[J | v]``
    jointly from the whole change and the tick's time, no landmarks (Piepmeier et al.,
    ``controller.dynamic_broyden``). With ``ff_model`` ``imm`` or ``ca`` the target's image
    acceleration is fed forward as well (``controller.control.servo_command``).
    """

    preset: str = setting(
        "ours",
        help="the controller as a whole: ours (every addition on) or published (the paper's: the RLS "
        "Jacobian estimate and eq. 29 alone, CONTROLLER_PRESETS); a setting given with it overrides the preset's",
        choices=lambda: tuple(CONTROLLER_PRESETS),
        alias="controller",
        unset=True,
    )
    mode: str = setting(
        "extended",
        help="conventional AVS, extended AVS (the paper's eq. 29) or the landmark-free dynamic Broyden",
        choices=lambda: MODES,  # read when used: a fourth mode adds its name here (controller.modes)
        alias="mode",
        live=True,
    )
    model: str = setting(
        "projective",
        help="the VSTIF's stationary-point transition model (controller.vstif)",
        choices=MODELS,
        alias="model",
        live=True,
    )
    gain: float = setting(
        8.0, help="feedback gain K of eq. 29 (K = gain I)", unit="1/s", low=0.0, alias="gain", live=True
    )
    rho: float = setting(
        0.97,
        help="forgetting factor of the RLS Jacobian estimate (dynamic Broyden: of [J | v])",
        low=0.0,
        low_open=True,
        high=1.0,
        alias="rho",
        live=True,
    )
    estimator: str = setting(
        "rls", help="the Jacobian estimator: recursive least squares or Broyden", choices=ESTIMATORS, alias="estimator"
    )
    broyden_alpha: float = setting(
        0.3, help="step of the Broyden estimator (estimator = broyden)", low=0.0, low_open=True, high=1.0, live=True
    )
    p0: float = setting(10.0, help="initial scale of the RLS covariance", unit="1/rad^2", low=0.0, low_open=True)
    trace_max: float = setting(
        1e4, help="bound on trace(P) of the RLS covariance", unit="1/rad^2", low=0.0, low_open=True
    )
    damping: float = setting(
        0.1,
        help="damped pseudo-inverse: lambda = damping * sigma_max(J); 0: the plain pseudo-inverse",
        low=0.0,
        live=True,
    )
    u_max: float = setting(
        0.9,
        help="joint-speed clamp as a fraction of each joint's velocity limit",
        low=0.0,
        low_open=True,
        high=1.0,
        live=True,
    )
    null_gain: float = setting(
        2.0,
        help="gain of the null-space pull towards the posture at the start (0: none)",
        unit="1/s",
        low=0.0,
        live=True,
    )
    null_speed_max: float = setting(
        0.3,
        help="bound on the null-space pull's joint speed, its largest joint's (inf: none)",
        unit="rad/s",
        low=0.0,
        low_open=True,
        inf_ok=True,
    )
    latency_ticks: int = setting(
        1,
        help="ticks from an image to its command, which the controller predicts across",
        unit="ticks",
        low=0,
        high=30,
        alias="latency",
        live=True,
    )
    ff_meas_noise_px: float = setting(
        0.5, help="measurement noise of the target-motion filter", unit="px", low=0.0, low_open=True
    )
    ff_accel_px_s2: float = setting(
        300.0,
        help="process noise of the constant-velocity model: the target's image acceleration",
        unit="px/s^2",
        low=0.0,
        low_open=True,
    )
    ff_maneuver_gate: float = setting(
        4.0,
        help="normalised innovation above which the filter re-opens its covariance (ff_model cv, ca)",
        low=0.0,
        low_open=True,
    )
    landmark_gate_px: float = setting(
        1.5,
        help="residual above which a landmark is left out of the transition fit (grows under noise)",
        unit="px",
        low=0.0,
        low_open=True,
        live=True,
    )
    explore_step: float = setting(
        0.02, help="joint step of the initial exploration", unit="rad", low=0.0, low_open=True, high=0.2
    )
    explore_cycles: int = setting(2, help="exploration cycles over every joint, at least", low=1, high=10)
    explore_max_cycles: int = setting(
        8,
        help="exploration cycles at most: past explore_cycles, longer held steps while the initial "
        "Jacobian's relative standard error exceeds explore_rel_se",
        low=1,
        high=20,
    )
    explore_rel_se: float = setting(
        0.1,
        help="relative standard error of the initial Jacobian the exploration goes on for",
        low=0.0,
        low_open=True,
    )
    x_od: tuple[float, float, float, float] | None = setting(
        None, help="desired feature [x1, y1, x2, y2]", unit="px", none_means="the centre of both images"
    )
    dt: float = setting(1.0 / 30.0, help="control period T", unit="s", low=0.0, low_open=True)
    drive_id: bool = setting(
        True,
        help="identify the joint drive online and predict across the latency with it (false: the told "
        "pipeline, each command moving the joints latency_ticks later)",
    )
    drive_lags: int = setting(
        12, help="length of the identified drive's impulse response", unit="ticks", low=1, high=60
    )
    drive_forget: float = setting(
        0.99, help="forgetting factor of the drive identification per tick", low=0.0, low_open=True, high=1.0
    )
    drive_prior: float = setting(
        0.01, help="weight of the told pipeline as the identification's prior", unit="(rad/s)^2", low=0.0, low_open=True
    )
    ff_model: str = setting(
        "imm",
        help="target-motion filter: imm (constant velocity and acceleration interacting), ca (constant "
        "acceleration) or cv (constant velocity: the paper's feed-forward of velocity only)",
        choices=FF_MODELS,
    )
    ff_jerk_px_s3: float = setting(
        2000.0,
        help="process noise of the constant-acceleration model: the target's image jerk",
        unit="px/s^3",
        low=0.0,
        low_open=True,
    )
    ff_restart_gate: float = setting(
        4.0,
        help="imm: normalised innovation of both models above which they restart (an instant reversal)",
        low=0.0,
        low_open=True,
    )
    ff_imm_switch: float = setting(
        0.02,
        help="imm: probability per tick of a switch between its models",
        low=0.0,
        low_open=True,
        high=0.5,
        high_open=True,
    )
    ff_fill: bool = setting(
        True,
        help="a tick without a plausible VSTIF: measure the target's motion as dx_o - J dtheta, and judge "
        "the VSTIF against the observed change less the filtered motion (false: skip such ticks, judge "
        "against J dtheta)",
    )
    ff_shrink: bool = setting(
        False, help="imm: feed the velocity forward weighed by what the filter knows of it, v v^2 / (v^2 + var v)"
    )
    ff_weigh: bool = setting(
        True,
        help="extended: weigh the target motion fed forward per coordinate by how well it predicted the "
        "motion the VSTIF observed once its time came, alpha = clip(<p, o> / <p, p>, 0, 1) over ff_weigh_window "
        "ticks (controller.ff_weight)",
    )
    ff_weigh_window: float = setting(
        30.0, help="ff_weigh: the fading window of the judgement", unit="ticks", low=1.0, low_open=True, high=1000.0
    )
    ff_weigh_span: int = setting(
        24,
        help="ff_weigh: the ticks each judgement sums, predicted against observed motion (the target's "
        "displacement over them, not one tick's velocity)",
        unit="ticks",
        low=1,
        high=100,
    )
    # each addition to the published method, switched off by its own setting (controller.<field>)
    guard: bool = setting(
        True,
        help="scale a command faster than u_max of the velocity limits as a whole and stop a joint a margin "
        "before its limit (false: the published plain joint clamp, each joint clipped on its own)",
    )
    ff_accel: bool = setting(
        True, help="ff_model imm or ca, with drive_id: feed the target's filtered image acceleration forward too"
    )
    ff_filter: bool = setting(
        True,
        help="extended: feed forward the ff_model filter's estimate of the target's image motion (false: "
        "the published eq. 29, the last tick's dx'_ro / T unfiltered)",
    )
    explore_until_known: bool = setting(
        True,
        help="explore on past explore_cycles while the initial Jacobian's relative standard error exceeds "
        "explore_rel_se (false: exactly explore_cycles cycles)",
    )
    explore_target_motion: bool = setting(
        True,
        help="fit the initial Jacobian with the target's own image motion over time beside it (a smooth "
        "spline in time per feature coordinate, kept where the data show it), so a target that moves "
        "during the exploration is not booked to the joints; false: the target assumed still",
    )
    vstif_gate: bool = setting(
        True,
        help="extended: reject a VSTIF whose self-motion disagrees with the one expected otherwise (the "
        "Jacobian frozen that tick); false: every VSTIF is used",
    )

    def __post_init__(self):
        check_fields(self)
        if self.explore_max_cycles < self.explore_cycles:
            raise ConfigError(
                f"explore_max_cycles must be a whole number from explore_cycles ({self.explore_cycles}) to 20, "
                f"got {self.explore_max_cycles!r}"
            )
        if self.x_od is not None and not (
            len(self.x_od) == 4
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in self.x_od)
        ):
            raise ConfigError("x_od must be 4 finite numbers [x1, y1, x2, y2] (px)")


#: The controller presets (``controller.preset``, ``--controller``): the settings each sets.
#: ``published``: the controllers as the paper built them, every addition of ours switched off:
#: the published RLS estimate and eq. 29 (its feed-forward the last tick's ``dx'_ro / T``), no
#: identified drive, no target-motion filter, no damping (the plain pseudo-inverse), no
#: null-space pull, a joint clamp for a guard, the exploration's fixed cycles with the target assumed
#: still, every VSTIF used.
CONTROLLER_PRESETS: dict[str, dict] = {
    "ours": {},
    "published": {
        "drive_id": False,
        "ff_filter": False,
        "ff_accel": False,
        "ff_fill": False,
        "damping": 0.0,
        "null_gain": 0.0,
        "guard": False,
        "explore_until_known": False,
        "explore_target_motion": False,
        "vstif_gate": False,
        "ff_weigh": False,
    },
}
