"""Conventional AVS: the estimate learns the whole observed image change, nothing is fed forward.

The paper's baseline (eq. 29 without its feed-forward term): the Jacobian estimate (eq. 6)
is taught :math:`\\Delta x = x_o(k) - x_o(k-1)`, which holds the target's own motion as well
as the arm's, so it is biased while the target moves; the feedback alone follows the target.
"""

from __future__ import annotations

from ...interface import Observation
from .base import FeedForward, Mode

__all__ = ["ConventionalMode"]


class ConventionalMode(Mode):
    """Conventional AVS (the paper's comparison)."""

    name = "conventional"

    def learn(self, prev: Observation, obs: Observation) -> None:
        est = self.host.estimator
        est.update(obs.theta - prev.theta, obs.x_o - prev.x_o)

    def feed_forward(self) -> FeedForward:
        return None, None
