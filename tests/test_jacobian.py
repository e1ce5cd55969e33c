"""Online Jacobian estimators against known linear maps."""

import numpy as np
import pytest

from avs_viz.config import ControllerConfig
from avs_viz.controller.jacobian import (
    BroydenJacobian,
    RLSJacobian,
    exploration_moves,
    jacobian_from_exploration,
    make_estimator,
)
from avs_viz.errors import ConfigError


def _true_J(rng, m=4, n=7):
    return rng.normal(0, 300, (m, n))


def test_rls_update_matches_the_recursive_least_squares_formula():
    """After one update the secant residual shrinks by exactly rho / (rho + dtheta^T P dtheta)."""
    rng = np.random.default_rng(0)
    J0 = rng.normal(size=(4, 7))
    est = RLSJacobian(J0, rho=0.9, p0=2.0, trace_max=1e9)
    P = est.P.copy()
    dth = rng.normal(0, 0.01, 7)
    dx = rng.normal(0, 3, 4)
    s = 0.9 + dth @ P @ dth
    assert est.update(dth, dx)
    np.testing.assert_allclose(est.J @ dth - dx, (J0 @ dth - dx) * 0.9 / s, rtol=1e-10, atol=1e-12)
    P_expected = (P - np.outer(P @ dth, P @ dth) / s) / 0.9
    np.testing.assert_allclose(est.P, P_expected, rtol=1e-10, atol=1e-14)


def test_rls_secant_condition_holds_for_a_large_covariance():
    rng = np.random.default_rng(1)
    est = RLSJacobian(np.zeros((4, 7)), rho=1.0, p0=1e8, trace_max=1e12)
    dth = rng.normal(0, 0.01, 7)
    dx = rng.normal(0, 3, 4)
    est.update(dth, dx)
    np.testing.assert_allclose(est.J @ dth, dx, rtol=1e-4)


@pytest.mark.parametrize("kind", ["rls", "broyden"])
def test_estimators_converge_to_a_true_linear_jacobian(kind):
    rng = np.random.default_rng(2)
    J_true = _true_J(rng)
    est = make_estimator(ControllerConfig(estimator=kind, rho=0.95), J_true + rng.normal(0, 100, J_true.shape))
    err0 = np.linalg.norm(est.J - J_true)
    for _ in range(400):
        dth = rng.normal(0, 0.01, 7)
        est.update(dth, J_true @ dth)
    assert np.linalg.norm(est.J - J_true) / np.linalg.norm(J_true) < 1e-3
    assert np.linalg.norm(est.J - J_true) < 1e-3 * err0


def test_broyden_with_unit_step_satisfies_the_secant_condition_exactly():
    rng = np.random.default_rng(3)
    est = BroydenJacobian(rng.normal(size=(4, 6)), alpha=1.0)
    dth, dx = rng.normal(0, 0.01, 6), rng.normal(0, 2, 4)
    est.update(dth, dx)
    np.testing.assert_allclose(est.J @ dth, dx, rtol=1e-12)


def test_guards_skip_non_finite_tiny_and_frozen_updates():
    rng = np.random.default_rng(4)
    est = RLSJacobian(rng.normal(size=(4, 7)))
    J, P = est.J.copy(), est.P.copy()
    assert not est.update(np.full(7, np.nan), np.ones(4))
    assert not est.update(np.ones(7) * 0.01, np.array([np.inf, 0, 0, 0]))
    assert not est.update(np.full(7, 1e-9), np.ones(4))
    est.frozen = True
    assert not est.update(np.ones(7) * 0.01, np.ones(4))
    np.testing.assert_array_equal(est.J, J)
    np.testing.assert_array_equal(est.P, P)
    assert est.n_skipped == 4 and est.n_updates == 0
    with pytest.raises(ValueError):
        est.update(np.ones(6), np.ones(4))


def test_covariance_stays_bounded_under_excitation_in_one_direction():
    """Forgetting winds P up in unexcited directions; trace(P) must stay at its bound."""
    rng = np.random.default_rng(5)
    est = RLSJacobian(rng.normal(size=(4, 7)), rho=0.9, p0=1.0, trace_max=50.0)
    d = np.zeros(7)
    d[0] = 0.01
    for _ in range(2000):
        est.update(d, rng.normal(size=4))
        assert np.trace(est.P) <= 50.0 * (1 + 1e-9)
        assert np.isfinite(est.P).all()
    assert np.linalg.eigvalsh(est.P).min() > 0


def test_exploration_recovers_the_jacobian_exactly():
    rng = np.random.default_rng(6)
    J_true = _true_J(rng)
    moves = exploration_moves(7, 0.01)
    np.testing.assert_allclose(moves.sum(axis=0), 0.0)  # returns to the start
    dxs = moves @ J_true.T
    np.testing.assert_allclose(jacobian_from_exploration(moves, dxs), J_true, rtol=1e-10)
    with pytest.raises(ValueError):
        jacobian_from_exploration(moves[:4], dxs[:4])  # does not span R^7


