"""Dynamic Broyden: the image Jacobian and the target's image velocity estimated together.

The landmark-free rival of the paper's VSTIF (Piepmeier, McMurray & Lipkin, "Uncalibrated
dynamic visual servoing", IEEE T-RA 20(1), 2004; Piepmeier & Lipkin, "Uncalibrated
eye-in-hand visual servoing", IJRR 22(10-11), 2003). The feature's change over one tick is
modelled as the arm's doing plus the target's:

.. math::

    \\Delta x_k = J \\Delta\\theta_k + v \\, \\Delta t
                = \\Phi \\varphi_k, \\quad
    \\Phi = [J \\mid v] \\; (m \\times (n+1)), \\quad
    \\varphi_k = [\\Delta\\theta_k; \\Delta t] \\; ((n+1),)

with ``J`` the image Jacobian [px/rad] and ``v`` the target's image velocity [px/s] (what the
rig would see from a stationary pose). ``Phi`` is one unknown matrix with one regressor, so
the project's two Jacobian estimators (:mod:`avs_viz.controller.jacobian`) estimate it
unchanged, on ``phi`` instead of ``dtheta`` (each equation lives there once):

* RLS with forgetting ``rho`` (the form of Piepmeier & Lipkin's dynamic RLS):
  :math:`g = P\\varphi / (\\rho + \\varphi^T P \\varphi)`,
  :math:`\\Phi \\leftarrow \\Phi + (\\Delta x - \\Phi\\varphi) g^T`,
  :math:`P \\leftarrow (P - g \\varphi^T P) / \\rho`, ``trace(P)`` bounded; optionally
  (``q_v``, an addition of ours) a random walk on ``v``, :math:`P_{vv} \\leftarrow P_{vv} + q_v`
  before each update;
* Broyden: :math:`\\Phi \\leftarrow \\Phi + \\alpha (\\Delta x - \\Phi\\varphi) \\varphi^T / (\\varphi^T\\varphi)`.

The control law is the dynamic Gauss-Newton step in velocity form,
:math:`u = J^+ (K e - v)` with ``e = x_od - x``: eq. 29 with :math:`\\dot x'_{ro} = v`, so
:func:`dynamic_gauss_newton_command` is :func:`~avs_viz.controller.law.servo_command`
(same damped pseudo-inverse, latency prediction, null-space term); the controller's guard
clamps it as it clamps the other modes' commands.

The published papers know ``v`` (a fixed camera sees the target's image motion directly);
an eye-in-hand rig does not, so here it is estimated. While the arm tracks steadily,
``dtheta`` is nearly proportional to ``dt`` and ``phi`` spans too few directions to tell
``J`` from ``v``. ``docs/dynamic_broyden.md`` says what was adapted, what could be checked
against the papers, and what a small experiment (``bench/dynamic_broyden/experiment.py``)
showed.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from .checks import all_finite
from .config import ControllerConfig
from .jacobian import BroydenJacobian, JacobianEstimator, RLSJacobian
from .law import servo_command

__all__ = [
    "DynamicBroyden",
    "DynamicEstimator",
    "DynamicRLS",
    "dynamic_gauss_newton_command",
    "make_dynamic_estimator",
    "target_random_walk",
]


class DynamicEstimator:
    """Joint estimate of ``Phi = [J | v]`` from ``(dtheta, dx, dt)``; the interface of the
    project's Jacobian estimators (``update(dtheta, dx)``, ``J``, ``shape``, ``frozen``,
    ``reset``) plus ``v``, ``Phi`` and the tick ``dt``.

    Args:
        inner: the estimator of ``Phi`` on the regressor ``phi = [dtheta; dt]``, built on
            ``[J0 | v0]`` (m, n+1).
        dt: the tick [s] an ``update`` without ``dt`` assumes (the control period ``T``).
    """

    def __init__(self, inner: JacobianEstimator, dt: float):
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ConfigError(f"dt must be a positive number of seconds, got {dt!r}")
        if inner.J.shape[1] < 2:
            raise ConfigError("the joint estimate needs at least one joint column and the velocity column")
        self._inner = inner
        self.dt = float(dt)

    @staticmethod
    def initial(J0: np.ndarray, v0: np.ndarray | None = None) -> np.ndarray:
        """``Phi0 = [J0 | v0]``, (m, n+1): the exploration's Jacobian and ``v0`` (default 0)."""
        J0 = np.array(J0, dtype=float)
        if J0.ndim != 2 or not all_finite(J0):
            raise ConfigError("initial Jacobian must be a finite (m, n) matrix")
        v0 = np.zeros(J0.shape[0]) if v0 is None else np.asarray(v0, dtype=float)
        if v0.shape != (J0.shape[0],) or not all_finite(v0):
            raise ConfigError(f"initial target velocity must be a finite ({J0.shape[0]},) vector")
        return np.column_stack([J0, v0])  # (m, n+1)

    # ------------------------------------------------------------------ the estimate (copies)
    @property
    def Phi(self) -> np.ndarray:
        """``[J | v]``, (m, n+1) [px/rad | px/s]."""
        return self._inner.J.copy()

    @property
    def J(self) -> np.ndarray:
        """The image Jacobian, (m, n) [px/rad]."""
        return self._inner.J[:, :-1].copy()

    @property
    def v(self) -> np.ndarray:
        """The target's image velocity, (m,) [px/s]."""
        return self._inner.J[:, -1].copy()

    @property
    def shape(self) -> tuple[int, int]:
        """``(m, n)``, the Jacobian's shape (as the other estimators report it)."""
        m, n1 = self._inner.J.shape
        return m, n1 - 1

    @property
    def frozen(self) -> bool:
        return self._inner.frozen

    @frozen.setter
    def frozen(self, value: bool) -> None:
        self._inner.frozen = bool(value)

    @property
    def n_updates(self) -> int:
        return self._inner.n_updates

    @property
    def n_skipped(self) -> int:
        return self._inner.n_skipped

    # ------------------------------------------------------------------ data
    def regressor(self, dtheta: np.ndarray, dt: float | None = None) -> np.ndarray:
        """``phi = [dtheta; dt]``, (n+1,); a wrong shape raises ValueError."""
        _, n = self.shape
        dtheta = np.asarray(dtheta, dtype=float).reshape(-1)
        if dtheta.shape != (n,):
            raise ValueError(f"expected dtheta ({n},), got {dtheta.shape}")
        return np.append(dtheta, self.dt if dt is None else float(dt))

    def predict(self, dtheta: np.ndarray, dt: float | None = None) -> np.ndarray:
        """The change the estimate expects, ``Phi phi = J dtheta + v dt``, (m,) [px]."""
        return self._inner.J @ self.regressor(dtheta, dt)

    def update(self, dtheta: np.ndarray, dx: np.ndarray, dt: float | None = None) -> bool:
        """Fold in one tick: joints moved by ``dtheta`` (n,) [rad], the feature by ``dx`` (m,)
        [px], over ``dt`` [s] (default :attr:`dt`). Returns True when the estimate changed.

        As in the project's estimators, non-finite input, a tiny step (``|phi| < min_step``:
        note ``phi`` holds ``dt``, so a still arm still teaches ``v``), a frozen estimator or an
        update that would not be finite leave the state as it was; so does ``dt <= 0``.
        """
        m, _ = self.shape
        dx = np.asarray(dx, dtype=float).reshape(-1)
        if dx.shape != (m,):
            raise ValueError(f"expected dx ({m},), got {dx.shape}")
        phi = self.regressor(dtheta, dt)
        if not phi[-1] > 0:  # NaN too
            self._inner.n_skipped += 1
            return False
        return self._fold(phi, dx)

    def _fold(self, phi: np.ndarray, dx: np.ndarray) -> bool:
        """The inner estimator's update on ``phi`` (n+1,) and ``dx`` (m,)."""
        return self._inner.update(phi, dx)

    def reset(self, J0: np.ndarray, v0: np.ndarray | None = None) -> None:
        """Start again from ``[J0 | v0]`` (``v0`` default 0) with the initial covariance."""
        self._inner.reset(self.initial(J0, v0))

    def forget_velocity(self) -> None:
        """Forget the target's motion (the target was lost), keep ``J``: ``v = 0``."""
        self._inner.J[:, -1] = 0.0


