"""The target's own image motion, filtered for the feed-forward of eq. 29.

The split (eqs. 26-27) gives each tick the target's image motion ``dx'_ro`` in a virtually
static image; its finite difference carries the pixel noise of two measurements. A
constant-velocity Kalman filter per feature coordinate on the accumulated motion gives
the velocity :math:`\\dot x'_{ro}` that the control law feeds forward; a constant-acceleration
one, or the two interacting (IMM), its acceleration too. :class:`RawTargetMotion` is the
published feed-forward, the finite difference unfiltered. :func:`make_target_filter` builds the
one the settings name.
"""

from __future__ import annotations

import numpy as np

from .config import ControllerConfig


class TargetMotionFilter:
    """Constant-velocity Kalman filter per feature coordinate, on the accumulated target motion.

    The measurement is ``s(k) = sum_j dx'_ro(j)`` (eq. 27 summed): the target's path in a
    virtually static image, whose noise does not accumulate as a finite difference's does.
    Per coordinate, state ``(position [px], velocity [px/s])``:

    .. math::

        F = \\begin{bmatrix} 1 & T \\\\ 0 & 1 \\end{bmatrix}, \\quad
        Q = q^2 \\begin{bmatrix} T^4/4 & T^3/2 \\\\ T^3/2 & T^2 \\end{bmatrix}, \\quad
        H = [1 \\; 0], \\quad R = r^2

        x \\leftarrow F x, \\; P \\leftarrow F P F^T + Q; \\quad
        S = H P H^T + R, \\; K = P H^T / S, \\;
        x \\leftarrow x + K (s - H x), \\; P \\leftarrow (I - K H) P

    A normalised innovation :math:`(s - H x)^2 / S` above ``gate^2`` (a reversal; from the
    third update on) restarts the coordinate from its last two measurements,
    :math:`x = (s_k, (s_k - s_{k-1}) / T)` with their covariance, so the velocity estimate
    follows a manoeuvre within a tick or two instead of lagging behind it.

    Args:
        m: number of feature coordinates.
        dt: the control period T [s].
        meas_noise_px: measurement noise r [px].
        accel_px_s2: process noise q, the target's image acceleration [px/s^2].
        gate: normalised innovation that counts as a manoeuvre.
    """

    def __init__(self, m: int, dt: float, meas_noise_px: float, accel_px_s2: float, gate: float):
        self.m, self.dt = m, dt
        self.R = meas_noise_px**2
        self.F = np.array([[1.0, dt], [0.0, 1.0]])
        self.Q = accel_px_s2**2 * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
        #: the covariance of a restart from two measurements: x = (s_k, (s_k - s_k-1) / T)
        self.P_restart = self.R * np.array([[1.0, 1.0 / dt], [1.0 / dt, 2.0 / dt**2]])
        self.gate = gate
        self.reset()

    def reset(self) -> None:
        """Forget the target's motion: no velocity, a wide velocity covariance."""
        self._s = np.zeros(self.m)  # accumulated measurement [px]
        self._x = np.zeros((self.m, 2))  # per coordinate: position [px], velocity [px/s]
        self._P = np.tile(np.diag([self.R, 1e4]), (self.m, 1, 1))  # (m, 2, 2)
        self.n = 0

    @property
    def s_meas(self) -> np.ndarray:
        """Accumulated target motion, (m,) [px] (a copy)."""
        return self._s.copy()

    @property
    def x(self) -> np.ndarray:
        """Per coordinate: position [px] and velocity [px/s], (m, 2) (a copy)."""
        return self._x.copy()

    @property
    def P(self) -> np.ndarray:
        """Per coordinate: the state covariance, (m, 2, 2) (a copy)."""
        return self._P.copy()

    @property
    def velocity(self) -> np.ndarray:
        """The target's image velocity [px/s], (m,); zero until two measurements are in."""
        return self._x[:, 1].copy() if self.n >= 2 else np.zeros(self.m)

    def update(self, dx_target: np.ndarray) -> np.ndarray:
        """Fold in one step's target motion ``dx'_ro`` (m,) [px]; returns the velocity [px/s]."""
        dx = np.asarray(dx_target, dtype=float)
        if dx.shape != (self.m,):
            raise ValueError(f"update expects ({self.m},) target motion, got {dx.shape}")
        F = self.F
        s_prev = self._s
        s = s_prev + dx  # (m,)
        x = self._x @ F.T  # predict, (m, 2)
        P = F @ self._P @ F.T + self.Q  # (m, 2, 2)
        y = s - x[:, 0]  # innovation, (m,)
        S = P[:, 0, 0] + self.R  # its variance, (m,)
        K = P[:, :, 0] / S[:, None]  # gain P H^T / S, (m, 2)
        x = x + K * y[:, None]
        P = P - K[:, :, None] * P[:, None, 0, :]  # (I - K H) P
        if self.n >= 2:
            restart = y * y / S > self.gate**2  # a manoeuvre: turn the feed-forward round at once
            if restart.any():
                x[restart] = np.column_stack([s, (s - s_prev) / self.dt])[restart]
                P[restart] = self.P_restart
        self._s, self._x, self._P = s, x, P
        self.n += 1
        return self.velocity


