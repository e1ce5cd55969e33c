"""The simulated world, the headless loop and their contracts with the controller.

Seeds: every random choice is seeded. The world tests' seeds (``default_rng(0..3)``) only
place the marks and draw a random path; the assertions are geometry that holds for any
layout. The closed-loop tests run seed 0 unless they say otherwise (4 and 5 in the
determinism test: any two differ); their thresholds held for each of seeds 0-5 when last
measured (extended 6.6-8.5 times better than conventional, noise-free VSTIF below 4e-12 px).
"""

import dataclasses
import json

import numpy as np
import pytest

from avs_viz.config import RunConfig, WorldConfig
from avs_viz.errors import ConfigError
from avs_viz.interface import Observation
from avs_viz.jsonout import dumps, plain
from avs_viz.sim import Simulation
from avs_viz.world.world import World


def _geo(**kw):
    kw.setdefault("vision", "geometric")
    duration = kw.pop("duration", 3.0)
    return RunConfig(duration=duration).with_(**kw)


def test_observation_fields_are_only_pixels_joints_and_time():
    names = {f.name for f in dataclasses.fields(Observation)}
    assert names == {
        "t",
        "theta",
        "target_left",
        "target_right",
        "target_ok",
        "landmarks_left",
        "landmarks_right",
        "landmarks_ok",
    }


def test_observations_do_not_alias_world_state():
    sim = Simulation(_geo(noise_px=0.0))
    obs = sim.observe()
    w = sim.world.truth
    for arr in (
        obs.theta,
        obs.target_left,
        obs.target_right,
        obs.landmarks_left,
        obs.landmarks_right,
        obs.landmarks_ok,
    ):
        assert isinstance(arr, np.ndarray)
        for truth in (w.q, w.landmarks, w.calibration, w.target_start):
            assert not np.may_share_memory(arr, truth)
    q_before = w.q.copy()
    obs.theta[:] = 123.0  # a controller scribbling on its observation must not move the arm
    np.testing.assert_array_equal(w.q, q_before)


def test_marks_are_visible_in_both_images_at_the_start_pose():
    for landmarks in (3, 12):
        w = World(WorldConfig(landmarks=landmarks), np.random.default_rng(0))
        p = w.project(margin=20.0)
        assert p.target_visible
        assert p.landmarks_visible.all() and len(p.landmarks_left) == landmarks
        assert p.calibration_visible.all() and len(p.calibration_left) == 5
        # the target starts centred in both images (the rig verges at the target's distance)
        np.testing.assert_allclose(p.target_left, [320, 240], atol=1e-6)
        np.testing.assert_allclose(p.target_right, [320, 240], atol=1e-6)


def test_projected_speed_matches_the_papers_calibration():
    """150 mm/s at 1.5 m projects to about 32.4 px/s (f = 324 px)."""
    w = World(WorldConfig(speed_mm_s=150.0), np.random.default_rng(0))
    x0 = w.true_feature()
    w.target_moving = True
    w.step(np.zeros(w.n_joints))
    dx = (w.true_feature() - x0) / w.dt
    assert abs(np.linalg.norm(dx[:2]) - 32.4) < 0.5


def test_true_jacobian_matches_a_forward_difference():
    w = World(WorldConfig(), np.random.default_rng(1))
    rng = np.random.default_rng(2)
    for _ in range(10):  # away from the start pose, with the target off-centre
        w.step(rng.normal(0, 0.3, w.n_joints))
    w.path_distance = 0.2
    J = w.true_jacobian()
    dq = rng.normal(0, 1e-5, w.n_joints)
    x0 = w.true_feature()
    x1 = w.true_feature(w.q + dq)
    np.testing.assert_allclose(x1 - x0, J @ dq, atol=1e-6)


def test_world_keeps_joints_within_limits_and_ignores_non_finite_commands():
    w = World(WorldConfig(), np.random.default_rng(0))
    for _ in range(200):
        w.step(np.full(w.n_joints, 100.0))
    assert np.all(w.q <= w.arm.upper + 1e-12) and np.all(w.q >= w.arm.lower - 1e-12)
    q = w.q.copy()
    w.step(np.full(w.n_joints, np.nan))
    np.testing.assert_array_equal(w.q, q)
    assert not w.last_step.finite


def test_the_world_measures_what_it_had_to_correct_before_its_clamps():
    """``last_step`` is the command as given: how far ``q + u T`` leaves the limits, and its
    speed against the velocity limit (computed here from the arm's published limits)."""
    w = World(WorldConfig(), np.random.default_rng(0))
    lo, hi, v, dt = w.arm.lower, w.arm.upper, w.arm.velocity_limit, w.dt
    u = 0.5 * v  # [rad/s] within the speed limits
    w.step(u)
    assert w.last_step.finite and w.last_step.speed_frac == pytest.approx(0.5) and w.last_step.excess_rad == 0.0
    # joint 2 put 0.01 rad below its upper limit, then commanded 0.03 rad past it in one step
    q = w.q.copy()
    q[2] = hi[2] - 0.01
    w.q = q
    u = np.zeros(w.n_joints)
    u[2] = 0.04 / dt
    assert u[2] < v[2]
    w.step(u)
    assert w.last_step.excess_rad == pytest.approx(0.03, abs=1e-12)
    assert w.q[2] == hi[2]  # the world stopped it there
    # joint 4 0.05 rad above its lower limit, driven down at twice its speed limit
    q = w.q.copy()
    q[4] = lo[4] + 0.05
    w.q = q
    u = np.zeros(w.n_joints)
    u[4] = -2.0 * v[4]
    w.step(u)
    assert w.last_step.speed_frac == pytest.approx(2.0)
    assert w.last_step.excess_rad == pytest.approx(2.0 * v[4] * dt - 0.05, abs=1e-12) and 2.0 * v[4] * dt > 0.05
    assert w.q[4] == lo[4] and np.all(w.q >= lo) and np.all(w.q <= hi)


