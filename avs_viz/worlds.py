"""The one door from a run's settings to a world: :func:`make_world`.

The run loop (:class:`~avs_viz.sim.Simulation`) builds its world here and from then on talks
to it through :class:`avs_viz.interface.World` only; a second world (MuJoCo) is one more
branch here, chosen by a setting, and neither the run loop nor the controller changes.
"""

from __future__ import annotations

import importlib.metadata
import os
from collections.abc import Sequence

import numpy as np

from .config import RunConfig
from .errors import ConfigError
from .interface import World
from .world.kinematic import KinematicWorld


def usable_cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def make_world(run: RunConfig, seeds: Sequence[np.random.SeedSequence], camera_thread: bool | None = None) -> World:
    """The world of ``run`` (``world.engine``): the kinematic one
    (:class:`~avs_viz.world.kinematic.KinematicWorld`) or MuJoCo's; ConfigError, with the
    install command, for MuJoCo when it is not installed.

    Args:
        run: the run's settings (its ``plant_delay_s`` resolved, or ``None``: the controller's
            latency is the true delay).
        seeds: the run's child seed sequences, ``SeedSequence(run.seed).spawn(6)``.
        camera_thread: render vision: the right camera on a second thread; default: when this
            process may use more than one core (the numbers are the same either way).
    """
    if camera_thread is None:
        camera_thread = run.world.vision == "render" and usable_cores() > 1
    c = run.controller
    if run.world.engine == "mujoco":
        return _mujoco_world(run, seeds)
    return KinematicWorld(
        run.world,
        seeds,
        seed=run.seed,
        dt=c.dt,
        latency_ticks=c.latency_ticks,
        camera_thread=bool(camera_thread),
        tracker=run.tracker,
    )


def mujoco_version() -> str | None:
    """MuJoCo's version, or None when it is not installed (asked of the installed package's
    metadata: MuJoCo itself is imported only when a world is built in it)."""
    try:
        return importlib.metadata.version("mujoco")
    except importlib.metadata.PackageNotFoundError:
        return None


def _mujoco_world(run: RunConfig, seeds) -> World:
    """MuJoCo's world (:class:`~avs_viz.world.mujoco.run_world.MujocoRunWorld`); MuJoCo is imported
    only here, when a run asks for it."""
    if mujoco_version() is None:
        raise ConfigError('--world mujoco needs MuJoCo: pip install -e ".[mujoco]"')
    from .world.mujoco.drive import DriveConfig
    from .world.mujoco.run_world import MujocoRunWorld

    w, c = run.world, run.controller
    drive = DriveConfig(tau_s=w.mujoco_tau_s, armature=w.mujoco_armature)
    return MujocoRunWorld(
        w, seeds, seed=run.seed, dt=c.dt, latency_ticks=c.latency_ticks, drive=drive, tracker=run.tracker
    )
