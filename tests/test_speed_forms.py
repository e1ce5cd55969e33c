"""The controller's vectorised per-tick forms against the forms they replaced (or an
independent computation): the results agree to rounding."""

from __future__ import annotations

import copy

import numpy as np

from avs_viz.controller.landmarks import _first_max
from avs_viz.controller.predictor import DriveModel, fir_mean_delay, fir_remaining
from avs_viz.controller.target_motion import IMMTargetFilter


def _imm_update_einsum(f: IMMTargetFilter, dx: np.ndarray) -> np.ndarray:
    """The IMM update as it was written before (einsum over models and coordinates)."""
    T = f.dt
    s = f._s + dx
    restart = np.full(f.m, f.n == 1)
    if f.n >= 3:
        x_own = np.einsum("jkl,jml->jmk", f.F, f._xj)[..., 0]
        FPF = np.einsum("jk,jmkl,jl->jm", f.F[:, 0], f._Pj, f.F[:, 0])
        S_own = FPF + f.Q[:, None, 0, 0] + f.R[None]
        y_own = s[None] - x_own
        surprise = (y_own**2 / S_own).min(0) > f.gate**2
        sign = np.sign(y_own[0])
        v_step = np.abs(s - f._s) / T
        reversal = v_step <= f.REVERSAL_RATIO * f._v_peak + np.sqrt(2 * f.R) / T
        restart = surprise & ((f._surprise == sign) | reversal)
        held = surprise & ~restart
        if held.any():
            s = np.where(held, (f.mu * x_own).sum(0), s)
        f._surprise = np.where(held, sign, 0.0)
    c = f.Pi.T @ f.mu
    w = f.Pi[:, :, None] * f.mu[:, None, :] / c[None, :, :]
    x0 = np.einsum("ijm,imk->jmk", w, f._xj)
    d = f._xj[:, None] - x0[None]
    P0 = np.einsum("ijm,ijmkl->jmkl", w, f._Pj[:, None] + d[..., :, None] * d[..., None, :])
    F = f.F[:, None]
    x = np.einsum("jkl,jml->jmk", f.F, x0)
    P = F @ P0 @ np.swapaxes(F, -1, -2) + f.Q[:, None]
    y = s[None] - x[..., 0]
    HPH = P[..., 0, 0]
    if f.n >= 3:
        y_c = (f.mu * y).sum(0)
        hph_c = (f.mu * (HPH + (y - y_c) ** 2)).sum(0)
        e2 = np.minimum(y_c * y_c, 4.0 * (hph_c + f.R))
        R_new = np.maximum(f.R_min, (1 - f.beta) * f.R + f.beta * (e2 - hph_c))
        f.R = np.where(restart, f.R, R_new)
    S = HPH + f.R[None]
    K = P[..., :, 0] / S[..., None]
    x = x + K * y[..., None]
    P = P - K[..., :, None] * P[..., None, 0, :]
    if f.n >= 2:
        lik = np.exp(-0.5 * y * y / S) / np.sqrt(2 * np.pi * S)
        mu = lik * c + 1e-300
        f.mu = mu / mu.sum(0)
    if restart.any():
        R = f.R[restart]
        x[:, restart] = np.column_stack([s, (s - f._s) / T, np.zeros(f.m)])[restart]
        Pr = np.zeros((int(restart.sum()), 3, 3))
        Pr[:, 0, 0], Pr[:, 0, 1], Pr[:, 1, 0], Pr[:, 1, 1] = R, R / T, R / T, 2 * R / T**2
        P[:, restart] = Pr
        f.mu[:, restart] = np.array([[0.99], [0.01]])
    f._xj, f._Pj, f._s = x, P, s
    f._x = (f.mu[..., None] * x).sum(0)
    f._v_peak = np.maximum(np.abs(f._x[:, 1]), f.PEAK_DECAY * f._v_peak)
    f.n += 1
    return f.velocity


def test_imm_update_matches_the_einsum_form():
    """Cruise, reversals (restarts), an outlier (held) and noise: the same states to rounding."""
    rng = np.random.default_rng(3)
    T = 1 / 30
    new = IMMTargetFilter(4, T, 0.3, 300.0, 2000.0, gate=4.0)
    old = copy.deepcopy(new)
    v = np.array([60.0, -20.0, 55.0, -20.0])
    for k in range(300):
        if k % 70 == 35:
            v = -v  # an instant reversal
        dx = v * T + rng.normal(0, 0.3, 4)
        if k == 120:
            dx[1] += 40.0  # an outlier on one coordinate
        a, b = new.update(dx), _imm_update_einsum(old, dx)
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(new._Pj, old._Pj, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(new.mu, old.mu, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(new.R, old.R, rtol=1e-9)


def test_drive_ahead_reads_the_response_it_was_fitted_to():
    """``ahead`` (R_l and H kept with each fit) against fir_remaining and fir_mean_delay of ``b``."""
    rng = np.random.default_rng(1)
    d = DriveModel(7, 1 / 30, 4, 1, 0.99, 1.0)
    for k in range(40):
        d.observe(rng.normal(size=7) * 0.01 * k, k / 30)
        d.commanded(rng.normal(size=7))
        dtheta, H = d.ahead()
        np.testing.assert_allclose(dtheta, d.dt * (d._U @ fir_remaining(d.b)), rtol=1e-12, atol=1e-15)
        assert H == max(fir_mean_delay(d.b, d.dt), 0.0)


def test_first_max_with_and_without_a_mask():
    rng = np.random.default_rng(2)
    for _ in range(50):
        v = rng.normal(size=9)
        mask = rng.random(9) < 0.7
        mask[0] = True
        expected = max((x, -i) for i, x in enumerate(v) if mask[i])
        assert _first_max(v, mask, int(mask.sum())) == -expected[1]
        assert _first_max(v, np.ones(9, bool), 9) == int(np.argmax(v))
