"""The controller on the plant of real hardware (docs/hardware.md), closed loop: it learns its
drive from what it sees, and its feed-forward survives finite-acceleration reversals."""

from __future__ import annotations

import numpy as np
import pytest

from avs_viz.config import RunConfig, plant_preset
from avs_viz.sim import Simulation


def _run(duration=8.0, seed=0, **changes):
    sim = Simulation(RunConfig().with_(vision="geometric", duration=duration, seed=seed, **changes))
    return sim, sim.run()


def test_the_drive_identified_in_the_loop_is_the_plants():
    """Paper plant: 50 ms of delay and a 16 ms lag while the controller is told 33 ms; the mean
    delay it identifies from its commands and joint readings is the plant's d + tau (the
    acceleration bound, active on jumps of the command, makes it approximate)."""
    sim, _ = _run(**plant_preset("paper"), speed_mm_s=600.0)
    assert sim.controller.drive.mean_delay_s == pytest.approx(0.050 + 0.016, abs=0.008)
    assert sim.controller.drive.b.sum() == pytest.approx(1.0, abs=0.05)


def test_on_an_ideal_drive_the_identified_pipeline_is_the_told_one():
    """Ideal plant: the joints move exactly as told, so the identified drive is the prior and the
    commands equal those of the told pipeline tick by tick (conventional mode: no filter)."""
    out = []
    for drive_id in (True, False):
        sim = Simulation(
            RunConfig().with_(
                vision="geometric", duration=3.0, mode="conventional", speed_mm_s=600.0, drive_id=drive_id
            )
        )
        sim.run()
        out.append(np.array([r.u for r in sim.records]))
    np.testing.assert_allclose(out[0], out[1], rtol=0, atol=1e-9)


@pytest.mark.parametrize("speed", [300.0, 1200.0])
def test_extended_beats_conventional_on_the_paper_plant(speed):
    """Paper plant, finite-acceleration reversals (5 m/s^2): extended's mean error is well below
    conventional's and its peak no larger (seed 0; Table-1 figures in docs/controller_hardware.md)."""
    _, ext = _run(**plant_preset("paper"), speed_mm_s=speed, mode="extended", duration=10.0)
    _, conv = _run(**plant_preset("paper"), speed_mm_s=speed, mode="conventional", duration=10.0)
    assert not ext.lost and not conv.lost
    assert ext.mean_error_px < 0.6 * conv.mean_error_px
    assert ext.max_error_px <= conv.max_error_px


def test_the_previous_controller_is_a_setting_away():
    """drive_id=False with ff_model='cv' is the told pipeline and the constant-velocity filter:
    on the paper plant at 1200 mm/s its mean error is the larger one the issue measured."""
    _, old = _run(**plant_preset("paper"), speed_mm_s=1200.0, drive_id=False, ff_model="cv", duration=10.0)
    _, new = _run(**plant_preset("paper"), speed_mm_s=1200.0, duration=10.0)
    assert new.mean_error_px < 0.6 * old.mean_error_px


def test_a_long_told_latency_gets_a_drive_model_long_enough():
    """--latency up to 30 ticks is accepted as before the drive model; a live change past the
    model's length builds a longer one from the told pipeline."""
    sim = Simulation(RunConfig(duration=2.0).with_(vision="geometric", latency_ticks=20))
    assert sim.controller.drive.M == 21
    for _ in range(50):
        sim.tick()
    sim.apply(latency_ticks=25)
    assert sim.controller.drive.M == 26 and sim.controller.drive.b0.argmax() == 25
    sim.apply(latency_ticks=1)  # back within the model: its prior moves, its length stays
    assert sim.controller.drive.M == 26 and sim.controller.drive.b0.argmax() == 1
    for _ in range(10):
        sim.tick()
