"""The dynamic-Broyden mode end to end: the controller in the simulation (geometric vision,
a few seconds), live mode changes, the target-lost path, the JSON and the CLI.

The estimator's equations are tested against a linear plant in ``test_dynamic_broyden.py``.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from avs_viz.config import MODES, RunConfig, WorldConfig
from avs_viz.controller.control import AVSController
from avs_viz.controller.dynamic_broyden import DynamicBroyden, DynamicEstimator, DynamicRLS
from avs_viz.controller.jacobian import BroydenJacobian, RLSJacobian
from avs_viz.sim import Simulation

ROOT = Path(__file__).resolve().parents[1]


def run(duration=4.0, seed=0, **changes) -> RunConfig:
    return RunConfig(world=WorldConfig(vision="geometric"), duration=duration, seed=seed).with_(**changes)


def uncalibrated(sim: Simulation) -> AVSController:
    """Give ``sim`` a controller that was never calibrated (no rectification)."""
    rc = sim.run_config
    sim.controller = AVSController(rc.controller, sim.world.joint_limits(), (rc.world.width, rc.world.height))
    return sim.controller


def test_the_mode_feeds_forward_what_conventional_lacks():
    """The same run (seed, path, 300 mm/s, geometric) as dynamic Broyden and as conventional AVS:
    estimating the target's image velocity with the Jacobian and feeding it forward divides the
    mean error by about five (measured 1.64 against 8.80 px), without landmarks; the mode is one
    of ``MODES``, the names the settings, the command line and the demo offer."""
    assert "dynamic-broyden" in MODES
    res = {m: Simulation(run(mode=m, speed_mm_s=300.0)).run() for m in ("conventional", "dynamic-broyden")}
    dyn, conv = res["dynamic-broyden"], res["conventional"]
    assert dyn.mode == "dynamic-broyden" and dyn.to_json()["vstif_error_px"] is None and not dyn.lost and not conv.lost
    assert dyn.mean_error_px < 0.4 * conv.mean_error_px
    assert dyn.max_error_px < conv.max_error_px


@pytest.mark.parametrize("estimator", ["rls", "broyden"])
def test_closed_loop_tracks_without_landmarks_or_rectification(estimator):
    sim = Simulation(run(mode="dynamic-broyden", estimator=estimator, speed_mm_s=300.0))
    ctrl = uncalibrated(sim)
    res = sim.run()
    assert ctrl.rectifier is None  # never needed
    assert isinstance(ctrl.estimator, DynamicRLS if estimator == "rls" else DynamicBroyden)
    track = [r for r in sim.records if r.phase == "track"]
    assert len(track) == res.steps == 120
    assert all(np.isfinite(r.u).all() and r.x_prime is None and r.target_ok for r in track)
    # the target stays near the centre (the line path at 300 mm/s moves it ~90 px/s): measured
    # 1.64 / 9.43 px (rls) and 1.95 / 9.93 px (broyden), mean / max; bounds about twice that
    assert res.mean_error_px < 4.0 and res.max_error_px < 20.0 and not res.lost
    assert ctrl.status.x_prime is None and ctrl.status.landmarks_used == 0
    assert np.array_equal(ctrl.status.v_target, ctrl.estimator.v) and np.linalg.norm(ctrl.status.v_target) > 0
    out = res.to_json()
    assert out["mode"] == "dynamic-broyden" and out["vstif_error_px"] is None
    assert out["jacobian_rel_error"] is not None
    json.dumps(out, allow_nan=False)


def test_fed_forward_velocity_points_where_the_target_moves():
    """Ground truth from the world, in the test: the target's true image velocity over one
    tick from the arm's pose (the true feature at two target positions, arm frozen)."""
    sim = Simulation(run(mode="dynamic-broyden", speed_mm_s=600.0, duration=3.0))
    uncalibrated(sim)
    sim.run()
    w = sim.world.truth
    cos = []
    for _ in range(30):
        sim.tick()
        p1 = w.target_position()
        x1, x0 = w.true_features(np.stack([p1, sim._prev_target]))
        v_true = (x1 - x0) / sim.dt
        v_est = sim.controller.status.v_target
        if np.linalg.norm(v_true) > 1.0:
            cos.append(v_est @ v_true / (np.linalg.norm(v_est) * np.linalg.norm(v_true)))
    # the line path reverses; most ticks are between reversals, where the estimate points the
    # true way (measured: median cosine 0.999, 27 of 30 ticks above 0.99; -1 at a reversal)
    cos = np.array(cos)
    assert len(cos) > 20 and np.median(cos) > 0.99 and np.mean(cos > 0.95) > 0.75