class DynamicRLS(DynamicEstimator):
    """``Phi = [J | v]`` by exponentially weighted RLS with a bounded covariance
    (Piepmeier & Lipkin's dynamic RLS, with ``v`` estimated instead of measured):

    .. math::

        g = P\\varphi / (\\rho + \\varphi^T P \\varphi), \\quad
        \\Phi \\leftarrow \\Phi + (\\Delta x - \\Phi\\varphi) g^T, \\quad
        P \\leftarrow (P - g \\varphi^T P) / \\rho

    then ``P`` scaled down to ``trace(P) <= trace_max``
    (:class:`~avs_viz.controller.jacobian.RLSJacobian` on ``phi``).

    The time entry of ``phi`` is ``dt`` on every tick, so its variance settles near
    ``(1 - rho) / dt^2`` whatever ``p0_v`` was, while joint directions the arm does not
    excite wind up to the trace bound: new surprises then go to ``J``, not to ``v``. With
    ``q_v > 0`` the time entry's variance grows by ``q_v`` before each update,
    :math:`P_{vv} \\leftarrow P_{vv} + q_v` (the prediction step of a Kalman filter whose
    ``v`` is a random walk): the target may change its image velocity faster than the arm
    changes its Jacobian. ``q_v = 0`` is the published RLS.

    Args:
        J0: initial Jacobian (from the exploration), (m, n) [px/rad].
        v0: initial target image velocity, (m,) [px/s]; default 0.
        dt: the tick [s].
        rho: forgetting factor, ``0 < rho <= 1``; information older than about
            ``1 / (1 - rho)`` ticks fades, the exploration's included.
        p0: initial covariance of the joint block, ``p0 I_n`` [1/rad^2].
        p0_v: initial covariance of the time entry [1/s^2]; default ``p0``. The prior
            ``v = v0`` weighs as much as ``1 / (p0_v dt^2)`` ticks of data (90 at the
            defaults, 30 Hz).
        q_v: random-walk variance of ``v`` per tick, in units of the variance of ``dx``'s
            noise [1/s^2]: ``(a dt)^2 / sigma_dx^2`` for a target image acceleration ``a``
            [px/s^2] and ``dx`` noise ``sigma_dx`` [px]. Default 0.
        trace_max: bound on ``trace(P)`` (wind-up in unexcited directions).
        min_step: updates with ``|phi| < min_step`` are skipped.

    ``P = diag(p0 I_n, p0_v)`` at the start, (n+1, n+1). The other defaults are
    :class:`~avs_viz.config.ControllerConfig`'s.
    """

    def __init__(
        self,
        J0: np.ndarray,
        v0: np.ndarray | None = None,
        dt: float = ControllerConfig.dt,
        rho: float = ControllerConfig.rho,
        p0: float = ControllerConfig.p0,
        p0_v: float | None = None,
        q_v: float = 0.0,
        trace_max: float = ControllerConfig.trace_max,
        min_step: float = 1e-5,
    ):
        p0_v = p0 if p0_v is None else p0_v
        if not (isinstance(p0_v, (int, float)) and math.isfinite(p0_v) and p0_v > 0):
            raise ConfigError(f"p0_v must be a positive number, got {p0_v!r}")
        if not (isinstance(q_v, (int, float)) and math.isfinite(q_v) and q_v >= 0):
            raise ConfigError(f"q_v must be a non-negative number, got {q_v!r}")
        super().__init__(RLSJacobian(self.initial(J0, v0), rho=rho, p0=p0, trace_max=trace_max, min_step=min_step), dt)
        self.p0_v = float(p0_v)
        self.q_v = float(q_v)
        self._inner.P[-1, -1] = self.p0_v

    def _fold(self, phi: np.ndarray, dx: np.ndarray) -> bool:
        if not self.q_v or self.frozen:
            return self._inner.update(phi, dx)
        P = self._inner.P
        self._inner.P = P.copy()
        self._inner.P[-1, -1] += self.q_v
        if self._inner.update(phi, dx):
            return True
        self._inner.P = P  # a refused update leaves the covariance as it was
        return False

    def reset(self, J0: np.ndarray, v0: np.ndarray | None = None) -> None:
        super().reset(J0, v0)
        self._inner.P[-1, -1] = self.p0_v

    def forget_velocity(self) -> None:
        """``v = 0`` with its prior covariance back (``P_vv = p0_v``, no correlation with the
        joint block); ``J`` and the joint block of ``P`` are kept."""
        super().forget_velocity()
        P = self._inner.P.copy()
        P[-1, :] = 0.0
        P[:, -1] = 0.0
        P[-1, -1] = self.p0_v
        self._inner.P = P

    @property
    def rho(self) -> float:
        return self._inner.rho

    @rho.setter
    def rho(self, value: float) -> None:
        if not 0.0 < value <= 1.0:
            raise ConfigError(f"forgetting factor rho must be in (0, 1], got {value}")
        self._inner.rho = float(value)

    @property
    def trace_max(self) -> float:
        return self._inner.trace_max

    @property
    def P(self) -> np.ndarray:
        """The covariance of ``Phi``'s rows, (n+1, n+1) (a copy)."""
        return self._inner.P.copy()


