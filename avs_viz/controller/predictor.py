"""The controller's own drive, identified online from its commands and the joints it reads.

The control law (eq. 29) predicts the feature to the moment its new command takes effect.
Told ``N`` ticks of latency it assumes each command moves the joints by ``u T`` exactly
``N`` ticks later. A real joint-velocity interface lags, bounds the acceleration and may
be slower than it was told. The controller reads the joints every tick and knows what it
commanded, so it identifies, by exponentially weighted least squares, a finite impulse
response (FIR) from its commands to the joint increments, pooled over the joints:

.. math::

    \\frac{\\Delta\\theta_{k,j}}{T} = \\sum_{i=1}^{M} b_i \\, u_{k-i,j} + e_{k,j}, \\qquad
    \\hat b = \\arg\\min_b \\sum_k \\lambda^{K-k} \\sum_j e_{k,j}^2 + \\delta \\, |b - b_0|^2

(``Delta theta_k = theta_k - theta_{k-1}`` [rad], ``u_{k-i}`` the command issued ``i``
ticks before the reading ``theta_k`` [rad/s], ``b_0`` the told pipeline: ``b_{N+1} = 1``;
Ljung, *System Identification*, 2nd ed., Sec. 4.2 (FIR model) and Sec. 11.2 (weighted
least squares with a prior)). The normal equations are kept in information form, so one
tick is one ``M x M`` solve.

From ``b`` the controller predicts across its latency (:meth:`DriveModel.ahead`):

- the joint motion still to come from commands already issued, if no further command
  came: :math:`\\Delta\\theta_{ahead} = T \\sum_{l \\ge 1} u_{k-l} R_l`, with
  :math:`R_l = \\sum_{i > l} b_i` (the part of ``u_{k-l}``'s response not yet seen);
- the mean delay of a new command's effect, :math:`H = T \\sum_i (i - 1) b_i`: the area
  between an instant step and the step response. For a first-order lag ``tau`` behind a
  pure delay ``d`` this is exactly ``d + tau``.

The told pipeline (``b = b_0``) gives ``Delta theta_ahead = T sum(pending)`` and
``H = N T``: the prediction the control law had before.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from .checks import all_finite

__all__ = ["DriveModel", "fir_mean_delay", "fir_remaining"]


def fir_remaining(b: np.ndarray) -> np.ndarray:
    """``R_l = sum_{i > l} b_i`` for ``l = 1..M``, (M,): the share of a command's response still to come
    ``l`` ticks after it was issued (``b_i`` the response in tick ``i``, ``b[0] = b_1``)."""
    b = np.asarray(b, dtype=float)
    R = np.zeros(len(b))
    np.cumsum(b[:0:-1], out=R[-2::-1])  # summed from the tail: R_{M-1} = b_M, R_{M-2} = b_M + b_{M-1}, ...
    return R


def fir_mean_delay(b: np.ndarray, dt: float) -> float:
    """Mean delay ``H = T sum_i (i - 1) b_i`` [s] of an FIR response ``b`` (M,) in ticks of ``dt``."""
    b = np.asarray(b, dtype=float)
    return float(dt * np.arange(len(b)) @ b)


class DriveModel:
    """FIR model of the joint-velocity drive, identified from commands and joint readings.

    Call per control tick: :meth:`observe` with the joints read (and the time of their
    image) before computing the command, :meth:`ahead` for the prediction, :meth:`commanded`
    with the command sent. A tick with no reading (a lost image pair: the drive held the last
    command) is filled in with that command and not fitted.

    Args:
        n: number of joints.
        dt: control period ``T`` [s].
        lags: ``M``, the length of the impulse response [ticks].
        told_ticks: the latency the controller is told, ``N``: the prior ``b_0`` (``b_{N+1} = 1``).
        forget: ``lambda``, the forgetting factor per tick, ``0 < lambda <= 1``.
        prior: ``delta``, the weight of the prior [(rad/s)^2]: how much joint motion it takes
            to move the estimate away from the told pipeline.
    """

    def __init__(self, n: int, dt: float, lags: int, told_ticks: int, forget: float, prior: float):
        if not (isinstance(lags, int) and told_ticks + 1 <= lags <= 60):
            raise ConfigError(f"drive model lags must be a whole number from latency + 1 to 60, got {lags!r}")
        if not 0.0 < forget <= 1.0:
            raise ConfigError(f"drive model forgetting factor must be in (0, 1], got {forget}")
        if not prior > 0:
            raise ConfigError(f"drive model prior weight must be positive, got {prior}")
        self.n, self.dt, self.M = n, float(dt), lags
        self.forget, self.prior = float(forget), float(prior)
        self.set_told(told_ticks)
        self.reset()

    def set_told(self, told_ticks: int) -> None:
        """The told latency changed: a new prior (the data already folded in stay)."""
        if not 0 <= told_ticks < self.M:
            raise ConfigError(f"told latency {told_ticks} does not fit a drive model of {self.M} lags")
        self.b0 = np.zeros(self.M)
        self.b0[told_ticks] = 1.0  # b_{N+1} = 1: the command moves the joints N ticks later, exactly
        self._prior_rhs = self.prior * self.b0  # delta b_0
        if not hasattr(self, "_A"):
            return
        self._solve()

    def reset(self) -> None:
        """Forget the data: back to the told pipeline, no commands in flight."""
        self._A = np.zeros((self.M, self.M))  # sum lambda^(K-k) Phi_k^T Phi_k
        self._c = np.zeros(self.M)  # sum lambda^(K-k) Phi_k^T y_k
        self._U = np.zeros((self.n, self.M))  # (n, M): the commands in flight, u_{k-1} in column 0
        self._theta: np.ndarray | None = None
        self._t: float | None = None
        self._prior_A = self.prior * np.eye(self.M)  # delta I
        self._delays = self.dt * np.arange(self.M)  # (i - 1) T [s]
        self._set_b(self.b0.copy())
        self.n_fits = 0

    def _solve(self) -> None:
        b = np.linalg.solve(self._A + self._prior_A, self._c + self._prior_rhs)
        if np.isfinite(b).all():
            self._set_b(b)

    def _set_b(self, b: np.ndarray) -> None:
        """The response is ``b`` (M,): what :meth:`ahead` reads of it, ``R_l`` and ``H``, with it (once per fit)."""
        self.b = b
        self._remaining = fir_remaining(b)  # (M,)
        self._horizon = max(float(self._delays @ b), 0.0)  # fir_mean_delay(b, dt)

    @property
    def mean_delay_s(self) -> float:
        """``H`` [s]: the mean delay of a new command's effect (told pipeline: ``N T``)."""
        return fir_mean_delay(self.b, self.dt)

    def observe(self, theta: np.ndarray, t: float) -> None:
        """The joints read at ``t`` [s], (n,) [rad]: fold ``(Delta theta / T, u_{k-1..k-M})`` into the fit.

        A gap of more than 1.5 ticks since the last reading (lost image pairs) repeats the
        last command for the missing ticks (the drive held it) and is not fitted.
        """
        theta = np.asarray(theta, dtype=float)
        if self._theta is not None and self._t is not None:
            ticks = int(round((t - self._t) / self.dt))
            if ticks == 1:
                Phi = self._U  # (n, M): joint j's regressors u_{k-1..k-M, j}
                y = (theta - self._theta) / self.dt  # (n,) [rad/s]
                if all_finite(Phi, y):
                    lam = self.forget
                    self._A = lam * self._A + Phi.T @ Phi
                    self._c = lam * self._c + Phi.T @ y
                    self._solve()
                    self.n_fits += 1
            else:
                for _ in range(min(max(ticks - 1, 0), self.M)):
                    self._push(self._U[:, 0])
        self._theta, self._t = theta.copy(), float(t)

    def commanded(self, u: np.ndarray) -> None:
        """The command sent this tick (n,) [rad/s]: the newest in flight."""
        self._push(np.asarray(u, dtype=float))

    def _push(self, u: np.ndarray) -> None:
        """``u`` becomes the newest command in flight; the oldest falls out."""
        U = self._U
        U[:, 1:] = U[:, :-1].copy()
        U[:, 0] = u

    def ahead(self) -> tuple[np.ndarray, float]:
        """``(Delta theta_ahead (n,) [rad], H [s])``: the joint motion still to come from the
        commands in flight and the mean delay of the next command's effect (module docstring)."""
        return self.dt * (self._U @ self._remaining), self._horizon

    @staticmethod
    def lag_delay(b: np.ndarray, dt: float) -> tuple[float, float]:
        """A first-order lag ``tau`` behind a delay ``d`` [s] with the response ``b``'s first two moments.

        The response of ``e^{-sd} / (tau s + 1)`` to a command held over one tick has mean
        ``d + tau + T/2`` and variance ``tau^2 + T^2/12`` (the lag's exponential and the
        tick's uniform spread add); ``b_i`` is its average over tick ``i``, which adds
        ``T^2/12`` more. So ``tau = sqrt(var - T^2/6)`` and ``d = H - tau``.
        """
        b = np.asarray(b, dtype=float)
        i = np.arange(len(b)) + 0.5  # tick centres [ticks]
        w = b / b.sum()
        mean = float(i @ w)
        var = float(((i - mean) ** 2) @ w) * dt * dt
        tau = math.sqrt(max(var - dt * dt / 6.0, 0.0))
        return fir_mean_delay(b, dt) / b.sum() - tau, tau