def test_bad_settings_are_rejected():
    with pytest.raises(ConfigError):
        RLSJacobian(np.zeros((4, 7)), rho=1.5)
    with pytest.raises(ConfigError):
        BroydenJacobian(np.zeros((4, 7)), alpha=0.0)
    with pytest.raises(ConfigError):
        make_estimator(ControllerConfig(estimator="kalman"), np.zeros((4, 7)))
    with pytest.raises(ConfigError):
        RLSJacobian(np.full((4, 7), np.nan))


def test_one_place_for_the_defaults_and_one_factory():
    """The estimators' defaults are the configuration's, and the factory passes every
    setting of the configuration on."""
    c = ControllerConfig()
    est = RLSJacobian(np.zeros((4, 7)))
    assert (est.rho, est.p0, est.trace_max) == (c.rho, c.p0, c.trace_max)
    np.testing.assert_array_equal(est.P, c.p0 * np.eye(7))
    assert BroydenJacobian(np.zeros((4, 7))).alpha == c.broyden_alpha
    c2 = ControllerConfig(rho=0.9, p0=3.0, trace_max=77.0, broyden_alpha=0.6)
    rls = make_estimator(c2, np.ones((4, 7)))
    assert isinstance(rls, RLSJacobian) and (rls.rho, rls.p0, rls.trace_max) == (0.9, 3.0, 77.0)
    broyden = make_estimator(ControllerConfig(estimator="broyden", broyden_alpha=0.6), np.ones((4, 7)))
    assert isinstance(broyden, BroydenJacobian) and broyden.alpha == 0.6
    np.testing.assert_array_equal(rls.J, np.ones((4, 7)))


def test_rls_update_against_batch_weighted_least_squares():
    """RLS with forgetting is the recursive form of a batch problem: after k updates from
    ``J0`` with ``P0 = p0 I``, ``J`` minimises
    ``sum_i rho^(k-i) |dx_i - J dtheta_i|^2 + rho^k / p0 |J - J0|_F^2``, whose normal
    equations are solved here directly (trace bound out of reach)."""
    rng = np.random.default_rng(7)
    m, n, k, rho, p0 = 4, 7, 25, 0.93, 5.0
    J0 = rng.normal(size=(m, n))
    est = RLSJacobian(J0, rho=rho, p0=p0, trace_max=1e12)
    dths, dxs = rng.normal(0, 0.05, (k, n)), rng.normal(0, 2.0, (k, m))
    for dth, dx in zip(dths, dxs):
        assert est.update(dth, dx)
    w = rho ** np.arange(k - 1, -1, -1.0)  # (k,) weight of each pair
    A = (dths * w[:, None]).T @ dths + rho**k / p0 * np.eye(n)  # (n, n)
    B = (dxs * w[:, None]).T @ dths + rho**k / p0 * J0  # (m, n)
    J_batch = np.linalg.solve(A, B.T).T
    np.testing.assert_allclose(est.J, J_batch, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(est.P, np.linalg.inv(A), rtol=1e-8, atol=1e-12)


def test_the_explorations_standard_error_is_the_spread_of_its_estimate():
    """Noisy exploration (seeded): the relative standard error the fit reports is, over 400
    trials, the RMS of its actual relative error (within 10%), and it falls as 1/sqrt(k) with
    the number of poses."""
    rng = np.random.default_rng(11)
    J_true = _true_J(rng)
    for k in (30, 120):
        errs, ses = [], []
        for _ in range(400):
            th = rng.normal(0.0, 0.02, (k, 7))
            xs = th @ J_true.T + rng.normal(0.0, 2.0, (k, 4))
            J, se = jacobian_from_exploration(th, xs, with_error=True)
            errs.append(np.linalg.norm(J - J_true) / np.linalg.norm(J_true))
            ses.append(se)
        rms = float(np.sqrt(np.mean(np.square(errs))))
        assert np.median(ses) == pytest.approx(rms, rel=0.1), k
    th = exploration_moves(7, 0.01)
    assert jacobian_from_exploration(th, th @ J_true.T, with_error=True)[1] < 1e-10
    assert jacobian_from_exploration(np.eye(7) * 0.01, np.zeros((7, 4)), with_error=True)[1] == np.inf


def test_held_exploration_moves_are_the_moves_with_still_ticks_between():
    moves, held = exploration_moves(3, 0.04), exploration_moves(3, 0.04, hold=2)
    assert held.shape == (18, 3)
    np.testing.assert_array_equal(held[::3], moves)  # each move, then two ticks without one
    assert not held[1::3].any() and not held[2::3].any()
