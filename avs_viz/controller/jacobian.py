"""Online estimation of the image Jacobian ``J_o = dx_o/dtheta`` (paper eqs. 3, 5, 6).

Two estimators share one interface, ``update(dtheta, dx)`` and the current estimate ``J``:
:class:`RLSJacobian`, exponentially weighted recursive least squares (Hosoda & Asada, the
paper's ref. [1]) with one shared ``n x n`` covariance, and :class:`BroydenJacobian`, the
rank-one Broyden update (Jagersand 1997). :func:`make_estimator` builds the one a
:class:`~avs_viz.config.ControllerConfig` names; :func:`jacobian_from_exploration` gives the
initial estimate.

In conventional AVS ``dx`` is the whole observed change of the target feature; in extended
AVS it is the VSTIF self-motion part (eq. 26), so the estimate is not biased by the
target's own motion.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from .checks import all_finite
from .config import ControllerConfig


class JacobianEstimator:
    """Common interface of the online estimators.

    Args:
        J0: initial estimate, (m, n) [px/rad].
        min_step: an update is skipped when ``|dtheta| < min_step`` [rad] (no information).
    """

    def __init__(self, J0: np.ndarray, min_step: float = 1e-5):
        J0 = np.array(J0, dtype=float)
        if J0.ndim != 2 or not all_finite(J0):
            raise ConfigError("initial Jacobian must be a finite (m, n) matrix")
        if min_step < 0:
            raise ConfigError(f"min_step must be >= 0, got {min_step}")
        self.J = J0  # (m, n)
        self.min_step = float(min_step)
        self.frozen = False
        self.n_updates = 0
        self.n_skipped = 0

    @property
    def shape(self) -> tuple[int, int]:
        return self.J.shape

    def update(self, dtheta: np.ndarray, dx: np.ndarray) -> bool:
        """Fold in one observed pair ``dx ~ J dtheta``. Returns True when ``J`` changed.

        Non-finite input, a tiny ``dtheta``, a frozen estimator or an update that would not
        be finite leave the state as it was.
        """
        dtheta, dx = self._checked(dtheta, dx)
        dd = float(dtheta @ dtheta)  # |dtheta|^2: not finite when dtheta is not (or beyond ~1e154 rad)
        if (
            self.frozen
            or not (math.isfinite(dd) and all_finite(dx))
            or math.sqrt(dd) < self.min_step
            or not self._update(dtheta, dx)
        ):
            self.n_skipped += 1
            return False
        self.n_updates += 1
        return True

    def _checked(self, dtheta, dx) -> tuple[np.ndarray, np.ndarray]:
        """``dtheta`` (n,) and ``dx`` (m,) as float64; a wrong shape raises ValueError."""
        dtheta, dx = _vector(dtheta), _vector(dx)
        m, n = self.J.shape
        if dtheta.shape != (n,) or dx.shape != (m,):
            raise ValueError(f"update expects dtheta ({n},) and dx ({m},), got {dtheta.shape} and {dx.shape}")
        return dtheta, dx

    def _update(self, dtheta: np.ndarray, dx: np.ndarray) -> bool:
        """Take the pair (finite, ``|dtheta| >= min_step``) into the state; False: it was not taken."""
        raise NotImplementedError

    def reset(self, J0: np.ndarray) -> None:
        self.J = np.array(J0, dtype=float)
        self.n_updates = 0
        self.n_skipped = 0


class RLSJacobian(JacobianEstimator):
    """Exponentially weighted RLS with forgetting factor ``rho`` and a bounded covariance
    (Hosoda & Asada; paper eq. 6):

    .. math::

        s = \\rho + \\Delta\\theta^T P \\Delta\\theta, \\quad
        J \\leftarrow J + (\\Delta x - J \\Delta\\theta) (P \\Delta\\theta)^T / s, \\quad
        P \\leftarrow (P - P \\Delta\\theta \\Delta\\theta^T P / s) / \\rho

    then ``P`` is scaled down to ``trace(P) <= trace_max``. An update whose ``s`` or new
    trace is not positive and finite, or whose new ``J`` is not finite, is not taken.

    Args:
        J0: initial estimate, (m, n) [px/rad].
        rho: forgetting factor, ``0 < rho <= 1``.
        p0: initial covariance ``P = p0 * I`` [1/rad^2].
        trace_max: bound on ``trace(P)`` [1/rad^2]; without it ``P`` grows as ``rho^-k`` in
            directions the arm does not excite (wind-up).
        min_step: updates with ``|dtheta| < min_step`` [rad] are skipped.

    The defaults are :class:`~avs_viz.config.ControllerConfig`'s.
    """

    def __init__(
        self,
        J0: np.ndarray,
        rho: float = ControllerConfig.rho,
        p0: float = ControllerConfig.p0,
        trace_max: float = ControllerConfig.trace_max,
        min_step: float = 1e-5,
    ):
        super().__init__(J0, min_step)
        if not 0.0 < rho <= 1.0:
            raise ConfigError(f"forgetting factor rho must be in (0, 1], got {rho}")
        if not p0 > 0 or not trace_max > 0:
            raise ConfigError("p0 and trace_max must be positive")
        self.rho = float(rho)
        self.p0 = float(p0)
        self.trace_max = float(trace_max)
        self.P = np.eye(self.J.shape[1]) * self.p0  # (n, n)

    def _update(self, dtheta, dx):
        Pd = self.P @ dtheta  # (n,)
        s = self.rho + dtheta @ Pd
        if not s > 0:
            return False
        J = self.J + (dx - self.J @ dtheta)[:, None] * Pd / s  # (m, n)
        P = (self.P - Pd[:, None] * Pd / s) / self.rho  # (n, n), symmetric
        trace = float(P.trace())
        if not (math.isfinite(trace) and trace > 0) or not all_finite(J):
            return False
        if trace > self.trace_max:
            P *= self.trace_max / trace
        self.J, self.P = J, P
        return True

    def reset(self, J0: np.ndarray) -> None:
        super().reset(J0)
        self.P = np.eye(self.J.shape[1]) * self.p0


class BroydenJacobian(JacobianEstimator):
    """Rank-one Broyden update with step ``alpha`` (``0 < alpha <= 1``; default the config's):

    .. math::

        J \\leftarrow J + \\alpha (\\Delta x - J \\Delta\\theta) \\Delta\\theta^T / (\\Delta\\theta^T \\Delta\\theta)
    """

    def __init__(self, J0: np.ndarray, alpha: float = ControllerConfig.broyden_alpha, min_step: float = 1e-5):
        super().__init__(J0, min_step)
        if not 0.0 < alpha <= 1.0:
            raise ConfigError(f"Broyden step alpha must be in (0, 1], got {alpha}")
        self.alpha = float(alpha)

    def _update(self, dtheta, dx):
        J = self.J + self.alpha * np.outer(dx - self.J @ dtheta, dtheta) / (dtheta @ dtheta)
        if not all_finite(J):
            return False
        self.J = J
        return True


def _vector(a) -> np.ndarray:
    """``a`` as a float64 vector (itself when it is one already)."""
    if type(a) is np.ndarray and a.ndim == 1 and a.dtype == np.float64:
        return a
    return np.asarray(a, dtype=float).reshape(-1)


def make_estimator(config: ControllerConfig, J0: np.ndarray) -> JacobianEstimator:
    """The estimator ``config.estimator`` (``"rls"`` or ``"broyden"``) with the config's settings."""
    if config.estimator == "rls":
        return RLSJacobian(J0, rho=config.rho, p0=config.p0, trace_max=config.trace_max)
    if config.estimator == "broyden":
        return BroydenJacobian(J0, alpha=config.broyden_alpha)
    raise ConfigError(f"unknown Jacobian estimator {config.estimator!r}; choose 'rls' or 'broyden'")


def exploration_moves(n: int, step: float, hold: int = 0) -> np.ndarray:
    """Joint displacements for the initial exploration: ``+step`` then ``-step`` on each joint,
    each followed by ``hold`` ticks without a move.

    Returns an array (2n (1 + hold), n); applying the rows in order returns the arm to where it
    began.
    """
    if not step > 0:
        raise ConfigError(f"exploration step must be positive, got {step}")
    moves = np.zeros((2 * n, 1 + hold, n))
    for j in range(n):
        moves[2 * j, 0, j] = step
        moves[2 * j + 1, 0, j] = -step
    return moves.reshape(-1, n)


def jacobian_from_exploration(
    dthetas: np.ndarray, dxs: np.ndarray, rcond: float = 1e-9, with_error: bool = False
) -> np.ndarray | tuple[np.ndarray, float]:
    """Least-squares Jacobian from exploratory moves: ``J = argmin sum |dx_i - J dtheta_i|^2``.

    Args:
        dthetas: joint displacements, (k, n), spanning R^n.
        dxs: observed feature changes, (k, m).
        with_error: also return the estimate's relative standard error,
            :math:`\\sqrt{\\sum_i \\hat\\sigma_i^2 \\, \\mathrm{tr}((\\Theta^T \\Theta)^{-1})} / \\|J\\|_F`
            with :math:`\\hat\\sigma_i^2` the residual variance of feature row ``i``
            (``k - n`` degrees of freedom; ``inf`` without any).

    Returns:
        J, (m, n); with ``with_error``, ``(J, relative standard error)``.
    """
    dthetas = np.asarray(dthetas, dtype=float)
    dxs = np.asarray(dxs, dtype=float)
    if dthetas.ndim != 2 or dxs.ndim != 2 or len(dthetas) != len(dxs):
        raise ValueError("dthetas (k, n) and dxs (k, m) must have the same number of rows")
    if not all_finite(dthetas, dxs):
        raise ValueError("exploration produced non-finite values")
    if np.linalg.matrix_rank(dthetas, tol=rcond * max(1.0, np.abs(dthetas).max())) < dthetas.shape[1]:
        raise ValueError("exploration moves do not span every joint direction")
    X, *_ = np.linalg.lstsq(dthetas, dxs, rcond=None)  # (n, m)
    if not with_error:
        return X.T
    k, n = dthetas.shape
    if k <= n:
        return X.T, math.inf
    r = dxs - dthetas @ X  # (k, m) residuals
    var = (r * r).sum(axis=0) / (k - n)  # (m,) per feature row
    tr = np.trace(np.linalg.inv(dthetas.T @ dthetas))
    norm = math.sqrt(float((X * X).sum()))
    return X.T, (math.sqrt(float(var.sum()) * tr) / norm if norm > 0 else math.inf)