def test_live_switch_extended_to_dynamic_to_conventional_keeps_running():
    sim = Simulation(run(mode="extended", speed_mm_s=600.0, duration=2.0))
    sim.run()
    ctrl = sim.controller
    assert isinstance(ctrl.estimator, RLSJacobian)
    J = ctrl.J
    sim.apply(mode="dynamic-broyden")
    assert isinstance(ctrl.estimator, DynamicRLS)
    np.testing.assert_array_equal(ctrl.estimator.J, J)
    np.testing.assert_array_equal(ctrl.estimator.v, np.zeros(4))
    for _ in range(60):
        rec = sim.tick()
        assert np.isfinite(rec.u).all() and rec.x_prime is None and rec.target_ok
    assert np.linalg.norm(ctrl.status.v_target) > 0
    J = ctrl.J
    sim.apply(mode="conventional")
    assert isinstance(ctrl.estimator, RLSJacobian) and not isinstance(ctrl.estimator, DynamicEstimator)
    np.testing.assert_array_equal(ctrl.J, J)
    for _ in range(60):
        rec = sim.tick()
        assert np.isfinite(rec.u).all() and rec.target_ok
    np.testing.assert_array_equal(ctrl.status.v_target, np.zeros(4))
    assert rec.error_px < 40.0  # conventional's lag at 600 mm/s: 18.9 px measured


def test_live_rho_and_alpha_reach_the_dynamic_estimators():
    sim = Simulation(run(mode="dynamic-broyden", duration=1.5))
    sim.run()
    sim.apply(rho=0.9)
    assert sim.controller.estimator.rho == 0.9
    sim = Simulation(run(mode="dynamic-broyden", estimator="broyden", duration=1.5))
    sim.run()
    sim.apply(broyden_alpha=0.55)
    assert sim.controller.estimator.alpha == 0.55
    sim.apply(mode="extended")
    assert isinstance(sim.controller.estimator, BroydenJacobian) and sim.controller.estimator.alpha == 0.55


def test_lost_target_forgets_its_velocity_and_the_run_recovers():
    sim = Simulation(run(mode="dynamic-broyden", speed_mm_s=300.0, duration=4.0, occlusions=(("target", 0, 1.5, 2.0),)))
    uncalibrated(sim)
    lost_v = []
    sim.run()
    track = [r for r in sim.records if r.phase == "track"]
    assert any(not r.target_ok for r in track) and track[-1].target_ok
    assert all(np.isfinite(r.u).all() for r in track)
    assert any("target lost" in r.notice for r in track)
    # while lost the estimate of the target's motion is dropped (as extended mode drops its filter's)
    sim2 = Simulation(
        run(mode="dynamic-broyden", speed_mm_s=300.0, duration=4.0, occlusions=(("target", 0, 1.5, 2.0),))
    )
    while not sim2.tracking or sim2.world.t_track < 1.6:
        rec = sim2.tick()
        if not rec.target_ok:
            lost_v.append(sim2.controller.status.v_target.copy())
    assert lost_v and np.array_equal(lost_v[-1], np.zeros(4))
    assert track[-1].error_px < 0.5  # recovered: 0.24 px measured at the end


def test_cli_accepts_the_mode(tmp_path):
    out = tmp_path / "run.json"
    p = subprocess.run(
        [
            sys.executable,
            str(ROOT / "app.py"),
            "--headless",
            "--mode",
            "dynamic-broyden",
            "--vision",
            "geometric",
            "--duration",
            "2",
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    assert "dynamic-broyden" in p.stdout
    d = json.loads(out.read_text())
    assert d["mode"] == "dynamic-broyden" and d["vstif_error_px"] is None and d["steps"] == 60