class DynamicBroyden(DynamicEstimator):
    """``Phi = [J | v]`` by the rank-one Broyden update with step ``alpha``
    (Piepmeier, McMurray & Lipkin's dynamic Broyden, with ``v`` estimated instead of measured):

    .. math::

        \\Phi \\leftarrow \\Phi + \\alpha (\\Delta x - \\Phi\\varphi) \\varphi^T / (\\varphi^T \\varphi)

    (:class:`~avs_viz.controller.jacobian.BroydenJacobian` on ``phi``). ``phi^T phi =
    |dtheta|^2 + dt^2`` weighs a radian like a second: while the joints move slower than
    1 rad/s (``|dtheta| < dt``) the time entry carries most of it, and most of each
    correction goes to ``v``.

    Args:
        J0, v0, dt, min_step: as :class:`DynamicRLS`.
        alpha: step, ``0 < alpha <= 1`` (default the config's ``broyden_alpha``).
    """

    def __init__(
        self,
        J0: np.ndarray,
        v0: np.ndarray | None = None,
        dt: float = ControllerConfig.dt,
        alpha: float = ControllerConfig.broyden_alpha,
        min_step: float = 1e-5,
    ):
        super().__init__(BroydenJacobian(self.initial(J0, v0), alpha=alpha, min_step=min_step), dt)

    @property
    def alpha(self) -> float:
        return self._inner.alpha

    @alpha.setter
    def alpha(self, value: float) -> None:
        if not 0.0 < value <= 1.0:
            raise ConfigError(f"Broyden step alpha must be in (0, 1], got {value}")
        self._inner.alpha = float(value)


