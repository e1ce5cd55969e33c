"""Pooled, robust calibration (``StereoRectifier.from_views``) against the verged rig of ``_rig.py``.

Ground truth is the rig's own projection: the true row error of a rectification is the row
disagreement of fresh noise-free correspondences (not used in the fit) through its homographies.
The rig moves rigidly between views (``move_rig``), so every view shares one fundamental matrix.
"""

import warnings

import numpy as np
import pytest
from _rig import HEIGHT, WIDTH, move_rig, observe, random_motion, scene, verged_rig

from avs_viz.controller.stereo import StereoRectifier, fundamental_affine, sampson_distance
from avs_viz.errors import RectificationError

SIZE = (WIDTH, HEIGHT)


def noisy_views(rng, marks, k, noise_px):
    """``k`` views of the stationary ``marks`` (M, 3): the start pose, then random rigid moves."""
    rig = verged_rig(2.5)
    views = []
    for i in range(k):
        pose = rig if i == 0 else move_rig(rig, *random_motion(rng))
        pl, pr = observe(pose, marks)
        views.append((pl + rng.normal(0.0, noise_px, pl.shape), pr + rng.normal(0.0, noise_px, pr.shape)))
    return views


def true_row_error(rect, rng):
    """Max ``|y'_l - y'_r|`` [px] of 200 fresh noise-free correspondences of the start pose."""
    pl, pr = observe(verged_rig(2.5), scene(rng, 200))
    return float(rect.row_residual(pl, pr).max())


def calibrate(views, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a noisy mark just outside the image
        return StereoRectifier.from_views(views, SIZE, **kw)


def test_noise_free_views_give_the_exact_epipolar_geometry():
    rng = np.random.default_rng(0)
    rect = calibrate(noisy_views(rng, scene(rng, 10), 5, 0.0))
    assert rect.inliers.all() and len(rect.inliers) == 50
    assert true_row_error(rect, rng) < 1e-6


def test_one_view_is_from_correspondences():
    rng = np.random.default_rng(1)
    pl, pr = observe(verged_rig(2.5), scene(rng, 12))
    a = StereoRectifier.from_views([(pl, pr)], SIZE, method="8point")
    b = StereoRectifier.from_correspondences(pl, pr, SIZE, method="8point")
    np.testing.assert_allclose(a.H_left, b.H_left, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.H_right, b.H_right, rtol=1e-12, atol=1e-12)


def test_the_error_shrinks_with_more_views():
    """1 px noise, 12 marks, seeds 0-9: the median true row error falls as views are pooled."""
    medians = {}
    for k in (4, 16, 64):
        errs = []
        for seed in range(10):
            rng = np.random.default_rng(seed)
            try:
                errs.append(true_row_error(calibrate(noisy_views(rng, scene(rng, 12), k, 1.0)), rng))
            except RectificationError:
                pass
        medians[k] = np.median(errs)
    assert medians[64] < medians[16] < medians[4]
    assert medians[64] < 1.0


def test_pooled_views_are_accepted_where_one_view_is_refused():
    """2 px noise, 12 marks, seeds 0-9 (all ten, none chosen): one view is refused for most
    draws (as the controller calibrates today, ``max_residual_px=3``); 64 pooled views for at
    most one, and the accepted ones are within a few pixels of the true rows."""
    one_ok, pooled_errs = 0, []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        views = noisy_views(rng, scene(rng, 12), 64, 2.0)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                StereoRectifier.from_correspondences(*views[0], SIZE, max_residual_px=3.0)
            one_ok += 1
        except RectificationError:
            pass
        try:
            pooled_errs.append(true_row_error(calibrate(views), rng))
        except RectificationError:
            pass
    assert one_ok <= 2
    assert len(pooled_errs) >= 9
    assert max(pooled_errs) < 6.0


def test_a_mismatched_mark_is_rejected():
    """Mark 0's right image is mark 1's in every view: a consistent wrong match. The robust
    fit drops it; a plain least-squares fit over the same pool is pulled off the true rows."""
    rng = np.random.default_rng(3)
    marks = scene(rng, 12)
    views = noisy_views(rng, marks, 16, 0.3)
    bad = [(pl, np.vstack([pr[1:2], pr[1:]])) for pl, pr in views]
    rect = calibrate(bad)
    kept = rect.inliers.reshape(16, 12)
    assert not kept[:, 0].any()
    assert kept[:, 1:].mean() > 0.95
    robust = true_row_error(rect, np.random.default_rng(4))
    plain = true_row_error(calibrate(bad, method="8point", max_distance_px=100.0), np.random.default_rng(4))
    assert robust < 1.0 < plain


def test_affine_fundamental_matrix_is_exact_for_a_parallel_rig_and_biased_for_a_verged_one():
    """A parallel rig's ``F`` is affine (``[e_1]_x``): the affine fit is exact; a 2.5 deg verged
    rig has perspective the affine model leaves out (its epipoles are not at infinity)."""
    rng = np.random.default_rng(6)
    p = scene(rng, 30)
    pl, pr = observe(verged_rig(0.0), p)
    F = fundamental_affine(pl, pr)
    assert np.abs(F[:2, :2]).max() == 0.0
    assert sampson_distance(F, pl, pr).max() < 1e-9
    pl, pr = observe(verged_rig(2.5), p)
    assert sampson_distance(fundamental_affine(pl, pr), pl, pr).max() > 0.1


def test_the_affine_fallback_replaces_a_projective_fit_that_would_tear_the_image():
    """2 px noise, 16 views, seed 0 (one of the draws whose projective F puts the epipole
    inside the image; seeds 2 and 6 do too): without the fallback it is refused; with it
    the affine F (epipoles at infinity) is accepted, a few pixels off the true rows."""
    rng = np.random.default_rng(0)
    views = noisy_views(rng, scene(rng, 12), 16, 2.0)
    with pytest.raises(RectificationError, match="epipole lies inside the image"):
        calibrate(views, affine_fallback=False)
    rect = calibrate(views)
    assert np.abs(rect.F[:2, :2]).max() == 0.0
    assert true_row_error(rect, np.random.default_rng(7)) < 4.0


@pytest.mark.parametrize(
    "views, match",
    [
        ([], "at least one view"),
        ([(np.zeros((8, 2)),)], "must be a pair"),
        ([(np.zeros((8, 2)), np.zeros((7, 2)))], "differ in shape"),
        ([(np.zeros((8, 3)), np.zeros((8, 3)))], "shape"),
        ([(np.full((8, 2), np.nan), np.zeros((8, 2)))], "non-finite"),
        ([(np.zeros((4, 2)), np.zeros((4, 2)))] * 1, ">= 8 correspondences"),
    ],
)
def test_bad_views_are_refused(views, match):
    with pytest.raises(RectificationError, match=match):
        StereoRectifier.from_views(views, SIZE)


def test_unknown_method_is_refused():
    rng = np.random.default_rng(5)
    with pytest.raises(RectificationError, match="unknown method"):
        StereoRectifier.from_views(noisy_views(rng, scene(rng, 10), 2, 0.0), SIZE, method="magic")


# ---------------------------------------------------------------------------- in the run
# The run's pooled calibration (avs_viz.sim.Simulation gathers the marks at the start pose and
# at every exploration pose; AVSController.calibrate_views pools them), against the true F of
# the simulated rig, written here from the two cameras' projection matrices.


def true_fundamental(K, T_wc_left, T_wc_right):
    """``F`` (unit norm) of two pinhole cameras ``K [R | t]`` (camera-to-world poses, OpenCV
    axes): :math:`F = [e_r]_\\times P_r P_l^+` with :math:`e_r = P_r C_l` (Hartley & Zisserman 9.2)."""

    def P(T):
        R = T[:3, :3].T
        return K @ np.hstack([R, (-R @ T[:3, 3])[:, None]])

    P_l, P_r = P(T_wc_left), P(T_wc_right)
    e = P_r @ np.append(T_wc_left[:3, 3], 1.0)
    e_x = np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])
    F = e_x @ P_r @ np.linalg.pinv(P_l)
    return F / np.linalg.norm(F)


