"""Today's simulated world behind :class:`avs_viz.interface.World`: the kinematic arm, its
plant of real hardware, the rig, the target and the vision, with the lost image pairs.

The run loop sees only the protocol: commands and time in, observations and calibration
marks out. The ground truth (:class:`~avs_viz.world.world.World`: the arm's joints, where
the target is, the true projections and Jacobian) is :attr:`KinematicWorld.truth`, for the
metrics and the demo's drawing; the controller never receives it.

Random streams (children of ``SeedSequence(seed).spawn(6)``, the same as before the seam):
``0`` the scene's layout and a random path, ``1`` the vision's noise (pixel noise; render
vision's image noise) and the start pose's calibration view, ``3`` the frame drops (one
draw per image pair, whatever the probability), ``4`` the noise of every later calibration
view, ``5`` the scenario when ``vary_scene`` is on (:mod:`~avs_viz.world.scenario`). Child
``2`` is unused (kept so the others keep their streams).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from ..interface import JointLimits, Observation, StepCheck, TrackedFeatures
from ..tracker import TrackerConfig
from .config import WorldConfig
from .plant import frame_dropped
from .scenario import scenario_of
from .sensors import GeometricVision, RenderVision
from .world import World

_FEATURES = tuple(f.name for f in dataclasses.fields(TrackedFeatures))


class SimulatedWorld:
    """A simulated world as the run loop sees it (:class:`~avs_viz.interface.World`), whoever
    simulates it: its truth (a :class:`~avs_viz.world.world.World`: the kinematic one, or
    MuJoCo's) and its vision (geometric, or rendered and tracked), with the lost image pairs
    and the calibration views' noise. A world is this with its own truth and vision
    (:class:`KinematicWorld`; :class:`~avs_viz.world.mujoco.run_world.MujocoRunWorld`).

    Args:
        truth: the ground truth (metrics and drawing only).
        vision: what measures it (``measure()``, ``calibration_points(rng)``, ``images``).
        seeds: the run's child seed sequences (``SeedSequence(seed).spawn(6)``): ``3`` the frame
            drops, ``4`` the calibration views after the start pose's.
        seed: the run's seed (a new path's random curve).
        dt: the period of a tick [s].
    """

    def __init__(self, truth, vision, seeds: Sequence[np.random.SeedSequence], seed: int, dt: float):
        #: the ground truth (:class:`~avs_viz.interface.Truth`): metrics and drawing only
        self.truth = truth
        self.vision = vision
        self._drop_rng = np.random.default_rng(seeds[3])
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
        """The world's settings now (after the last :meth:`apply`)."""
        return self.truth.config

    def joint_limits(self) -> JointLimits:
        return self.truth.joint_limits()

    # ------------------------------------------------------------------ sensors
    def sense(self) -> Observation | None:
        """The image pair now, tracked: ``None`` when it is lost (one draw from the drop stream
        per pair, whatever ``frame_drop``), else the vision's features with the joints and time."""
        w = self.truth
        if frame_dropped(self._drop_rng, w.config.frame_drop):
            return None
        m = self.vision.measure()
        return Observation(t=w.t, theta=w.q.copy(), **{k: getattr(m, k) for k in _FEATURES})

    def calibration_marks(self) -> tuple[np.ndarray, np.ndarray]:
        """The marks seen by both cameras at this pose, with the pixel noise: the first call's
        (the start pose's) drawn from the vision's stream, as when it was the only view; every
        later one from the calibration views' own stream."""
        rng = None if self._marks_taken == 0 else self._calibration_rng
        self._marks_taken += 1
        return self.vision.calibration_points(rng)

    def images(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Copies of the grey images render vision tracked last (while every feature is found,
        only its search windows are drawn); ``None`` in geometric vision."""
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
        """Take the live settings of ``config``: a new path restarts the target at its start (its
        random curve from the run's seed); a new speed or reversal acceleration on the line
        retimes it from where the target is (refused, with nothing changed, when the
        acceleration cannot reach the speed); the plant and the pixel noise are retuned."""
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
        """Release the vision's resources: render vision's second camera thread, a renderer's GL
        context (safe to call twice)."""
        close = getattr(self.vision, "close", None)
        if close is not None:
            close()


class KinematicWorld(SimulatedWorld):
    """The simulated arm and cameras as the run loop sees them (:class:`~avs_viz.interface.World`).

    Args:
        config: the world's settings.
        seeds: the run's child seed sequences (``SeedSequence(seed).spawn(6)``).
        seed: the run's seed (the renderer's textures and noise bank; a new path's random curve).
        dt: the period of a tick [s].
        latency_ticks: the controller's latency: the true delay when ``config.plant_delay_s``
            is ``None`` (a later :meth:`apply` keeps it).
        camera_thread: render vision: the right camera on a second thread (the same numbers).
        tracker: render vision: the template trackers' policy (``tracker.*``; default: its defaults).
    """

    def __init__(
        self,
        config: WorldConfig,
        seeds: Sequence[np.random.SeedSequence],
        seed: int,
        dt: float,
        latency_ticks: int = 1,
        camera_thread: bool = False,
        tracker: TrackerConfig | None = None,
    ):
        scenario = scenario_of(config.vary_scene, seeds, config.arm)
        truth = World(config, np.random.default_rng(seeds[0]), dt=dt, latency_ticks=latency_ticks, scenario=scenario)
        noise, vision_rng = config.pixel_noise, np.random.default_rng(seeds[1])
        if config.vision == "render":
            vision = RenderVision(truth, noise, vision_rng, seed=seed, camera_thread=camera_thread, tracker=tracker)
        else:
            vision = GeometricVision(truth, noise, vision_rng)
        super().__init__(truth, vision, seeds, seed, dt)
