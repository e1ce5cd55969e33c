"""The drive identification (controller.predictor) and the target-motion filters that feed
forward acceleration (controller.target_motion), against ground truth computed here."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from avs_viz.config import ControllerConfig
from avs_viz.controller.control import servo_command
from avs_viz.controller.predictor import DriveModel, fir_mean_delay, fir_remaining
from avs_viz.controller.target_motion import AdaptiveTargetFilter, IMMTargetFilter
from avs_viz.errors import ConfigError

T = 1.0 / 30.0


def lag_delay_plant(U: np.ndarray, tau: float, d: float, dt: float, sub: int = 2000) -> np.ndarray:
    """Joint readings theta_k of a first-order lag ``tau`` behind a pure delay ``d``, driven by
    the zero-order-held commands ``U`` (K, n), integrated here by exact exponential steps on a
    fine grid (``sub`` steps per tick): (K + 1, n)."""
    K, n = U.shape
    h = dt / sub
    a = math.exp(-h / tau)
    w = np.zeros(n)
    q = np.zeros(n)
    out = [q.copy()]
    for k in range(K):
        for s in range(sub):
            t = k * dt + (s + 0.5) * h  # the command in force: issued at j dt, effective at j dt + d
            j = int(math.floor((t - d) / dt))
            u = U[j] if j >= 0 else np.zeros(n)
            w_new = u + (w - u) * a
            q = q + u * h + (w - u) * tau * (1 - a)  # exact integral of the exponential over h
            w = w_new
        out.append(q.copy())
    return np.array(out)


def test_drive_model_recovers_lag_and_delay():
    """A lag of 16 ms behind 50 ms of delay, commands a seeded random walk: the identified
    mean delay is d + tau and the moments give tau and d back."""
    rng = np.random.default_rng(7)  # any seed: the commands only need to excite the drive
    K, n, tau, d = 240, 3, 0.016, 0.050
    U = np.cumsum(rng.normal(0.0, 0.1, (K, n)), axis=0)
    theta = lag_delay_plant(U, tau, d, T)
    m = DriveModel(n, T, lags=10, told_ticks=1, forget=1.0, prior=1e-6)
    for k in range(K + 1):
        m.observe(theta[k], k * T)
        if k < K:
            m.commanded(U[k])
    assert m.b.sum() == pytest.approx(1.0, abs=1e-3)
    assert m.mean_delay_s == pytest.approx(d + tau, abs=5e-4)
    d_hat, tau_hat = DriveModel.lag_delay(m.b, T)
    assert tau_hat == pytest.approx(tau, abs=4e-3)
    assert d_hat == pytest.approx(d, abs=4e-3)
    # the motion still to come, against the plant run on with zero commands from now
    dtheta_ahead, _ = m.ahead()
    theta_on = lag_delay_plant(np.vstack([U, np.zeros((12, n))]), tau, d, T)
    np.testing.assert_allclose(dtheta_ahead, theta_on[-1] - theta[-1], atol=2e-3 * np.abs(U[-6:]).max())


def test_told_pipeline_is_the_prior_and_exact_on_an_ideal_drive():
    """Before any data the model is the told pipeline (sum of pending commands times T, N T);
    on an ideal drive of 2 ticks it identifies exactly that."""
    rng = np.random.default_rng(1)
    m = DriveModel(4, T, lags=6, told_ticks=2, forget=0.99, prior=0.01)
    u1, u2 = rng.normal(size=4), rng.normal(size=4)
    m.commanded(u1)
    m.commanded(u2)
    ahead, H = m.ahead()
    np.testing.assert_allclose(ahead, T * (u1 + u2))
    assert H == pytest.approx(2 * T)
    m = DriveModel(4, T, lags=6, told_ticks=0, forget=0.99, prior=0.01)  # told wrong: 0 ticks
    U = rng.normal(size=(100, 4))
    theta = np.zeros(4)
    for k in range(100):
        m.observe(theta, k * T)
        m.commanded(U[k])
        theta = theta + (U[k - 2] * T if k >= 2 else 0.0)  # the truth: 2 ticks
    np.testing.assert_allclose(m.b, [0, 0, 1, 0, 0, 0], atol=1e-3)
    assert fir_mean_delay(m.b, T) == pytest.approx(2 * T, abs=1e-4)


def test_fir_remaining_and_gap_fill():
    np.testing.assert_allclose(fir_remaining([0.1, 0.5, 0.4]), [0.9, 0.4, 0.0])
    m = DriveModel(1, T, lags=4, told_ticks=1, forget=1.0, prior=0.01)
    m.observe(np.zeros(1), 0.0)
    m.commanded(np.ones(1))
    m.observe(np.zeros(1), 3 * T)  # two lost image pairs: the drive held the command
    assert m._U[0].tolist() == [1.0, 1.0, 1.0, 0.0]  # the commands in flight of joint 0, newest first
    assert m.n_fits == 0
    with pytest.raises(ConfigError):
        DriveModel(1, T, lags=1, told_ticks=1, forget=1.0, prior=0.01)


def test_ca_filter_steady_gain_is_the_discrete_riccati_solution():
    """With the noise estimate held (beta -> 0 and r above the floor), the constant-acceleration
    filter's gain converges to the one of scipy's discrete algebraic Riccati equation."""
    r, q = 0.5, 2000.0
    f = AdaptiveTargetFilter(1, T, r, q, gate=1e9, beta=1e-12)
    rng = np.random.default_rng(3)
    for _ in range(400):
        f.update(rng.normal(0, r, 1))
    F, Q = f.F, f.Q
    Hm = np.array([[1.0, 0.0, 0.0]])
    P = scipy.linalg.solve_discrete_are(F.T, Hm.T, Q, np.array([[r * r]]))  # the a-priori covariance
    K_are = P @ Hm.T / (Hm @ P @ Hm.T + r * r)
    P_post = f.P[0]
    P_prior = F @ P_post @ F.T + Q
    K = P_prior[:, 0] / (P_prior[0, 0] + f.R[0])
    np.testing.assert_allclose(K, K_are[:, 0], rtol=1e-3)


def test_noise_estimate_adapts_to_the_noise_it_sees():
    """Sage-Husa on the innovations: a target at rest seen with 2 px of noise, started from 0.5 px."""
    rng = np.random.default_rng(11)  # a fixed seed: the estimate is a random variable; 4000 ticks bound it
    for F in (AdaptiveTargetFilter(2, T, 0.5, 2000.0, gate=1e9), IMMTargetFilter(2, T, 0.5, 300.0, 2000.0)):
        pos = np.zeros(2)
        for _ in range(4000):
            z = rng.normal(0.0, 2.0, 2)
            F.update(z - pos)
            pos = z
        assert np.sqrt(F.R) == pytest.approx([2.0, 2.0], rel=0.25)


def test_imm_follows_a_finite_acceleration_reversal_and_restarts_on_an_instant_one():
    """The target's path written here: cruise at 260 px/s, reverse at 1080 px/s^2 (the paper
    preset at 1200 mm/s), cruise back; the IMM's velocity and acceleration follow it, and an
    instant reversal restarts it from the last two measurements."""
    v0, a = 260.0, 1080.0
    t_a = 2 * v0 / a
    ts = np.arange(0, 2.0, T)

    def pos(t):  # cruise, reverse from t = 0.5 s, cruise back
        t1 = t - 0.5
        if t1 < 0:
            return v0 * t
        if t1 < t_a:
            return v0 * 0.5 + v0 * t1 - a * t1 * t1 / 2
        return v0 * 0.5 + v0 * t_a - a * t_a**2 / 2 - v0 * (t1 - t_a)

    f = IMMTargetFilter(1, T, 0.3, 300.0, 2000.0, gate=8.0)
    rng = np.random.default_rng(5)
    prev, errs = 0.0, []
    for t in ts:
        z = pos(t) + rng.normal(0, 0.3)
        f.update(np.array([z - prev]))
        prev = z
        t1 = t - 0.5
        v_true = v0 if t1 < 0 else (v0 - a * t1 if t1 < t_a else -v0)
        errs.append(abs(f.velocity[0] - v_true))
    errs = np.array(errs)
    mid = (ts > 0.5 + 0.2) & (ts < 0.5 + t_a - 0.05)
    assert np.median(errs[mid]) < 0.1 * v0  # through the reversal
    assert np.sqrt(np.mean(errs[ts > 0.5 + t_a + 0.4] ** 2)) < 0.04 * v0  # cruising back (rms: 0.3 px noise)
    f = IMMTargetFilter(1, T, 0.3, 300.0, 2000.0, gate=8.0)
    s = 0.0
    for k in range(30):
        s_new = s + (v0 if k < 20 else -v0) * T
        f.update(np.array([s_new - s]))
        s = s_new
    assert f.velocity[0] == pytest.approx(-v0, rel=1e-6)  # restarted from (s_k - s_k-1) / T
    assert f.mu[0, 0] > 0.5


def test_imm_holds_a_surprise_faster_than_a_reversal_until_a_second_confirms_it():
    """One tick's step of the accumulated path that implies a speed well beyond a reversal of
    the current one (one VSTIF of weak geometry) is held to the prediction: the velocity stays
    the cruise's. An instant reversal (the same speed the other way) restarts at once; a
    target that starts from rest at once is held a tick, then restarted by the second."""
    v0 = 260.0
    f = IMMTargetFilter(1, T, 0.3, 300.0, 2000.0, gate=8.0)
    for k in range(40):
        f.update(np.array([v0 * T + (60.0 if k == 25 else 0.0)]))  # one outlier of 60 px
        if k >= 25:
            assert f.velocity[0] == pytest.approx(v0, abs=0.05 * v0), k
    f = IMMTargetFilter(1, T, 0.3, 300.0, 2000.0, gate=8.0)
    for k in range(30):
        f.update(np.array([(v0 if k < 20 else -v0) * T]))
        if k == 20:
            assert f.velocity[0] == pytest.approx(-v0, rel=1e-6)  # a reversal: restarted at once
    f = IMMTargetFilter(1, T, 0.3, 300.0, 2000.0, gate=8.0)
    for k in range(30):
        f.update(np.array([0.0 if k < 20 else v0 * T]))
        if k == 20:
            assert abs(f.velocity[0]) < 0.5 * v0  # from rest: held
        if k == 21:
            assert f.velocity[0] == pytest.approx(v0, rel=1e-6)  # confirmed: restarted


def test_servo_command_with_the_identified_drive_and_acceleration():
    """x_pred = x_o + J dtheta_ahead + v H + a H^2 / 2 and the feed-forward v + a (H + T/2),
    written out here with numpy's pinv (damping 0: the exact pseudo-inverse)."""
    rng = np.random.default_rng(2)
    J = rng.normal(size=(4, 7)) * 300
    c = ControllerConfig(damping=0.0, null_gain=0.0)
    x_od, x_o = np.full(4, 300.0), 300 + rng.normal(size=4) * 5
    v, a, dth, H = rng.normal(size=4) * 50, rng.normal(size=4) * 500, rng.normal(size=7) * 0.01, 0.07
    u, v_used = servo_command(c, J, x_od, x_o, np.zeros(7), v, [], None, (dth, H), a)
    x_pred = x_o + J @ dth + v * H + a * H * H / 2
    v_ff = v + a * (H + c.dt / 2)
    np.testing.assert_allclose(u, np.linalg.pinv(J) @ (c.gain * (x_od - x_pred) - v_ff), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(v_used, v_ff)