def test_same_seed_same_numbers():
    a = Simulation(_geo(seed=4, speed_mm_s=300.0)).run().to_json()
    b = Simulation(_geo(seed=4, speed_mm_s=300.0)).run().to_json()
    timing = (
        "wall_s",
        "realtime_factor",
        "tick_ms_mean",
        "tick_ms_first_min",
        "tick_ms_last_min",
        "rss_mb_start",
        "rss_mb_end",
    )
    for k in a:
        if k not in timing:
            assert a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]), k
    c = Simulation(_geo(seed=5, speed_mm_s=300.0)).run().to_json()
    assert c["mean_error_px"] != a["mean_error_px"]


def _refuse(name):
    raise ValueError(f"{name} is not JSON")


def test_run_summaries_are_strict_json():
    """A conventional run has no VSTIF: its error is ``null``, never NaN (which jq would accept)."""
    r = Simulation(_geo(mode="conventional", duration=2.0)).run()
    assert r.vstif_error_px != r.vstif_error_px  # NaN on the object, for arithmetic
    d = r.to_json()
    assert d["vstif_error_px"] is None and isinstance(d["mean_error_px"], float)
    text = json.dumps(d, allow_nan=False)
    assert json.loads(text, parse_constant=_refuse) == d
    assert {"past_limit_ticks", "over_speed_ticks", "guard_clipped_ticks"} <= set(d)


def test_strict_json_turns_every_non_finite_number_into_null():
    obj = {
        "a": float("nan"),
        "b": [np.float64("inf"), -np.inf, 1.5],
        "c": np.array([[1.0, np.nan]]),
        "d": (np.int64(3), np.bool_(True)),
        4: None,
    }
    assert plain(obj) == {"a": None, "b": [None, None, 1.5], "c": [[1.0, None]], "d": [3, True], "4": None}
    assert json.loads(dumps(obj), parse_constant=_refuse)["c"] == [[1.0, None]]
    with pytest.raises(TypeError):
        plain({"x": object()})
    with pytest.raises(ValueError):  # the refusing parser refuses (so the checks above can fail)
        json.loads("[NaN]", parse_constant=_refuse)


def test_noise_free_projective_vstif_is_exact():
    r = Simulation(_geo(noise_px=0.0, speed_mm_s=300.0, model="projective")).run()
    assert r.vstif_error_px < 0.01
    assert not r.lost


def test_extended_beats_conventional_in_geometric_vision():
    ext = Simulation(_geo(speed_mm_s=300.0, duration=6.0)).run()
    conv = Simulation(_geo(speed_mm_s=300.0, duration=6.0, mode="conventional")).run()
    assert ext.mean_error_px < conv.mean_error_px / 3


def test_live_changes_are_validated_before_anything_changes():
    sim = Simulation(_geo(landmarks=3, model="paper"))
    before = sim.run_config
    with pytest.raises(ConfigError):
        sim.apply(model="projective")  # 3 landmarks are too few for it
    with pytest.raises(ConfigError):
        sim.apply(speed_mm_s=-5.0)
    with pytest.raises(ConfigError):
        sim.apply(seed=3)  # not a live setting
    assert sim.run_config == before
    sim.apply(speed_mm_s=600.0, mode="conventional")
    assert sim.world.config.speed_mm_s == 600.0 and sim.controller.config.mode == "conventional"
    # a latency change is only what the controller assumes: the world's true delay stays (its own
    # setting, plant_delay_s), the controller keeps that many of its commands in flight
    sim.explore()
    delay = sim.world.truth.plant.delay_s
    assert delay == sim.run_config.controller.latency_ticks * sim.dt
    for ticks in (3, 1, 0, 2):
        for _ in range(5):
            sim.tick()
        sim.apply(latency_ticks=ticks)
        sim.tick()
        assert len(sim.controller._pending) == ticks
        assert sim.world.truth.plant.delay_s == delay == sim.run_config.world.plant_delay_s
    sim.apply(plant_delay_s=0.05)
    assert sim.world.truth.plant.delay_s == 0.05


@pytest.mark.parametrize("path", ["line", "circle", "eight", "random"])
def test_paths_start_at_the_start_point_and_move_at_the_set_speed(path):
    w = World(WorldConfig(path=path, speed_mm_s=400.0), np.random.default_rng(3))
    np.testing.assert_allclose(w.target_position(), w.target_start, atol=1e-12)
    d = np.linalg.norm(w.target_position(0.01) - w.target_position(0.0))
    assert abs(d - 0.01) < 1e-3
    pts = np.array([w.target_position(s) for s in np.linspace(0, w.path.length, 200)])
    assert np.abs(pts - w.target_start).max() <= 0.31
