"""The MuJoCo world as the run loop's world protocol sees it (``interface.World`` on the world branch).

:class:`MujocoRunWorld` has the shape of the kinematic ``KinematicWorld``: joint commands and
time in, observations and calibration marks out, MuJoCo's :class:`MujocoWorld` as its
:attr:`truth` (``q``, ``target_position()``, ``true_features(points)``, ``true_jacobian()``,
``camera_poses()``) for the metrics only. It depends on no protocol class: it offers the
methods, so a world factory can return it beside the kinematic world.

Random streams, as the kinematic world's (children of ``SeedSequence(seed).spawn(6)``):
``0`` the layout (so the same seed gives the same scene), ``1`` the vision's noise and the start
pose's calibration view, ``3`` the frame drops (one draw per image pair), ``4`` the later
calibration views. Render vision's sensor-noise bank and the textures come from ``seed``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from ...interface import JointLimits, Observation, TrackedFeatures
from ...tracker import TrackerConfig
from ..config import WorldConfig
from ..plant import frame_dropped
from ..robot import ARM_SPECS
from ..scenario import FIXED, draw_scenario
from ..sensors import GeometricVision
from ..world import StepCheck
from .drive import DriveConfig
from .vision import MujocoRenderVision
from .world import MujocoWorld

_FEATURES = tuple(f.name for f in dataclasses.fields(TrackedFeatures))


class MujocoRunWorld:
    """MuJoCo's arm and cameras as the run loop sees them.

    Args:
        config: the world's settings (the kinematic plant's servo lag and acceleration bound are
            unused: the arm's own dynamics make them).
        seeds: the run's child seed sequences (``SeedSequence(seed).spawn(6)``).
        seed: the run's seed (textures, the sensor-noise bank, a new path's random curve).
        dt: the period of a tick [s].
        latency_ticks: the controller's latency: the true delay when ``config.plant_delay_s`` is ``None``.
        camera_thread: accepted for the kinematic world's signature; MuJoCo renders on the
            calling thread (its GL context belongs to one thread).
        drive, principal: :class:`MujocoWorld`'s.
    """

    def __init__(
        self,
        config: WorldConfig,
        seeds: Sequence[np.random.SeedSequence],
        seed: int,
        dt: float,
        latency_ticks: int = 1,
        camera_thread: bool = False,
        drive: DriveConfig | None = None,
        principal: str = "project",
        tracker: TrackerConfig | None = None,
    ):
        #: the ground truth: metrics and drawing only
        scenario = FIXED
        if config.vary_scene:  # the scenario's own stream, the sixth child, as the kinematic world's
            scenario = draw_scenario(np.random.default_rng(seeds[5]), len(ARM_SPECS[config.arm].q_seed))
        self.truth = MujocoWorld(
            config,
            np.random.default_rng(seeds[0]),
            scenario=scenario,
            dt=dt,
            latency_ticks=latency_ticks,
            drive=drive,
            texture_seed=seed,
            principal=principal,
        )
        self._drop_rng = np.random.default_rng(seeds[3])
        noise, vision_rng = config.pixel_noise, np.random.default_rng(seeds[1])
        if config.vision == "render":
            self.vision = MujocoRenderVision(self.truth, noise, vision_rng, seed=seed, tracker=tracker)
        else:
            self.vision = GeometricVision(self.truth, noise, vision_rng)
        self._calibration_rng = np.random.default_rng(seeds[4])
        self._marks_taken = 0
        self._seed = int(seed)
        self.dt = float(dt)

    # ------------------------------------------------------------------ what the run reads
    @property
    def n_joints(self) -> int:
        return self.truth.n_joints

    @property
    def image_size(self) -> tuple[int, int]:
        c = self.truth.config
        return (c.width, c.height)

    @property
    def t(self) -> float:
        return self.truth.t

    @property
    def t_track(self) -> float:
        return self.truth.t_track

    @property
    def last_step(self) -> StepCheck:
        return self.truth.last_step

    @property
    def config(self) -> WorldConfig:
        return self.truth.config

    def joint_limits(self) -> JointLimits:
        return self.truth.joint_limits()

    # ------------------------------------------------------------------ sensors
    def sense(self) -> Observation | None:
        """The image pair now, tracked; ``None`` when it is lost (one draw per pair)."""
        w = self.truth
        if frame_dropped(self._drop_rng, w.config.frame_drop):
            return None
        m = self.vision.measure()
        return Observation(t=w.t, theta=w.q.copy(), **{k: getattr(m, k) for k in _FEATURES})

    def calibration_marks(self) -> tuple[np.ndarray, np.ndarray]:
        """The marks seen by both cameras at this pose, with the pixel noise (the first call's
        from the vision's stream, later ones from the calibration views' own)."""
        rng = None if self._marks_taken == 0 else self._calibration_rng
        self._marks_taken += 1
        return self.vision.calibration_points(rng)

    def images(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Copies of the grey images render vision tracked last; ``None`` in geometric vision."""
        ims = self.vision.images
        return None if ims is None else (ims[0].copy(), ims[1].copy())

    # ------------------------------------------------------------------ the arm and the target
    def command(self, u: np.ndarray, t_image: float) -> None:
        self.truth.plant.command(u, t_image)

    def step(self) -> None:
        self.truth.step()

    def start_target(self) -> None:
        self.truth.target_moving = True

    def apply(self, config: WorldConfig) -> None:
        """The live settings of ``config``, as the kinematic world takes them: a new path restarts
        the target, a new line speed retimes it, the delay and the pixel noise are retuned; the
        exposure and the lens distortion act from the next image (a new ``k1``: new remap maps)."""
        w = self.truth
        old = w.config
        line = None
        if config.path == old.path and (config.speed_mm_s, config.target_accel) != (old.speed_mm_s, old.target_accel):
            line = w.retimed_line(config.speed_mm_s, config.target_accel)  # may refuse: nothing changed yet
        w.config = config
        if config.path != old.path:
            w.set_path(config.path, np.random.default_rng(self._seed))
        elif line is not None:
            w.set_line(line)
        w.retune_plant()
        self.vision.noise_px = config.pixel_noise

    def close(self) -> None:
        """Free the renderer's GL context (safe to call twice)."""
        close = getattr(self.vision, "close", None)
        if close is not None:
            close()