def target_random_walk(config: ControllerConfig) -> float:
    """``q_v`` from the target-motion model the extended mode's filter uses: image
    acceleration ``ff_accel_px_s2`` [px/s^2] over one tick, against the noise of a
    difference of two measurements, ``sigma_dx^2 = 2 ff_meas_noise_px^2`` [px^2]:

    .. math:: q_v = (a T)^2 / (2 \\sigma^2)

    (200 [1/s^2] at the defaults)."""
    return (config.ff_accel_px_s2 * config.dt) ** 2 / (2.0 * config.ff_meas_noise_px**2)


def make_dynamic_estimator(
    config: ControllerConfig, J0: np.ndarray, v0: np.ndarray | None = None, q_v: float | None = None
) -> DynamicEstimator:
    """The joint estimator ``config.estimator`` names (``"rls"`` or ``"broyden"``), with the
    config's ``rho``, ``p0``, ``trace_max``, ``broyden_alpha`` and ``dt``.

    RLS: ``q_v`` defaults to :func:`target_random_walk` (the same target-motion model as the
    extended mode's feed-forward filter, so that a comparison of the two measures the
    landmarks); ``q_v = 0`` is the published update."""
    if config.estimator == "rls":
        q_v = target_random_walk(config) if q_v is None else q_v
        return DynamicRLS(J0, v0, dt=config.dt, rho=config.rho, p0=config.p0, q_v=q_v, trace_max=config.trace_max)
    if config.estimator == "broyden":
        return DynamicBroyden(J0, v0, dt=config.dt, alpha=config.broyden_alpha)
    raise ConfigError(f"unknown Jacobian estimator {config.estimator!r}; choose 'rls' or 'broyden'")


def dynamic_gauss_newton_command(
    c: ControllerConfig,
    estimator: DynamicEstimator,
    x_od: np.ndarray,
    x_o: np.ndarray,
    theta: np.ndarray,
    pending,
    theta_home: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """The dynamic Gauss-Newton step in velocity form (Piepmeier et al. 2004, adapted):

    .. math:: u = \\hat J^+ (K (x_{od} - x_{pred}) - \\hat v) + (I - \\hat J^+ \\hat J) k_n (\\theta_h - \\theta)

    This is eq. 29 with the estimated ``v`` in place of the VSTIF's target motion, so it is
    :func:`~avs_viz.controller.law.servo_command` (damped pseudo-inverse, latency
    prediction ``x_pred``, null-space term); no new law. The published step
    ``dtheta = -J^+ (f + f_t h)`` (``f = x - x_od``, ``f_t = v``) is this with ``K = 1/h``.

    Args:
        c: the settings (gain, damping, latency, null gain, dt).
        estimator: the joint estimate; its ``J`` (m, n) [px/rad] and ``v`` (m,) [px/s] are used.
        x_od, x_o: desired and measured feature, (m,) [px].
        theta: joint values, (n,) [rad].
        pending: the commands issued but not yet applied, oldest first, each (n,) [rad/s].
        theta_home: posture the null-space term pulls towards, (n,) or ``None``.

    Returns:
        ``(u, v)``: joint velocity (n,) [rad/s] before the guard, and the ``v`` fed forward.
    """
    return servo_command(c, estimator.J, x_od, x_o, theta, estimator.v, pending, theta_home)
