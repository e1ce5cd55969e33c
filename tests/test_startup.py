"""A run starts under pixel noise: its calibration pools the exploration poses
(``docs/calibration.md``), and when even that fails the run tracks as conventional AVS and
retries, instead of refusing to start.

Seeds: the runs are seeded; which seeds a one-view calibration refuses is found in the test
(from the same noise draws the start pose's view has always had), not chosen.
"""

import warnings

import numpy as np
import pytest

from avs_viz.config import RunConfig
from avs_viz.controller.stereo import StereoRectifier
from avs_viz.errors import AVSError, RectificationError
from avs_viz.sim import Simulation


def _geo(duration=2.0, **kw) -> RunConfig:
    return RunConfig(duration=duration).with_(vision="geometric", **kw)


def _one_view_refuses(sim: Simulation) -> bool:
    """Would the start pose's marks alone (the calibration before the pooling) be refused?"""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            StereoRectifier.from_correspondences(*sim.calibration_views[0], (640, 480), max_residual_px=3.0)
    except RectificationError:
        return True
    return False


def test_seeds_a_single_view_refused_at_2px_now_start_and_track_in_extended_mode():
    """2 px, seeds 0-7: those whose start pose alone is refused (most of them) start, calibrate
    from the start pose and every exploration pose when exploration ends (the exploration goes
    on past its 32 ticks at this noise until the initial Jacobian is known), and track 2 s in
    extended mode: no tick waits for a calibration, the VSTIF is used (noise makes some ticks'
    VSTIF implausible, also with an exact calibration), and none of them loses the target
    (with a 32-tick exploration one of six did, ``docs/calibration.md``)."""
    refused, lost = 0, 0
    for seed in range(8):
        sim = Simulation(_geo(seed=seed, noise_px=2.0))
        if not _one_view_refuses(sim):
            continue
        refused += 1
        res = sim.run()
        track = [r for r in sim.records if r.phase == "track"]
        assert sim.controller.rectifier is not None and res.uncalibrated_ticks == 0, seed
        assert res.calibration_views == res.exploration_ticks + 1 > 33 and res.calibration_residual_px > 0
        assert sim.controller.config.mode == "extended" and res.steps == len(track) == 60, seed
        assert all(np.isfinite(r.u).all() for r in track), seed
        assert sum(r.x_prime is not None for r in track) >= 0.2 * len(track), seed
        lost += res.lost
    assert refused >= 4  # measured: 6 of the 8
    assert lost == 0


def test_views_have_their_own_noise_stream_so_exploration_sees_what_it_always_saw():
    """1 px: gathering the exploration's views changes no measurement the controller gets
    (their noise is drawn from a stream of their own), so exploration and J0 are the same."""
    a = Simulation(_geo(seed=3, noise_px=1.0))
    b = Simulation(_geo(seed=3, noise_px=1.0))
    b._calibration_tick = lambda explored, dropped: None  # never gathers nor calibrates
    b.controller.set_params(mode="conventional")  # so that it may track uncalibrated
    while not a.tracking:
        ra, rb = a.tick(), b.tick()
        np.testing.assert_array_equal(ra.x_meas, rb.x_meas)
    assert b.tracking
    np.testing.assert_array_equal(a.controller.J, b.controller.J)
    np.testing.assert_array_equal(a.calibration_views[0][0], b.calibration_views[0][0])


def test_a_failed_calibration_runs_conventional_avs_with_a_notice_and_retries(monkeypatch):
    """The pooled calibration refused twice (a stand-in that raises): the run starts anyway,
    tracks as conventional AVS with a notice, gathers a view per tick, retries every
    ``CALIBRATION_RETRY_TICKS`` ticks, and turns extended when the third attempt succeeds."""
    sim = Simulation(_geo(seed=0, noise_px=0.3, duration=3.0))
    ctrl = sim.controller
    real, calls = ctrl.calibrate_views, []

    def flaky(views, **kw):
        calls.append(len(views))
        if len(calls) < 3:
            raise RectificationError("the epipole lies inside the image")
        return real(views, **kw)

    monkeypatch.setattr(ctrl, "calibrate_views", flaky)
    res = sim.run()
    n = Simulation.CALIBRATION_RETRY_TICKS
    e = res.exploration_ticks
    assert calls == [e + 1, e + 1 + n, e + 1 + 2 * n]  # one more view per waiting tick
    track = [r for r in sim.records if r.phase == "track"]
    waiting, extended = track[: 2 * n], track[2 * n + 1 :]
    assert all("not calibrated (the epipole lies inside the image)" in r.notice for r in waiting[:-1])
    assert waiting[-1].notice.startswith(f"calibrated from {e + 1 + 2 * n} views: extended AVS from the next tick")
    assert all(r.x_prime is None for r in waiting)  # conventional: no VSTIF
    assert all("not calibrated" not in r.notice for r in extended)
    assert sum(r.x_prime is not None for r in extended) >= 0.9 * len(extended)
    assert ctrl.config.mode == "extended" and ctrl.rectifier is not None
    assert res.mode == "extended" and res.uncalibrated_ticks == 2 * n and not res.lost
    assert res.calibration_views == e + 1 + 2 * n
    out = res.to_json()
    assert out["calibration_residual_px"] is not None and out["uncalibrated_ticks"] == 2 * n


