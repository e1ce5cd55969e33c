"""The seam between the run loop and a world (:class:`avs_viz.interface.World`).

The kinematic world implements it and its truth is a :class:`~avs_viz.interface.Truth`; a
world without truth runs the same commands and reports no error metrics; a world written in
plain numpy (``tests/_gantry.py``) plugs in without touching ``sim`` or the controller;
what a world gives the run are copies.
"""

import re
from pathlib import Path

import numpy as np
import pytest
from _gantry import GantryWorld

from avs_viz.config import RunConfig
from avs_viz.interface import Observation, Truth, World
from avs_viz.sim import Simulation
from avs_viz.worlds import make_world

ERROR_KEYS = (
    "mean_error_px",
    "max_error_px",
    "vstif_error_px",
    "jacobian_rel_error",
    "tracker_error_px",
    "startup_s",
    "posture_offset_rad",
)
TIMING_KEYS = ("wall_s", "realtime_factor", "tick_ms_mean", "tick_ms_first_min", "tick_ms_last_min")


def _run(vision="geometric", **changes) -> RunConfig:
    return RunConfig(duration=2.0, seed=1).with_(vision=vision, speed_mm_s=600.0, **changes)


class WithoutTruth:
    """A world as a real arm's would be: the same sensors and drives, no truth."""

    truth = None

    def __init__(self, world):
        self._world = world

    def __getattr__(self, name):
        return getattr(self._world, name)


def test_the_kinematic_world_is_a_world_and_its_truth_a_truth():
    sim = Simulation(_run(), camera_thread=False)
    assert isinstance(sim.world, World) and isinstance(sim.world.truth, Truth)
    assert isinstance(WithoutTruth(sim.world), World) and isinstance(GantryWorld(), World)


@pytest.mark.parametrize("vision", ["geometric", "render"])
def test_a_world_without_truth_runs_the_same_and_reports_no_error_metrics(vision):
    """The truth is never fed back: without it the commands, measurements and counters are the
    same to the bit, and the error metrics are null (``None`` in JSON)."""
    run = _run(vision, frame_drop=0.1)
    with_truth = Simulation(run, camera_thread=False)
    res = with_truth.run().to_json()
    world = make_world(run, np.random.SeedSequence(run.seed).spawn(5), camera_thread=False)
    blind = Simulation(run, world=WithoutTruth(world))
    res_blind = blind.run().to_json()
    assert all(res[k] is not None for k in ERROR_KEYS if k != "vstif_error_px" or run.controller.mode == "extended")
    assert all(res_blind[k] is None for k in ERROR_KEYS)
    same = set(res) - set(ERROR_KEYS) - set(TIMING_KEYS) - {"rss_mb_start", "rss_mb_end"}
    assert {k: res_blind[k] for k in same} == {k: res[k] for k in same}
    assert len(blind.records) == len(with_truth.records)
    for a, b in zip(blind.records, with_truth.records):
        np.testing.assert_array_equal(a.u, b.u)
        np.testing.assert_array_equal(a.x_meas, b.x_meas)
        assert np.isnan(a.x_true).all() and np.isnan(a.error_px)


@pytest.mark.parametrize("mode", ["extended", "dynamic-broyden"])
def test_a_numpy_world_plugs_in_without_touching_sim_or_the_controller(mode):
    """The gantry of ``tests/_gantry.py`` (its own cameras, drives and delay queue): the run
    explores, calibrates (extended) and tracks its swinging target within a pixel, by the
    gantry's own reckoning; the run itself has no truth to report."""
    world = GantryWorld(speed=0.1)
    sim = Simulation(RunConfig(duration=4.0, seed=0).with_(mode=mode), world=world)
    res = sim.run().to_json()
    assert all(res[k] is None for k in ERROR_KEYS) and not res["lost"]
    assert (res["calibration_views"] > 0) == (mode == "extended")
    errors = []
    for _ in range(60):
        sim.tick()
        x = np.concatenate(world.project(world.target()))
        errors.append(np.hypot(*(x - sim.controller.x_od)[:2]))
    assert np.mean(errors) < 1.0 and max(errors) < 2.0


def test_the_design_docs_minimal_world_runs():
    """The example of ``docs/design.md`` ("Connecting your own arm and cameras") as written."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "design.md").read_text()
    section = text[text.index("## Connecting your own arm and cameras") :]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    ns: dict = {}
    exec(compile(blocks[1], "design.md", "exec"), ns)  # the class
    exec(compile(blocks[2].replace("duration=4.0", "duration=2.0"), "design.md", "exec"), ns)  # the run
    assert isinstance(ns["world"], World) and ns["result"].mean_error_px != ns["result"].mean_error_px
    assert ns["result"].to_json()["mean_error_px"] is None and ns["result"].calibration_views > 0
    x = np.concatenate(ns["world"].project(ns["world"].target()))
    assert np.abs(x - ns["sim"].controller.x_od).max() < 2.0


@pytest.mark.parametrize("vision", ["geometric", "render"])
def test_what_a_world_gives_is_copies(vision):
    """Observations, calibration marks and images share no memory with the world's state, nor
    with each other from one tick to the next; scribbling on them moves nothing."""
    sim = Simulation(_run(vision, noise_px=0.0), camera_thread=False)
    w, truth = sim.world, sim.world.truth

    def state():
        out = [truth.q, truth.landmarks, truth.calibration, truth.target_start, *(w.vision.images or ())]
        return out + ([w.vision.left.uv, w.vision.right.uv] if vision == "render" else [])

    given = []
    for _ in range(2):
        obs = w.sense()
        assert isinstance(obs, Observation)
        given.append([obs.theta, obs.target_left, obs.target_right, obs.landmarks_left, obs.landmarks_right])
        given[-1] += [obs.landmarks_ok, *w.calibration_marks()]
        given[-1] += [] if w.images() is None else list(w.images())
        for a in given[-1]:
            assert isinstance(a, np.ndarray)
            assert not any(np.may_share_memory(a, s) for s in state())
        w.command(np.zeros(w.n_joints), obs.t)
        w.step()
    for a, b in zip(*given):
        assert not np.may_share_memory(a, b)
    q = truth.q.copy()
    given[1][0][:] = 123.0
    np.testing.assert_array_equal(truth.q, q)
    assert (w.images() is None) == (vision == "geometric")


def test_a_lost_pair_is_none_one_draw_per_pair():
    """``sense()`` is ``None`` for a lost pair; the drops at a smaller probability are a subset of
    those at a larger one (one uniform draw per pair, from the world's own stream)."""

    def lost(p):
        w = Simulation(_run(frame_drop=p), camera_thread=False).world
        out = []
        for _ in range(60):
            out.append(w.sense() is None)
            w.step()
        return np.array(out)

    none, some, more = lost(0.0), lost(0.2), lost(0.9)
    assert not none.any() and 0 < some.sum() < more.sum() < 60
    assert not (some & ~more).any()
