"""Dynamic Broyden: ``[J | v]`` estimated from the whole observed change, ``v`` fed forward.

The landmark-free rival of the VSTIF (Piepmeier et al., :mod:`avs_viz.controller.dynamic_broyden`):
no landmarks, no rectification. The joint estimate is taught
:math:`\\Delta x = J \\Delta\\theta + v \\Delta t` with the time between the two observations,
and its ``v`` is eq. 29's :math:`\\dot x'_{ro}`, predicted across the latency as extended mode
does with its filter's velocity. Everything else (latency prediction, damping, null-space
term, guard, the target-lost path) is shared, so a comparison with extended mode measures
the landmarks.
"""

from __future__ import annotations

import numpy as np

from ...interface import Observation
from ..config import ControllerConfig
from ..dynamic_broyden import DynamicEstimator, make_dynamic_estimator
from .base import FeedForward, Mode

__all__ = ["DynamicBroydenMode"]


class DynamicBroydenMode(Mode):
    """Dynamic Broyden / Gauss-Newton with the target's image velocity estimated."""

    name = "dynamic-broyden"
    estimate = "J|v"

    def make_estimator(self, config: ControllerConfig, J0: np.ndarray) -> DynamicEstimator:
        """``[J0 | 0]``: the exploration's Jacobian, the target at rest."""
        return make_dynamic_estimator(config, J0)

    def begin_tick(self) -> None:
        status = self.host.status
        status.landmarks_used, status.inliers, status.rejected = 0, None, None
        status.fit_residual_px = float("nan")

    def target_lost(self) -> None:
        est = self.host.estimator
        est.forget_velocity()
        self.host.status.v_target = est.v

    def learn(self, prev: Observation, obs: Observation) -> None:
        est = self.host.estimator
        est.update(obs.theta - prev.theta, obs.x_o - prev.x_o, obs.t - prev.t)  # dx = J dtheta + v dt

    def feed_forward(self) -> FeedForward:
        return self.host.estimator.v, None