def test_an_uncalibrated_wait_is_ended_by_the_user_choosing_a_mode(monkeypatch):
    sim = Simulation(_geo(seed=0, noise_px=0.3))

    def refuse(views, **kw):
        raise RectificationError("only 7 inliers")

    monkeypatch.setattr(sim.controller, "calibrate_views", refuse)
    sim.explore()
    assert sim.controller.config.mode == "conventional" and "not calibrated" in sim.tick().notice
    with pytest.raises(AVSError, match="needs the rectification.*only 7 inliers"):
        sim.apply(mode="extended")  # still not calibrated: refused, nothing changed
    assert sim.controller.config.mode == "conventional" and sim.run_config.controller.mode == "extended"
    sim.apply(mode="conventional")
    assert "not calibrated" not in sim.tick().notice
    n = len(sim.calibration_views)
    sim.tick()
    assert len(sim.calibration_views) == n  # no longer gathering


def test_modes_without_landmarks_or_vstif_do_not_calibrate_until_switched_to_extended():
    sim = Simulation(_geo(seed=2, noise_px=1.0, mode="conventional"))
    sim.explore()
    sim.tick()
    assert sim.controller.rectifier is None
    assert sim.summary(1.0).to_json()["calibration_residual_px"] is None  # null: none in use
    n = len(sim.calibration_views)
    assert n == sim.exploration_ticks + 1  # the exploration's views are kept for a switch
    sim.apply(mode="extended")  # calibrates from them first
    assert sim.controller.rectifier is not None and sim.controller.config.mode == "extended"
    assert sim.summary(1.0).calibration_views == n
    sim.tick()
    assert sim.tick().x_prime is not None  # a VSTIF from the first extended tick with a previous one


def test_render_vision_finds_the_marks_at_the_current_pose():
    """Render vision, no pixel noise: after the exploration's moves, the calibration views
    are where the marks truly project at the pose of each view (the template trackers follow
    them), within the tracker's error, and not at the start pose's pixels."""
    sim = Simulation(RunConfig(duration=2.0, seed=1), camera_thread=False)
    w = sim.world.truth
    while not sim.tracking:
        p = w.project()  # the pose of this tick's view (the arm moves after it)
        ok = np.concatenate([p.landmarks_visible, p.calibration_visible])
        truth = np.vstack([p.landmarks_left, p.calibration_left])[ok]
        sim.tick()
        left, _ = sim.calibration_views[-1]
        assert len(left) == len(truth)
        assert np.abs(left - truth).max() < 1.0
    start = sim.calibration_views[0][0]
    moved = max(np.abs(v[0] - start).max() for v in sim.calibration_views if len(v[0]) == len(start))
    assert moved > 3.0  # the views did move with the arm


def test_a_full_view_list_keeps_the_exploration_views_also_with_lost_frames(monkeypatch):
    """Waiting for a calibration past ``CALIBRATION_MAX_VIEWS`` views drops the oldest view
    after the exploration's, never one of them, also when lost image pairs during exploration
    gave fewer views than exploration ticks (seeded: seed 3 loses pairs while exploring)."""
    monkeypatch.setattr(Simulation, "CALIBRATION_MAX_VIEWS", 60)
    sim = Simulation(_geo(seed=3, noise_px=0.3, duration=4.0, frame_drop=0.2))
    monkeypatch.setattr(
        sim.controller, "calibrate_views", lambda views, **kw: (_ for _ in ()).throw(RectificationError("refused"))
    )
    gathered, real = [sim.calibration_views[0]], sim.world.vision.calibration_points
    monkeypatch.setattr(sim.world.vision, "calibration_points", lambda *a: gathered.append(real(*a)) or gathered[-1])
    n_explore = None
    while len(gathered) < 150:
        sim.tick()
        if sim.controller.phase == "track" and n_explore is None:
            n_explore = len(gathered)  # the start pose's view and the exploration's
    dropped = sum(r.dropped for r in sim.records if r.phase == "explore")
    assert dropped > 0 and n_explore < sim.exploration_ticks + 1  # some exploration ticks gave no view
    want = gathered[:n_explore] + gathered[-(60 - n_explore) :]  # the exploration's, then the newest
    assert len(sim.calibration_views) == 60
    assert all(v is w for v, w in zip(sim.calibration_views, want))


def test_an_exploration_longer_than_half_the_view_list_leaves_room_for_new_views(monkeypatch):
    """An exploration longer than ``CALIBRATION_MAX_VIEWS`` keeps the start pose's view and its
    newest; when it ends, three quarters of a list of them stay for good, and while the run waits for a
    calibration the rest turns over, so every retry sees the newest views (with the whole list
    kept, each new view would be the one dropped)."""
    monkeypatch.setattr(Simulation, "CALIBRATION_MAX_VIEWS", 20)
    sim = Simulation(_geo(seed=0, noise_px=0.3, duration=4.0))
    monkeypatch.setattr(
        sim.controller, "calibrate_views", lambda views, **kw: (_ for _ in ()).throw(RectificationError("refused"))
    )
    gathered, real = [sim.calibration_views[0]], sim.world.vision.calibration_points
    monkeypatch.setattr(sim.world.vision, "calibration_points", lambda *a: gathered.append(real(*a)) or gathered[-1])
    sim.explore()
    assert len(gathered) > 20  # the exploration alone overfilled the list
    at_start = list(sim.calibration_views)
    assert at_start[0] is gathered[0] and at_start[-1] is gathered[-1]  # the start pose's, then the newest
    for _ in range(30):
        sim.tick()
    views = sim.calibration_views
    assert len(views) == 20
    assert all(v is w for v, w in zip(views[:15], at_start[:15]))  # the exploration's, 3/4 of the list
    assert all(v is w for v, w in zip(views[15:], gathered[-5:]))  # then the newest