class _Kinematics:
    """The state readout shared by the constant-acceleration filters: ``_x`` (m, 3) holds
    position [px], velocity [px/s] and acceleration [px/s^2] per coordinate, ``n`` the
    measurements folded in."""

    _x: np.ndarray
    n: int

    @property
    def x(self) -> np.ndarray:
        """Per coordinate: position [px], velocity [px/s], acceleration [px/s^2], (m, 3) (a copy)."""
        return self._x.copy()

    @property
    def velocity(self) -> np.ndarray:
        """The target's image velocity [px/s], (m,); zero until two measurements are in."""
        return self._x[:, 1].copy() if self.n >= 2 else np.zeros(self._x.shape[0])

    @property
    def acceleration(self) -> np.ndarray:
        """The target's image acceleration [px/s^2], (m,); zero until three measurements are in."""
        return self._x[:, 2].copy() if self.n >= 3 else np.zeros(self._x.shape[0])


class AdaptiveTargetFilter(_Kinematics):
    """Constant-acceleration Kalman filter per feature coordinate whose measurement noise adapts
    to the innovations it sees, on the accumulated target motion (as :class:`TargetMotionFilter`).

    Per coordinate, state ``(position [px], velocity [px/s], acceleration [px/s^2])`` with a
    white-noise jerk of spectral density ``q^2`` (Bar-Shalom, Li & Kirubarajan, *Estimation with
    Applications to Tracking and Navigation*, 2001, Sec. 6.2.3, the discretised continuous
    Wiener-process acceleration model):

    .. math::

        F = \\begin{bmatrix} 1 & T & T^2/2 \\\\ 0 & 1 & T \\\\ 0 & 0 & 1 \\end{bmatrix}, \\quad
        Q = q^2 \\begin{bmatrix} T^5/20 & T^4/8 & T^3/6 \\\\ T^4/8 & T^3/3 & T^2/2 \\\\
                                 T^3/6 & T^2/2 & T \\end{bmatrix}, \\quad H = [1 \\; 0 \\; 0]

    The measurement noise ``R`` per coordinate is estimated from the innovations ``y`` with
    their predicted variance ``H P^- H^T`` removed (Sage & Husa 1969; Mehra 1972), with a
    fading memory ``beta`` and a floor ``r_min^2``:

    .. math::

        \\hat R_k = \\max\\big(r_{min}^2, \\; (1 - \\beta) \\hat R_{k-1} + \\beta (y_k^2 - H P^-_k H^T)\\big)

    A normalised innovation above ``gate^2`` counts as a manoeuvre the model did not expect:
    the acceleration's variance is re-opened (``P_aa += (q_restart)^2``) so the filter follows
    within a tick or two; the state is kept (no jump in the feed-forward).

    Args:
        m: number of feature coordinates.
        dt: the control period T [s].
        meas_noise_px: initial measurement noise r [px] (and the floor, ``r_min = r / 4``).
        jerk_px_s3: ``q``, the target's image jerk [px/s^3 / sqrt(Hz)].
        gate: normalised innovation that counts as a manoeuvre.
        beta: fading memory of the noise estimate, ``0 < beta < 1``.
    """

    def __init__(self, m: int, dt: float, meas_noise_px: float, jerk_px_s3: float, gate: float, beta: float = 0.02):
        self.m, self.dt = m, dt
        self.R0 = meas_noise_px**2
        self.R_min = self.R0 / 16.0
        T = dt
        self.F = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
        self.Q = jerk_px_s3**2 * np.array(
            [[T**5 / 20, T**4 / 8, T**3 / 6], [T**4 / 8, T**3 / 3, T**2 / 2], [T**3 / 6, T**2 / 2, T]]
        )
        self.gate, self.beta = gate, beta
        self.reset()

    def reset(self) -> None:
        """Forget the target's motion: no velocity or acceleration, wide covariances."""
        self._s = np.zeros(self.m)
        self._x = np.zeros((self.m, 3))
        self._P = np.tile(np.diag([self.R0, 1e4, 1e6]), (self.m, 1, 1))  # (m, 3, 3)
        self.R = np.full(self.m, self.R0)  # (m,) [px^2] the measurement noise estimate
        self.n = 0

    @property
    def P(self) -> np.ndarray:
        return self._P.copy()

    def update(self, dx_target: np.ndarray) -> np.ndarray:
        """Fold in one step's target motion ``dx'_ro`` (m,) [px]; returns the velocity [px/s]."""
        dx = np.asarray(dx_target, dtype=float)
        if dx.shape != (self.m,):
            raise ValueError(f"update expects ({self.m},) target motion, got {dx.shape}")
        F = self.F
        s = self._s + dx
        x = self._x @ F.T  # (m, 3)
        P = F @ self._P @ F.T + self.Q  # (m, 3, 3)
        y = s - x[:, 0]
        HPH = P[:, 0, 0]
        if self.n >= 3:
            self.R = np.maximum(self.R_min, (1 - self.beta) * self.R + self.beta * (y * y - HPH))
        S = HPH + self.R
        if self.n >= 3:
            surprise = y * y / S > self.gate**2
            if surprise.any():
                P[surprise, 2, 2] += (np.sqrt(self.Q[2, 2]) * 10.0) ** 2
                HPH = P[:, 0, 0]
                S = HPH + self.R
        K = P[:, :, 0] / S[:, None]  # (m, 3)
        x = x + K * y[:, None]
        P = P - K[:, :, None] * P[:, None, 0, :]
        self._s, self._x, self._P = s, x, P
        self.n += 1
        return self.velocity