def explored(noise_px, seed):
    """A geometric-vision run of the default scene, ticked until exploration has ended."""
    from avs_viz.config import RunConfig
    from avs_viz.sim import Simulation

    sim = Simulation(RunConfig(duration=3.0, seed=seed).with_(vision="geometric", noise_px=noise_px))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim.explore()
    return sim


def true_marks(world):
    """Noise-free projections of the marks in view at the arm's current pose, (K, 2) each."""
    p = world.project()
    ok = np.concatenate([p.landmarks_visible, p.calibration_visible])
    left = np.vstack([p.landmarks_left, p.calibration_left])[ok]
    return left, np.vstack([p.landmarks_right, p.calibration_right])[ok]


def test_the_run_pools_the_exploration_poses_into_the_rigs_true_fundamental_matrix():
    """Noise-free marks, seed 0 (any: the geometry is exact): the run's F is the rig's to
    rounding, and it came from the start pose plus one view per exploration tick."""
    sim = explored(0.0, 0)
    w = sim.world.truth
    F_true = true_fundamental(w.camera.K, *w.camera_poses())
    w.step(np.full(w.n_joints, 0.3))  # the rig is rigid: another pose, the same F
    np.testing.assert_allclose(true_fundamental(w.camera.K, *w.camera_poses()), F_true, atol=1e-12)
    F = sim.controller.rectifier.F
    np.testing.assert_allclose(F * np.sign((F * F_true).sum()), F_true, atol=1e-10)
    assert len(sim.calibration_views) == sim.exploration_ticks + 1
    assert sim.summary(1.0).calibration_views == len(sim.calibration_views)


def test_at_2px_the_pooled_epipolar_geometry_is_the_true_one_within_the_noise():
    """2 px noise, seeds 0-4 (all five, none chosen): the marks' true correspondences lie
    within 2 px (max) and 0.5 px (median) of the run's epipolar geometry, and within 3.5 px of
    one row through its rectification."""
    for seed in range(5):
        sim = explored(2.0, seed)
        rect = sim.controller.rectifier
        left, right = true_marks(sim.world.truth)
        d = sampson_distance(rect.F, left, right)
        assert np.median(d) < 0.5 and d.max() < 2.0, seed
        assert rect.row_residual(left, right).max() < 3.5, seed
