"""The control law of eq. 29 and its damped pseudo-inverse.

.. math:: u = \\hat J^+ K (x_{od} - x_o) - \\hat J^+ \\dot x'_{ro}

feedback of the image error at the gain ``K`` plus the feed-forward of the target's own image
motion (:math:`\\dot x'_{ro} = \\Delta x'_{ro} / T`, eq. 27 over one period, or its filtered
velocity). Here ``J^+`` is damped (:func:`damped_pinv`), the feature is predicted across the
latency, and a bounded pull towards the start posture acts in the null space of ``J``
(:func:`servo_command`). Every mode's command is this law: conventional AVS without the
feed-forward, extended AVS with the VSTIF's target motion, dynamic Broyden with its estimated
``v``.
"""

from __future__ import annotations

import math

import numpy as np

from .config import ControllerConfig

__all__ = ["AHEAD_FF", "damped_pinv", "servo_command"]

#: with the identified drive and an acceleration, the velocity fed forward is the target's at
#: ``H + AHEAD_FF T``: the middle of the period over which the new command acts
AHEAD_FF = 0.5


def servo_command(
    c: ControllerConfig,
    J: np.ndarray,
    x_od: np.ndarray,
    x_o: np.ndarray,
    theta: np.ndarray,
    v_ro: np.ndarray | None,
    pending,
    theta_home: np.ndarray | None,
    ahead: tuple[np.ndarray, float] | None = None,
    a_ro: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The control law of eq. 29 with latency prediction and a null-space posture term.

    .. math:: u = \\hat J^+ (K (x_{od} - x_{pred}) - \\dot x'_{ro}) + (I - \\hat J^+ \\hat J) w, \\quad
              w = k_n (\\theta_h - \\theta) \\min(1, w_{max} / \\|k_n (\\theta_h - \\theta)\\|_\\infty)

    where :math:`x_{pred} = x_o + \\sum_i \\hat J u_i T + N T \\dot x'_{ro}` is the feature
    predicted to the moment the command takes effect (``u_i`` the ``N`` commands in flight,
    ``N`` = latency ticks), ``K = gain * I``, :math:`\\hat J^+` the damped pseudo-inverse
    (:func:`damped_pinv`) and the posture pull ``w`` bounded to ``w_max = null_speed_max``.
    With the drive identified (``ahead``, :class:`~.predictor.DriveModel`) the told pipeline
    gives way to what the controller measured:
    :math:`x_{pred} = x_o + \\hat J \\Delta\\theta_{ahead} + H \\dot x'_{ro}`, the joint motion
    still to come from the commands in flight and the mean delay ``H`` of the new command's effect;
    a target acceleration :math:`\\ddot x'_{ro}` (``a_ro``) then adds
    :math:`\\ddot x'_{ro} H^2 / 2` to the prediction and :math:`\\ddot x'_{ro} (H + T/2)` to the
    velocity fed forward (:data:`AHEAD_FF`).

    Args:
        c: the settings (gain, damping, latency, null gain, dt).
        J: Jacobian estimate, (m, n) [px/rad].
        x_od, x_o: desired and measured feature, (m,) [px].
        theta: joint values, (n,) [rad].
        v_ro: target image velocity [px/s] to feed forward, (m,); ``None`` for conventional AVS.
        pending: the commands issued but not yet applied, oldest first, each (n,) [rad/s].
        theta_home: posture the null-space term pulls towards, (n,) or ``None``.
        ahead: ``(Delta theta_ahead (n,) [rad], H [s])`` from the identified drive, or ``None``:
            the told pipeline (``pending`` and ``latency_ticks``).
        a_ro: target image acceleration [px/s^2] to feed forward, (m,), or ``None``; used with
            ``ahead`` only.

    Returns:
        ``(u, v_ro)``: joint velocity (n,) [rad/s] before clamping, and the feed-forward used.
    """
    J = _float(J)
    m, n = J.shape
    v = np.zeros(m) if v_ro is None else np.array(v_ro, dtype=float)
    x_od, x_o, theta = _float(x_od), _float(x_o), _float(theta)
    home = None if theta_home is None else _float(theta_home)
    home_ok = home is None or home.shape == (n,)
    if not (x_od.shape == x_o.shape == v.shape == (m,) and theta.shape == (n,) and home_ok):
        raise ValueError(
            f"servo_command: J {J.shape} needs x_od, x_o, v_ro ({m},) and theta, theta_home ({n},); got "
            f"{x_od.shape}, {x_o.shape}, {v.shape}, {theta.shape}, {None if home is None else home.shape}"
        )
    x_pred = x_o
    if ahead is not None:
        dtheta_ahead, horizon = ahead
        x_pred = x_o + J @ dtheta_ahead + v * horizon
        if a_ro is not None:
            a = _float(a_ro)
            x_pred = x_pred + a * (0.5 * horizon * horizon)
            v = v + a * (horizon + AHEAD_FF * c.dt)
    elif c.latency_ticks > 0:
        in_flight = sum(pending, np.zeros(n))  # sum of the commands in flight, (n,) [rad/s]
        x_pred = x_o + J @ in_flight * c.dt + v * (c.latency_ticks * c.dt)
    J_pinv = damped_pinv(J, c.damping)  # (n, m)
    u = J_pinv @ (c.gain * (x_od - x_pred) - v)
    if c.null_gain > 0 and home is not None:
        w = c.null_gain * (home - theta)  # (n,)
        w_max = float(np.abs(w).max())
        if w_max > c.null_speed_max:  # a far posture is pulled back at a bounded speed
            w *= c.null_speed_max / w_max
        u += w - J_pinv @ (J @ w)  # (I - J^+ J) w
    return u, v


def _float(a) -> np.ndarray:
    """``a`` as a float64 array (itself when it is one already)."""
    return a if type(a) is np.ndarray and a.dtype == np.float64 else np.asarray(a, dtype=float)


def damped_pinv(J: np.ndarray, damping: float) -> np.ndarray:
    """Selectively damped pseudo-inverse of ``J`` (m, n) -> (n, m).

    With the SVD :math:`J = \\sum_i \\sigma_i u_i v_i^T` and :math:`\\epsilon = \\mathrm{damping} \\,
    \\sigma_{max}`:

    .. math::

        J^+ = \\sum_i g_i \\, v_i u_i^T, \\quad
        g_i = \\begin{cases} 1/\\sigma_i & \\sigma_i \\ge \\epsilon \\\\
                            \\sigma_i / \\epsilon^2 & \\sigma_i < \\epsilon \\end{cases}

    Singular values at or above ``eps`` are inverted exactly; below it the gain
    ``sigma / (sigma^2 + lambda^2)`` with ``lambda^2 = eps^2 - sigma^2`` falls linearly to
    zero, continuous at ``eps``. Well-conditioned directions keep their exact inverse (the
    feed-forward is not attenuated there); weak ones (the depth direction of a 10 cm stereo
    baseline, the near-duplicate rows ``y1 ~ y2``) are suppressed instead of amplifying
    noise. A singular value below ``1e-15 sigma_max`` (rounding) is a null direction: gain 0.

    For ``m <= n`` and ``damping >= 1e-4`` the same from the ``m x m`` eigendecomposition
    ``J J^T = U diag(sigma^2) U^T``: :math:`J^+ = J^T U \\, \\mathrm{diag}(1 / \\max(\\sigma^2,
    \\epsilon^2)) \\, U^T`, a third of the SVD's cost. Squaring loses nothing that is kept:
    the eigenvalues carry an absolute error of ~1e-16 sigma_max^2, and every kept one is
    at least ``eps^2`` >= 1e-8 sigma_max^2. Where ``J J^T`` would over- or underflow
    (entries beyond ~1e140 or below ~1e-140) the SVD is used. A zero or non-finite ``J``
    gives zeros.
    """
    J = np.asarray(J, dtype=float)
    if J.ndim != 2:
        raise ValueError(f"damped_pinv expects a 2-D matrix, got shape {J.shape}")
    m, n = J.shape
    J_max = float(np.abs(J).max(initial=0.0))
    if not 0.0 < J_max < math.inf:  # zero, empty or not finite (NaN compares false)
        return np.zeros((n, m))
    if damping >= 1e-4 and m <= n and 1e-140 < J_max < 1e140:
        lam, U = np.linalg.eigh(J @ J.T)  # ascending sigma^2
        return J.T @ ((U / np.maximum(lam, damping * damping * lam[-1])) @ U.T)
    U, sigma, Vt = np.linalg.svd(J, full_matrices=False)
    eps = damping * sigma[0]
    gain = np.zeros_like(sigma)
    live = sigma > 1e-15 * sigma[0]
    gain[live] = 1.0 / sigma[live]
    weak = live & (sigma < eps)
    gain[weak] = sigma[weak] / eps / eps  # (eps * eps would underflow for a tiny J)
    return (Vt.T * gain) @ U.T