class IMMTargetFilter(_Kinematics):
    """Interacting multiple models (IMM), constant velocity and constant acceleration, per feature
    coordinate, on the accumulated target motion (as :class:`TargetMotionFilter`).

    Both models share the state ``(position [px], velocity [px/s], acceleration [px/s^2])``.
    The constant-velocity model holds the acceleration at zero and takes a white acceleration
    of density ``q_v^2``; the constant-acceleration model a white jerk of density ``q_a^2``
    (:class:`AdaptiveTargetFilter`'s ``F``, ``Q``). Per tick (Blom & Bar-Shalom 1988; Bar-Shalom,
    Li & Kirubarajan 2001, Sec. 11.6.6), with the Markov switching matrix ``Pi`` (``p`` the
    probability of a switch per tick) and the model probabilities ``mu``:

    .. math::

        c_j = \\sum_i \\Pi_{ij} \\mu_i, \\quad \\mu_{i|j} = \\Pi_{ij} \\mu_i / c_j, \\quad
        x_{0j} = \\sum_i \\mu_{i|j} x_i, \\quad
        P_{0j} = \\sum_i \\mu_{i|j} \\big(P_i + (x_i - x_{0j})(x_i - x_{0j})^T\\big)

    then each model's Kalman step from ``(x_0j, P_0j)`` with innovation ``y_j``, variance
    ``S_j``, likelihood :math:`\\Lambda_j = \\mathcal N(y_j; 0, S_j)`, and

    .. math::

        \\mu_j \\leftarrow \\Lambda_j c_j / \\sum_l \\Lambda_l c_l, \\qquad
        \\hat x = \\sum_j \\mu_j x_j

    The measurement noise ``R`` adapts to the combined innovation ``y_c = sum_j mu_j y_j`` as in
    :class:`AdaptiveTargetFilter` (Sage-Husa, with a floor), its spread
    ``h_c = sum_j mu_j (H P_j^- H^T + (y_j - y_c)^2)`` removed and each tick's square clipped
    at ``4 (h_c + R)`` (a robust, Huber-like estimate: a manoeuvre's innovations would
    otherwise inflate ``R`` tenfold and blunt the restart below). On a cruise the
    constant-velocity model wins and the acceleration fed forward is near zero; on a
    finite-acceleration reversal the constant-acceleration model takes over within a few ticks;
    a step of velocity (an instant reversal) that both models, each on its own prediction,
    find beyond ``gate`` standard deviations restarts both from the last two measurements,
    :math:`x = (s_k, (s_k - s_{k-1}) / T, 0)`, as :class:`TargetMotionFilter` does, when the
    speed it implies is at most ``REVERSAL_RATIO`` times the recent peak speed (plus a
    difference's noise); a faster one may be an outlier (one VSTIF of weak geometry) and is
    held to the prediction, its step left out of the path, until a second surprise the same
    way confirms it.

    Args:
        m: number of feature coordinates.
        dt: the control period T [s].
        meas_noise_px: initial measurement noise r [px] (the floor is ``r / 4``).
        accel_px_s2: ``q_v``, the constant-velocity model's white acceleration [px/s^2].
        jerk_px_s3: ``q_a``, the constant-acceleration model's white jerk [px/s^3].
        p_switch: probability of a switch of model per tick.
        beta: fading memory of the noise estimate.
        gate: normalised innovation of both models that restarts them (a step of velocity).
    """

    def __init__(
        self,
        m: int,
        dt: float,
        meas_noise_px: float,
        accel_px_s2: float,
        jerk_px_s3: float,
        p_switch: float = 0.02,
        beta: float = 0.02,
        gate: float = 4.0,
    ):
        self.m, self.dt = m, dt
        self.gate = gate
        T = dt
        self.R0 = meas_noise_px**2
        self.R_min = self.R0 / 16.0
        F_ca = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
        F_cv = np.array([[1.0, T, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
        Q_ca = jerk_px_s3**2 * np.array(
            [[T**5 / 20, T**4 / 8, T**3 / 6], [T**4 / 8, T**3 / 3, T**2 / 2], [T**3 / 6, T**2 / 2, T]]
        )
        Q_cv = np.zeros((3, 3))
        Q_cv[:2, :2] = accel_px_s2**2 * np.array([[T**4 / 4, T**3 / 2], [T**3 / 2, T**2]])
        self.F = np.stack([F_cv, F_ca])  # (2, 3, 3)
        self.Q = np.stack([Q_cv, Q_ca])  # (2, 3, 3)
        # the same, shaped for the per-tick products over (model, coordinate)
        self._F, self._FT, self._Q = self.F[:, None], self.F.transpose(0, 2, 1)[:, None], self.Q[:, None]
        self._HF = self.F[:, None, 0]  # (2, 1, 3): H F per model
        self._Q00 = self.Q[:, 0, 0, None]  # (2, 1): H Q H^T per model
        self.Pi = np.array([[1 - p_switch, p_switch], [p_switch, 1 - p_switch]])
        self._Pi3 = self.Pi[:, :, None]  # (i, j, 1)
        self._FTx = self._FT[:, 0]  # (2, 3, 3): x F^T for states (2, m, 3)
        self._gate2 = gate**2
        self.beta = beta
        self.reset()

    #: a first surprise restarts at once when the speed it implies is at most this many times
    #: the recent peak speed (a reversal: the ideal line's is the same speed the other way,
    #: often after one tick of nearly none, the turn within the tick)
    REVERSAL_RATIO = 1.5
    #: the recent peak speed's decay per tick
    PEAK_DECAY = 0.9

    @property
    def velocity_variance(self) -> np.ndarray:
        """The variance of :attr:`velocity` [(px/s)^2], (m,): each model's velocity variance and
        its spread about the combined estimate, weighted by the model probabilities,
        :math:`\\sum_j \\mu_j (P_{j,vv} + (v_j - v)^2)`; infinite until two measurements are in."""
        if self.n < 2:
            return np.full(self.m, np.inf)
        return self._v_var  # computed with the state, once per update

    def reset(self) -> None:
        """Forget the target's motion: no velocity or acceleration, wide covariances, both models alike."""
        self._s = np.zeros(self.m)
        self._xj = np.zeros((2, self.m, 3))
        self._Pj = np.tile(np.diag([self.R0, 1e4, 1e6]), (2, self.m, 1, 1))  # (2, m, 3, 3)
        self._Pj[0, :, 2, 2] = 0.0  # the constant-velocity model: no acceleration
        self.mu = np.full((2, self.m), 0.5)
        self.R = np.full(self.m, self.R0)
        self._x = np.zeros((self.m, 3))
        self._surprise = np.zeros(self.m)  # (m,) the sign of last tick's held surprise, 0: none
        self._v_peak = np.zeros(self.m)  # (m,) [px/s] the recent peak speed, decaying by PEAK_DECAY a tick
        self.restarted = np.zeros(self.m, dtype=bool)
        self.n = 0

    def update(self, dx_target: np.ndarray) -> np.ndarray:
        """Fold in one step's target motion ``dx'_ro`` (m,) [px]; returns the velocity [px/s].

        A step of velocity that both models, each on its own prediction, find beyond ``gate``
        standard deviations (an instant reversal) restarts both models from the last two
        measurements, as :class:`TargetMotionFilter` does, unless it implies a speed beyond a
        reversal of the recent peak: then it is held for a tick (see the class); a restart
        does not teach the noise estimate. The second measurement starts the filter the same way
        (two-point initialisation: no acceleration, the velocity of the difference).
        """
        dx = np.asarray(dx_target, dtype=float)
        if dx.shape != (self.m,):
            raise ValueError(f"update expects ({self.m},) target motion, got {dx.shape}")
        T = self.dt
        s = self._s + dx
        mu, xj, Pj, R = self.mu, self._xj, self._Pj, self.R
        # the coordinates restarted from their last two measurements (None: none); the second
        # measurement starts them all so
        restart = np.ones(self.m, dtype=bool) if self.n == 1 else None
        if self.n >= 3:
            # each model's own prediction, before mixing: a step of velocity surprises both
            hf = self._HF  # (2, 1, 3): H F per model
            x_own = (xj * hf).sum(-1)  # (2, m): H F x
            FPF = ((Pj @ hf[..., None])[..., 0] * hf).sum(-1)  # (2, m): H F P F^T H^T
            S_own = FPF + self._Q00 + R
            y_own = s - x_own  # (2, m)
            surprise = (y_own * y_own / S_own).min(0) > self._gate2  # (m,)
            if surprise.any():
                # a surprise the tick before, the same way, confirms a step of velocity; so does a
                # first one no faster than a reversal of the recent speed (plus a difference's
                # noise); a first one faster may be an outlier (a VSTIF of weak geometry): its
                # step is held to the prediction
                sign = np.sign(y_own[0])
                v_step = np.abs(s - self._s) / T  # (m,) the speed a restart would take
                reversal = v_step <= self.REVERSAL_RATIO * self._v_peak + np.sqrt(2 * R) / T
                restart = surprise & ((self._surprise == sign) | reversal)
                held = surprise & ~restart
                if held.any():
                    s = np.where(held, (mu * x_own).sum(0), s)
                self._surprise = np.where(held, sign, 0.0)
                if not restart.any():
                    restart = None
            else:
                self._surprise = np.zeros(self.m)
        # mixing: w[i, j] = mu_{i|j}, (2, 2, m)
        c = self.Pi.T @ mu  # (2, m): c_j
        w = self._Pi3 * (mu[:, None] / c)  # (i, j, m)
        x0 = (w[..., None] * xj[:, None]).sum(0)  # (2, m, 3)
        d = xj[:, None] - x0  # (i, j, m, 3)
        P0 = (w[..., None, None] * (Pj[:, None] + d[..., :, None] * d[..., None, :])).sum(0)  # (2, m, 3, 3)
        # each model's Kalman step
        x = x0 @ self._FTx  # (2, m, 3): F x0
        P = self._F @ P0 @ self._FT + self._Q  # (2, m, 3, 3)
        y = s - x[..., 0]  # (2, m)
        HPH = P[..., 0, 0]
        if self.n >= 3:
            y_c = (mu * y).sum(0)
            e = y - y_c
            hph_c = (mu * (HPH + e * e)).sum(0)
            e2 = np.minimum(y_c * y_c, 4.0 * (hph_c + R))  # an outlier teaches at most (2 sigma)^2
            R_new = np.maximum(self.R_min, (1 - self.beta) * R + self.beta * (e2 - hph_c))
            R = self.R = R_new if restart is None else np.where(restart, R, R_new)
        S = HPH + R  # (2, m)
        K = P[..., :, 0] / S[..., None]  # (2, m, 3)
        x = x + K * y[..., None]
        P = P - K[..., :, None] * P[..., None, 0, :]
        if self.n >= 2:
            lik = np.exp(-0.5 * y * y / S) / np.sqrt(2 * np.pi * S)  # (2, m)
            mu = lik * c + 1e-300
            mu = self.mu = mu / mu.sum(0)
        if restart is not None:
            Rr = R[restart]
            x[:, restart] = np.column_stack([s, (s - self._s) / T, np.zeros(self.m)])[restart]
            Pr = np.zeros((int(restart.sum()), 3, 3))
            Pr[:, 0, 0], Pr[:, 0, 1], Pr[:, 1, 0], Pr[:, 1, 1] = Rr, Rr / T, Rr / T, 2 * Rr / T**2
            P[:, restart] = Pr
            mu[:, restart] = np.array([[0.99], [0.01]])
        self._xj, self._Pj, self._s = x, P, s
        #: (m,) the coordinates restarted this update (a step of velocity no model predicted)
        self.restarted = np.zeros(self.m, dtype=bool) if restart is None else restart
        self._x = x_hat = (mu[..., None] * x).sum(0)  # (m, 3)
        v = x_hat[:, 1]
        self._v_peak = np.maximum(np.abs(v), self.PEAK_DECAY * self._v_peak)
        self._v_var = (mu * (P[..., 1, 1] + (x[..., 1] - v) ** 2)).sum(0)  # velocity_variance
        self.n += 1
        return self.velocity


class RawTargetMotion:
    """The published feed-forward (eq. 29): the last tick's target motion over the period,
    :math:`\\dot x'_{ro} = \\Delta x'_{ro} / T`, unfiltered (the interface of the filters above).

    Args:
        m: number of feature coordinates.
        dt: the control period T [s].
    """

    def __init__(self, m: int, dt: float):
        self.m, self.dt = m, dt
        self.reset()

    def reset(self) -> None:
        """Forget the target's motion: no velocity."""
        self._v = np.zeros(self.m)
        self.n = 0

    @property
    def velocity(self) -> np.ndarray:
        """The target's image velocity [px/s], (m,): the last ``dx'_ro / T``, zero before one."""
        return self._v.copy()

    def update(self, dx_target: np.ndarray) -> np.ndarray:
        """Take one step's target motion ``dx'_ro`` (m,) [px]; returns the velocity [px/s]."""
        dx = np.asarray(dx_target, dtype=float)
        if dx.shape != (self.m,):
            raise ValueError(f"update expects ({self.m},) target motion, got {dx.shape}")
        self._v = dx / self.dt
        self.n += 1
        return self.velocity


TargetFilter = TargetMotionFilter | AdaptiveTargetFilter | IMMTargetFilter | RawTargetMotion


def make_target_filter(m: int, c: ControllerConfig) -> TargetFilter:
    """The target-motion estimate the settings name for ``m`` feature coordinates: without
    ``ff_filter`` the raw :class:`RawTargetMotion`, else the ``ff_model`` filter (``"imm"``
    :class:`IMMTargetFilter`, ``"ca"`` :class:`AdaptiveTargetFilter`, ``"cv"``
    :class:`TargetMotionFilter`) with the config's noise settings."""
    if not c.ff_filter:
        return RawTargetMotion(m, c.dt)
    if c.ff_model == "imm":
        return IMMTargetFilter(
            m,
            c.dt,
            c.ff_meas_noise_px,
            c.ff_accel_px_s2,
            c.ff_jerk_px_s3,
            p_switch=c.ff_imm_switch,
            gate=c.ff_restart_gate,
        )
    if c.ff_model == "ca":
        return AdaptiveTargetFilter(m, c.dt, c.ff_meas_noise_px, c.ff_jerk_px_s3, c.ff_maneuver_gate)
    return TargetMotionFilter(m, c.dt, c.ff_meas_noise_px, c.ff_accel_px_s2, c.ff_maneuver_gate)
