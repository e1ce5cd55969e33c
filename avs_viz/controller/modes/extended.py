"""Extended AVS (the paper's method): the VSTIF splits the image motion (eqs. 21-27).

Per tracking tick the landmarks and the target are rectified (:mod:`..stereo`), the
transition fitted to the landmarks qualified as stationary (:mod:`..landmarks`,
:mod:`..vstif`), the VSTIF ``x'_o(k)`` predicted (eqs. 21-25) and the observed change split
into self-motion ``dx'_o = x'_o(k) - x_o(k-1)`` (eq. 26), which teaches the Jacobian estimate
(eq. 6), and target motion ``dx'_ro = x_o(k) - x'_o(k)`` (eq. 27), which the target-motion
filter (:mod:`..target_motion`) turns into the :math:`\\dot x'_{ro}` eq. 29 feeds forward.

Additions to the published method, each a setting: the plausibility gate on the VSTIF
(``vstif_gate``), the filter's path kept on ticks without a VSTIF (``ff_fill``), the
acceleration fed forward (``ff_accel``), the velocity weighed by its uncertainty
(``ff_shrink``), the target motion weighed by how well it predicts (``ff_weigh``,
:mod:`..ff_weight`). With too few landmarks for the configured model the paper's 3x3 model
stands in and the estimate is not taught; with fewer than 3 there is no VSTIF.
"""

from __future__ import annotations

import math

import numpy as np

from ...interface import Observation
from ..ff_weight import FeedForwardWeight, lead_ticks
from ..law import AHEAD_FF
from ..vstif import VSTIFSplit, split_rectified
from .base import FeedForward, Mode, ModeHost

__all__ = ["ExtendedMode"]


