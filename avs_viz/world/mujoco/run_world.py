"""The MuJoCo world as the run loop sees it (:class:`avs_viz.interface.World`).

:class:`MujocoRunWorld` is a :class:`~avs_viz.world.kinematic.SimulatedWorld` as the
kinematic world is: joint commands and time in, observations and calibration marks out,
MuJoCo's :class:`MujocoWorld` as its :attr:`truth` (``q``, ``target_position()``,
``true_features(points)``, ``true_jacobian()``, ``camera_poses()``) for the metrics only;
``avs_viz.worlds.make_world`` builds it for ``world.engine = "mujoco"``.

Random streams, as the kinematic world's (children of ``SeedSequence(seed).spawn(6)``):
``0`` the layout (so the same seed gives the same scene), ``1`` the vision's noise and the start
pose's calibration view, ``3`` the frame drops (one draw per image pair), ``4`` the later
calibration views. Render vision's sensor-noise bank and the textures come from ``seed``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ...tracker import TrackerConfig
from ..config import WorldConfig
from ..kinematic import SimulatedWorld
from ..scenario import scenario_of
from ..sensors import GeometricVision
from .drive import DriveConfig
from .vision import MujocoRenderVision
from .world import MujocoWorld


class MujocoRunWorld(SimulatedWorld):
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
        scenario = scenario_of(config.vary_scene, seeds, config.arm)
        truth = MujocoWorld(
            config,
            np.random.default_rng(seeds[0]),
            scenario=scenario,
            dt=dt,
            latency_ticks=latency_ticks,
            drive=drive,
            texture_seed=seed,
            principal=principal,
        )
        noise, vision_rng = config.pixel_noise, np.random.default_rng(seeds[1])
        if config.vision == "render":
            vision = MujocoRenderVision(truth, noise, vision_rng, seed=seed, tracker=tracker)
        else:
            vision = GeometricVision(truth, noise, vision_rng)
        super().__init__(truth, vision, seeds, seed, dt)
