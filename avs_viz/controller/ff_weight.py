"""The feed-forward weighed online by how well it predicts the target's motion (``ff_weigh``).

Eq. 29 feeds forward the target's image velocity as the motion model (:mod:`.target_motion`)
extrapolates it to the period over which the new command acts, ``H + T/2`` ahead of the
image. On a path whose image velocity turns within that horizon (the eight's lobes, the
random path's harmonics: centripetal acceleration all the time) the extrapolation is worse
than none, and a feed-forward of pure noise (the depth path: the target barely moves in the
image, the VSTIF's disparity noise does) only disturbs. Measured (paper plant, geometric,
1050 mm/s, dev seed 100): the rms error of the velocity fed forward against the target's
true image velocity when it acts, against that of feeding nothing forward, is 473 / 337 px/s
on the eight, 377 / 304 on the random path, 21 / 10 on depth, but 87 / 258 on the line.

So each prediction is judged, once its time has come, against the target motion the VSTIF
observes then (eq. 27, :math:`o = \\Delta x'_{ro} / T`), and the feed-forward is shrunk per
feature coordinate ``i`` by the least-squares weight of the recent predictions ``p`` on the
observations ``o``. What the loop integrates is the target's displacement, so a judgement
compares the displacements over the last ``S`` judged ticks (``span``),
:math:`P_k = \\sum_{l=k-S+1}^{k} p_l`, :math:`O_k = \\sum_{l=k-S+1}^{k} o_l` (one tick's
velocity would count the filter's tick-to-tick noise, which the loop averages out, as a
miss), over an exponentially fading window of ``W`` judgements:

.. math::

    \\alpha_i = \\mathrm{clip}\\Big(\\frac{\\sum_k \\lambda^{K-k} P_{k,i} \\, O_{k,i} + c}
                                  {\\sum_k \\lambda^{K-k} P_{k,i}^2 + c}, \\; 0, \\; 1\\Big),
    \\qquad \\lambda = 1 - 1 / W

(``c``: a prior of one tick at ``PRIOR_PX_S``, fading like the rest, that starts ``alpha``
at 1: the model is trusted until it has been judged). ``alpha`` follows this target with the
window's own time constant, :math:`\\alpha \\leftarrow \\alpha + (\\alpha^* - \\alpha) / W` per
judgement: without that, the first reversal of a run the filter does not restart on (render
vision, paper plant, Table 1's line at 900 mm/s, seed 0) swung it to 0 within five ticks,
before the window held any cruise, and the error peaked at 35.6 px (10.6 unweighed). The weight minimises the window's
squared prediction error :math:`\\sum \\lambda^{K-k} (O_k - \\alpha P_k)^2` over ``alpha``;
clipped to ``[0, 1]`` it is never worse there than feeding nothing forward (``alpha = 0``)
nor than the model unweighed (``alpha = 1``). Both the velocity and the acceleration the
mode feeds forward are scaled by ``alpha``, and with them the target motion in the law's
latency prediction: it weighs the motion model as a whole, judged on the unweighed model's
predictions (so a weight at 0 recovers when the model does).

A step of velocity no model predicts (an instant reversal: the filter restarts,
:attr:`~.target_motion.IMMTargetFilter.restarted`) is not held against the model: the
predictions still waiting when it happens are not judged in the coordinates it restarted.
Without this the line of Table 1 (instant reversals every 20 ticks at 900 mm/s, each missed
by the ``j`` predictions in flight) weighs its feed-forward 0.8 on the cruise too, and its
error grows by a fifth.

A prediction issued at tick ``k`` is meant for the middle of the command's effect,
``t_k + H + T/2``; the observation of tick ``k + j`` is the mean velocity over
``[t_{k+j-1}, t_{k+j}]``, centred at ``t_k + (j - 1/2) T``: so ``j = round(H / T + 1)``.
"""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["FeedForwardWeight", "lead_ticks"]


