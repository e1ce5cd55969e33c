"""The MuJoCo world in a closed loop: the project's controller servoes MuJoCo's arm.

The loop is the world protocol's tick (``sense``, ``controller.step``, ``command``, ``step``,
``start_target``), on :class:`MujocoRunWorld`; the controller sees only MuJoCo's pixels, joint
values and time. And the project's own ``Simulation``, unchanged, with the MuJoCo world swapped
in (``bench/mujoco_run.py``), against the kinematic world of the same seed.
"""

from pathlib import Path

import numpy as np
import pytest
from _util import skip_without_offscreen_gl

import avs_viz.world.mujoco  # noqa: F401  (picks the offscreen GL backend before MuJoCo is imported)

pytest.importorskip("mujoco")
skip_without_offscreen_gl()

from avs_viz import interface  # noqa: E402
from avs_viz.config import RunConfig  # noqa: E402
from avs_viz.controller.control import AVSController  # noqa: E402
from avs_viz.world.mujoco.run_world import MujocoRunWorld  # noqa: E402

BENCH = Path(__file__).resolve().parents[1] / "bench" / "mujoco_run.py"


def test_it_has_the_world_protocols_shape():
    run = RunConfig(duration=2.0)
    world = MujocoRunWorld(run.world, np.random.SeedSequence(0).spawn(5), seed=0, dt=run.controller.dt)
    for name in ("dt", "n_joints", "image_size", "t", "t_track", "last_step", "truth"):
        assert hasattr(world, name), name
    for name in ("joint_limits", "sense", "calibration_marks", "command", "step", "start_target", "apply", "images"):
        assert callable(getattr(world, name)), name
    protocol = getattr(interface, "World", None)
    if protocol is not None:  # the world branch's protocol, once merged
        assert isinstance(world, protocol)
    world.close()
    world.close()


@pytest.mark.parametrize("vision", ["geometric", "render"])
def test_the_controller_tracks_the_target_in_mujoco(vision):
    run = RunConfig(duration=2.0, seed=3).with_(vision=vision, mode="conventional", speed_mm_s=150.0)
    c = run.controller
    world = MujocoRunWorld(
        run.world,
        np.random.SeedSequence(run.seed).spawn(5),
        seed=run.seed,
        dt=c.dt,
        latency_ticks=c.latency_ticks,
    )
    controller = AVSController(c, world.joint_limits(), world.image_size)
    errors, lost = [], 0
    for _ in range(600):
        tracking = controller.phase == "track"
        obs = world.sense()
        u = controller.step(obs)
        x_true = world.truth.true_features(world.truth.target_position()[None])[0]
        if tracking:
            errors.append(float(np.hypot(*(x_true[:2] - controller.x_od[:2]))))
            lost += not obs.target_ok
        world.command(u, obs.t)
        world.step()
        if not tracking and controller.phase == "track":
            world.start_target()
        if world.t_track >= run.duration:
            break
    world.close()
    assert world.t_track >= run.duration and lost == 0
    # conventional AVS lags a moving target: 5.2 px here (measured, both visions); 4.2 px in the
    # kinematic world at seed 0 (docs/mujoco.md)
    assert np.mean(errors[30:]) < 8.0


def test_the_projects_simulation_runs_in_both_worlds():
    run = RunConfig(duration=2.0, seed=1).with_(vision="geometric")
    from avs_viz.sim import Simulation

    kin = Simulation(run, camera_thread=False).run()
    mj = Simulation(run.with_(engine="mujoco"), camera_thread=False).run()
    assert mj.world == "mujoco" and kin.world == "kinematic" and mj.mujoco_version is not None
    assert not kin.lost and not mj.lost
    assert mj.exploration_ticks == kin.exploration_ticks
    assert mj.mean_error_px == pytest.approx(kin.mean_error_px, abs=0.5)