class ExtendedMode(Mode):
    """Extended AVS: estimator fed the VSTIF's self-motion, the target's motion fed forward."""

    name = "extended"
    needs_rectifier = True

    #: ticks the target-motion estimate is kept without a VSTIF before it is dropped (ff_fill off)
    COAST_TICKS = 15

    def __init__(self, host: ModeHost):
        super().__init__(host)
        self.coast = 0  # ticks in a row without a VSTIF
        self.fallback = False  # the last fit used the paper's model in place of the configured one
        #: ``(obs, q, ok, rectifier)``: the last observation rectified, kept for the next tick's ``prev``
        self.rect_cache: tuple | None = None
        #: the filter's velocity variance that :meth:`v_ff` last weighed, and its result (a
        #: tick's feed-forward is the next tick's gate's expectation, on the same filter state)
        self._v_ff_of: np.ndarray | None = None
        self._v_ff: np.ndarray | None = None
        #: the feed-forward's weight by its predictive skill (``ff_weigh``), built on first use
        self.weight: FeedForwardWeight | None = None

    # ------------------------------------------------------------------ one tick
    def learn(self, prev: Observation, obs: Observation) -> None:
        host = self.host
        c, est, status = host.config, host.estimator, host.status
        x_o = obs.x_o
        dtheta = obs.theta - prev.theta
        split = self.split(prev, obs)
        if c.vstif_gate:
            # judged against the observed change less the target motion the filter expects, not
            # against J dtheta: a Jacobian gone wrong would reject the VSTIFs that correct it
            # (ff_fill keeps the filter taught on rejected ticks; without it, J dtheta)
            if c.ff_fill:
                expected = x_o - prev.x_o - self.v_ff() * (obs.t - prev.t)
            else:
                expected = est.J @ dtheta
            if split is not None and not self.plausible(split, expected):
                status.notice = (
                    f"VSTIF from {status.landmarks_used} usable landmarks implausible (geometry too "
                    f"weak): Jacobian frozen this tick, {self._no_vstif_ff}"
                )
                split = None
        if split is not None:
            if not self.fallback:  # a weaker stand-in model does not teach the estimator
                est.update(dtheta, split.dx_self_epipolar)
            status.x_prime = split.x_prime.copy()
            status.fit_residual_px = split.fit_residual_px
            host.filter.update(split.dx_target)
            self._observed(split.dx_target, obs.t - prev.t)
            self.coast = 0
            return
        # no VSTIF: measure the target's motion by the Jacobian (ff_fill), or coast on the
        # last estimate for a moment, then drop it
        self.coast += 1
        if c.ff_fill:
            # the target's motion by the Jacobian as taught so far: the filter's path keeps this
            # tick's motion, and the noise of x_o(k) still cancels in it against the next tick's
            # split (eq. 27 carries x_o(k) into x'_o(k+1))
            dx_target = x_o - prev.x_o - est.J @ dtheta
            host.filter.update(dx_target)
            self._observed(dx_target, obs.t - prev.t)
        elif self.coast > self.COAST_TICKS:
            host.filter.reset()
        if not status.notice:
            status.notice = f"fewer than 3 usable landmarks: no VSTIF, Jacobian frozen this tick, {self._no_vstif_ff}"

    def feed_forward(self) -> FeedForward:
        c = self.host.config
        a_ro = getattr(self.host.filter, "acceleration", None) if c.ff_accel else None
        v_ro = self.v_ff()
        if not c.ff_weigh:
            return v_ro, a_ro
        # the unweighed model's velocity where the command acts, as the law feeds it forward
        # (controller.law.servo_command), judged when it is due; then the model weighed
        weight = self._weight()
        if c.drive_id:
            horizon = self.host.drive.ahead()[1]
            h = horizon + AHEAD_FF * c.dt
            pred = v_ro if a_ro is None else v_ro + a_ro * h
        else:
            horizon, pred = c.latency_ticks * c.dt, v_ro
        alpha = weight.alpha
        weight.issue(pred, lead_ticks(horizon, c.dt))
        return alpha * v_ro, None if a_ro is None else alpha * a_ro

    def target_lost(self) -> None:
        if self.weight is not None:
            self.weight.reset()

    def _weight(self) -> FeedForwardWeight:
        if self.weight is None:
            c = self.host.config
            self.weight = FeedForwardWeight(len(self.host.filter.velocity), c.ff_weigh_window, c.ff_weigh_span)
        return self.weight

    def _observed(self, dx_target: np.ndarray, dt: float) -> None:
        """This tick's target motion as measured (``ff_weigh``): judge the predictions due."""
        if self.host.config.ff_weigh and dt > 0:
            weight = self._weight()
            restarted = getattr(self.host.filter, "restarted", None)
            if restarted is not None and restarted.any():
                weight.manoeuvre(restarted)
            weight.observe(dx_target / dt)

    def v_ff(self) -> np.ndarray:
        """The target's image velocity to feed forward [px/s], (m,): the filter's estimate ``v``,
        with ``ff_shrink`` weighed by what the filter knows of it, per coordinate
        :math:`v \\, v^2 / (v^2 + \\sigma_v^2)` (:math:`\\sigma_v^2` the IMM's velocity variance; the
        Wiener weight of a signal of power :math:`v^2` in noise :math:`\\sigma_v^2`): a velocity
        the filter is sure of is fed forward whole, one of the size of its noise mostly not."""
        filt = self.host.filter
        var = getattr(filt, "velocity_variance", None)
        if not self.host.config.ff_shrink or var is None:
            return filt.velocity
        if var is self._v_ff_of:  # the filter's state of last time (a new array with each update)
            return self._v_ff
        v = filt.velocity
        v2 = v * v
        w = np.divide(v2, v2 + var, out=np.zeros_like(v2), where=v2 > 0)  # 0 where v = 0
        self._v_ff_of, self._v_ff = var, v * w
        return self._v_ff

    @property
    def _no_vstif_ff(self) -> str:
        """What a tick without a VSTIF feeds forward, for its notice."""
        return "the target's motion by the Jacobian" if self.host.config.ff_fill else "coasting on the target's motion"

    @staticmethod
    def plausible(split: VSTIFSplit, dx_expected: np.ndarray) -> bool:
        """Does the VSTIF's self-motion agree, loosely, with the self-motion expected otherwise
        (``vstif_gate``): within 5 px plus half the expected motion?"""
        expected = dx_expected.tolist()
        miss = math.dist(split.dx_self_epipolar.tolist(), expected)
        return math.isfinite(miss) and miss <= 5.0 + 0.5 * math.hypot(*expected)

    # ------------------------------------------------------------------ the VSTIF
    def rectified(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        """Rectified landmarks and target of ``obs``, (L+1, 3) (target last), and which rows
        are usable, (L+1,): tracked and finite (the target's row always: the caller checks
        it). Each observation is rectified once per rectification: this tick's result is kept
        for the next tick's ``prev``."""
        rect = self.host.rectifier
        cached = self.rect_cache
        if cached is not None and cached[0] is obs and cached[3] is rect:
            return cached[1], cached[2]
        px = np.empty((len(obs.landmarks_ok) + 1, 4))  # [x_l, y_l, x_r, y_r]: landmarks, then the target
        px[:-1, :2] = obs.landmarks_left
        px[:-1, 2:] = obs.landmarks_right
        px[-1] = obs.x_o
        q = rect.xyd(px)  # a NaN pixel, or one sent to infinity, gives a non-finite row
        ok = np.isfinite(q).all(axis=1)
        ok[:-1] &= obs.landmarks_ok
        ok[-1] = True
        self.rect_cache = (obs, q, ok, rect)
        return q, ok

    def split(self, prev: Observation, obs: Observation) -> VSTIFSplit | None:
        """The VSTIF split (eqs. 24-27) with the landmarks qualified as references
        (:mod:`~avs_viz.controller.landmarks`); ``None`` without a usable fit.

        With too few landmarks for the configured model the ``paper`` model (3) stands in
        (:attr:`fallback`: the estimator is not taught); with fewer than 3 there is no VSTIF.
        Per tick this is one rectification (the previous observation's is kept) and one
        transition fit, more only when a landmark is left out or judged.
        """
        host = self.host
        c, status, landmarks = host.config, host.status, host.landmarks
        q_prev, ok_prev = self.rectified(prev)
        q_obs, ok_obs = self.rectified(obs)
        fit = landmarks.fit(q_prev, ok_prev, q_obs, ok_obs, c.model, c.landmark_gate_px)
        self.fallback = fit.model != c.model
        if fit.too_few:
            status.landmarks_used = fit.n_usable
            return None
        if self.fallback:
            status.notice = (
                f"only {fit.n_usable} usable landmarks: the {c.model} model falls back to the paper's "
                "3x3 model, Jacobian frozen"
            )
        if fit.target_pred is None:
            return None
        split = split_rectified(host.rectifier, fit.target_pred, q_prev[-1], prev.x_o, obs.x_o, fit.residual_px)
        status.landmarks_used = fit.n_kept
        status.inliers = fit.kept
        status.rejected = landmarks.rejected.copy()
        if not status.notice and landmarks.rejected.any():
            ids = np.flatnonzero(landmarks.rejected)
            status.notice = f"landmark{'s' if len(ids) > 1 else ''} {', '.join(map(str, ids))} rejected: not stationary"
        return split