def lead_ticks(horizon_s: float, dt: float) -> int:
    """Ticks ``j`` after its image at which a prediction for ``t + H + T/2`` is observed,
    ``round(H / T + 1)``, at least 1."""
    return max(1, int(round(horizon_s / dt + 1.0)))


class FeedForwardWeight:
    """Per-coordinate shrinkage ``alpha`` (m,) of the feed-forward by its predictive skill.

    Args:
        m: number of feature coordinates.
        window_ticks: ``W``, the fading window of the judgement [judged ticks].
        span: ``S``, the judged ticks each judgement sums (the displacement compared).
    """

    #: the prior: one tick's prediction and observation of this speed [px/s], agreeing
    PRIOR_PX_S = 10.0
    #: the longest lead a prediction waits for its observation [ticks]
    MAX_LEAD = 30

    def __init__(self, m: int, window_ticks: float, span: int = 1):
        self.m = m
        self.span = int(span)
        self.lam = 1.0 - 1.0 / float(window_ticks)
        self.reset()

    def reset(self) -> None:
        """Forget the judgement and the predictions waiting: ``alpha`` back to 1."""
        c = self.PRIOR_PX_S**2
        self._po = np.full(self.m, c)  # (m,) faded sum of p o [(px/s)^2]
        self._pp = np.full(self.m, c)  # (m,) faded sum of p^2 [(px/s)^2]
        #: (tick due, prediction (m,) [px/s], its coordinates voided by a manoeuvre (m,))
        self._due: deque[tuple[int, np.ndarray, np.ndarray]] = deque()
        self._tick = 0
        self._pairs: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.span)
        self._p_sum = np.zeros(self.m)  # (m,) the predictions of the span summed [px/s]
        self._o_sum = np.zeros(self.m)  # (m,) the observations of the span summed [px/s]
        self.alpha = np.ones(self.m)

    def observe(self, velocity: np.ndarray) -> np.ndarray:
        """This tick's observed target image velocity, (m,) [px/s] (called before this tick's
        :meth:`issue`): judges every prediction due now; returns ``alpha``. A tick without an
        observation (no call) leaves its predictions unjudged."""
        o = np.asarray(velocity, dtype=float)
        for due, p, void in self._due:
            if due == self._tick:
                pair = (np.where(void, 0.0, p), np.where(void, 0.0, o))
                if len(self._pairs) == self.span:  # the oldest pair leaves the span
                    old_p, old_o = self._pairs[0]
                    self._p_sum, self._o_sum = self._p_sum - old_p, self._o_sum - old_o
                self._pairs.append(pair)
                self._p_sum = self._p_sum + pair[0]  # P_k: the displacement predicted over the span
                self._o_sum = self._o_sum + pair[1]  # O_k: the displacement observed
                self._po = self.lam * self._po + self._p_sum * self._o_sum
                self._pp = self.lam * self._pp + self._p_sum * self._p_sum
        # the least-squares weight, followed with the window's own time constant: a few
        # judgements (a first reversal the filter did not restart on) cannot swing it at once
        target = np.clip(self._po / self._pp, 0.0, 1.0)
        alpha = self.alpha + (1.0 - self.lam) * (target - self.alpha)
        self.alpha = alpha
        return self.alpha

    def manoeuvre(self, coordinates: np.ndarray) -> None:
        """The motion model restarted these coordinates (m,) bool this tick, on a step of
        velocity no model predicts (an instant reversal): the predictions issued before it,
        still waiting, are not judged there (their miss says nothing of the model's skill)."""
        for _, _, void in self._due:
            void |= coordinates

    def issue(self, prediction: np.ndarray, lead: int) -> None:
        """The unweighed model's velocity for this tick's command, (m,) [px/s], to be judged
        ``lead`` ticks from now (:func:`lead_ticks`); the tick ends."""
        lead = min(max(int(lead), 1), self.MAX_LEAD)
        due = self._due
        while due and due[0][0] <= self._tick:  # judged now, or past and never observed
            due.popleft()
        due.append((self._tick + lead, np.array(prediction, dtype=float), np.zeros(self.m, dtype=bool)))
        self._tick += 1
