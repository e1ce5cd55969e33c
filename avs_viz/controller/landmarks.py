"""Landmark qualification: which landmarks may serve as stationary references (paper Sec. 6).

Each tick the transition model is fitted to every usable landmark. While more than the
model's minimum remain, the worst one is left out if its residual exceeds the gate
(``gate_px`` or four robust standard deviations, whichever is larger) and the fit repeated:
a landmark mistracked this tick does not bend the VSTIF.

A landmark that is not stationary after all (it moves slowly) passes that gate tick by
tick, but its residual keeps pointing the same way. Each landmark's residual is averaged
over the ticks (weight ``DRIFT_ALPHA`` for the newest); the one with the largest mean, above
``DRIFT_FLOOR_PX`` and ``SUSPECT_RATIO`` times what white noise of its own running mean square
would leave in the mean (a noisy landmark's residual turns, a drifter's does not), is judged
by a fit without it (it also drags the fit, and so the others' residuals, along): it drifts
this tick when its residual there is ``DRIFT_RATIO`` times the others' median. A landmark
judged drifting on 3 of the last ``DRIFT_WINDOW`` ticks is rejected for good, unless that
would give up more than a quarter of the landmarks.

With fewer usable landmarks than the model needs the ``paper`` model (3) stands in; with
fewer than 3 there is no fit.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..errors import TransitionFitError
from .config import MIN_LANDMARKS
from .vstif import TRANSITION_MODELS, TransitionModel


@dataclass(frozen=True, eq=False)
class Qualification:
    """One tick's fit to the qualified landmarks.

    Attributes:
        model: the model fitted: the configured one, or ``"paper"`` standing in for it.
        n_usable: landmarks tracked at both ticks, finite, and not rejected.
        target_pred: the target's stationary prediction at k+1, (3,) rectified ``(x, y, d)``;
            ``None`` when there were too few landmarks or the fit failed.
        kept: (L,) the landmarks the final fit used (``None`` without a fit).
        residual_px: RMS over the kept landmarks of their fit residual [rectified px].
        n_kept: how many landmarks the final fit used (0 without a fit).
    """

    model: str
    n_usable: int
    target_pred: np.ndarray | None = None
    kept: np.ndarray | None = None
    residual_px: float = float("nan")
    n_kept: int = 0  # the landmarks ``kept`` holds

    @property
    def too_few(self) -> bool:
        """Fewer usable landmarks than even the stand-in model needs: no fit was tried."""
        return self.n_usable < MIN_LANDMARKS[self.model]


class LandmarkQualifier:
    """The landmarks' standing over the ticks (running residuals, drift judgements,
    rejections) and the qualified fit of each tick (see the module docstring).

    Args:
        n_landmarks: the number of landmarks ``L`` the observations carry.
    """

    #: weight of the newest residual in each landmark's running mean residual
    DRIFT_ALPHA = 0.3
    #: a fit without the suspect leaves it this many times the others' median residual
    DRIFT_RATIO = 4.0
    #: running mean residual [rectified px] below which no landmark is suspected
    DRIFT_FLOOR_PX = 0.3
    #: nor below this many times what white residual noise leaves in the running mean
    SUSPECT_RATIO = 1.5
    #: ticks a drift judgement counts for (3 of them reject)
    DRIFT_WINDOW = 6
    #: drift judgements within the window that reject a landmark
    DRIFT_STRIKES = 3

    def __init__(self, n_landmarks: int):
        self.n = n_landmarks
        self.rejected = np.zeros(n_landmarks, dtype=bool)  # (L,) not stationary, for good
        #: (L, 4) each landmark's running mean residual (x, y, d) [rectified px] and running mean
        #: square residual norm [rectified px^2]: one state, updated in one operation a tick
        self.resid = np.zeros((n_landmarks, 4))
        self.recent: deque[int] = deque(maxlen=self.DRIFT_WINDOW)  # the last judgements' drifters (-1: none)
        self._all = np.arange(n_landmarks)  # (L,) the landmarks' indices

    @property
    def resid_avg(self) -> np.ndarray:
        """(L, 3) running mean residual [rectified px] (a view of :attr:`resid`)."""
        return self.resid[:, :3]

    @property
    def resid_ms(self) -> np.ndarray:
        """(L,) running mean square residual norm [rectified px^2] (a view of :attr:`resid`)."""
        return self.resid[:, 3]

    @property
    def n_rejected(self) -> int:
        return int(self.rejected.sum())

    def fit(
        self, q_prev: np.ndarray, ok_prev: np.ndarray, q_obs: np.ndarray, ok_obs: np.ndarray, model: str, gate_px: float
    ) -> Qualification:
        """The transition fitted to the qualified landmarks, and the target's prediction.

        Args:
            q_prev, q_obs: rectified landmarks and target at k and k+1, (L+1, 3) each (target last).
            ok_prev, ok_obs: which rows are usable, (L+1,) each.
            model: the configured transition model.
            gate_px: the residual gate [rectified px] (``config.landmark_gate_px``).
        """
        rows = ok_prev & ok_obs
        rows[:-1] &= ~self.rejected
        rows[-1] = True
        if rows.all():  # every landmark usable (the common tick): views, no gathers
            sel, idx = slice(None), self._all
            p0, q1 = q_prev, q_obs[:-1]
        else:
            rows = np.flatnonzero(rows)  # the usable landmarks, then the target
            sel = idx = rows[:-1]  # (n,)
            p0, q1 = q_prev[rows], q_obs[idx]  # (n + 1, 3) landmarks at k, target last; (n, 3) at k+1
        n = len(q1)
        cls = TRANSITION_MODELS[model]
        if n < cls.min_landmarks:
            cls = TRANSITION_MODELS["paper"]
        min_lm = cls.min_landmarks
        if n < min_lm:
            return Qualification(cls.name, n)
        q0 = p0[:-1]
        kept = np.ones(n, dtype=bool)
        n_kept = n
        try:
            pred, err = _fit_rows(cls, q0, q1, p0, None)
            res = np.sqrt(err[:, 3])
            while n_kept > min_lm:
                # 4 sigma, sigma from the median residual norm (1.54 sigma for 3-D Gaussian residuals)
                gate = max(gate_px, 4.0 / 1.54 * statistics.median((res if n_kept == n else res[kept]).tolist()))
                worst = _first_max(res, kept, n_kept)
                if res[worst] <= gate:
                    break
                kept[worst] = False
                n_kept -= 1
                pred, err = _fit_rows(cls, q0, q1, p0, kept)
                res = np.sqrt(err[:, 3])
        except (TransitionFitError, np.linalg.LinAlgError):
            return Qualification(cls.name, n)
        # a drifter's running mean residual stands out: judge the worst suspect by a fit without it.
        # Its residual keeps its direction: its running mean stands out from what its own running
        # mean square would leave of white noise (|mean|^2 ~ alpha/(2 - alpha) ms), not just from
        # zero (under pixel noise every landmark's mean is of the noise's size)
        a = self.DRIFT_ALPHA
        state = (1 - a) * self.resid[sel] + a * err  # (n, 4): running mean residual, mean square
        self.resid[sel] = state
        avg = state[:, :3]
        norms = np.sqrt((avg * avg).sum(axis=1))  # (n,)
        drifter = -1
        worst = _first_max(norms, kept, n_kept)
        suspect2 = max(self.DRIFT_FLOOR_PX**2, self.SUSPECT_RATIO**2 * a / (2 - a) * float(state[worst, 3]))
        if float(norms[worst]) ** 2 > suspect2 and n_kept > min_lm + 1:
            without = kept.copy()
            without[worst] = False
            try:
                pred2, err2 = _fit_rows(cls, q0, q1, p0, without)
            except (TransitionFitError, np.linalg.LinAlgError):
                pass
            else:
                r2 = np.sqrt(err2[:, 3])
                if r2[worst] > max(self.DRIFT_FLOOR_PX, self.DRIFT_RATIO * statistics.median(r2[without].tolist())):
                    drifter = int(idx[worst])
                    kept, pred, res = without, pred2, r2
                    n_kept -= 1
        target_pred = pred[-1]
        if not math.isfinite(sum(target_pred.tolist())):
            return Qualification(cls.name, n)
        self.note_drifter(drifter)
        if n_kept == self.n:
            kept_all = kept
        else:
            kept_all = np.zeros(self.n, dtype=bool)
            kept_all[idx[kept]] = True
        r = (res if n_kept == n else res[kept]).tolist()
        rms = math.sqrt(math.fsum(x * x for x in r) / len(r))
        return Qualification(cls.name, n, target_pred, kept_all, rms, n_kept)

    def note_drifter(self, drifter: int) -> None:
        """Record this tick's drift judgement (``-1``: none); reject a landmark judged
        drifting on ``DRIFT_STRIKES`` of the last ``DRIFT_WINDOW`` ticks, unless that would
        give up more than a quarter of the landmarks (at least one may go)."""
        recent = self.recent
        recent.append(drifter)
        if max(recent) < 0:  # no judgement of drift within the window: nothing to count
            return
        struck = [i for i in recent if i >= 0]
        newly = [i for i in set(struck) if struck.count(i) >= self.DRIFT_STRIKES and not self.rejected[i]]
        if newly and self.n_rejected + len(newly) <= max(1, self.n // 4):
            self.rejected[newly] = True
            # the others' running residuals were measured against fits the drifter dragged
            self.resid[:] = 0.0
            recent.clear()


def _first_max(values: np.ndarray, mask: np.ndarray, n_kept: int) -> int:
    """Index of the first largest of ``values[mask]`` (``n_kept`` of them), as an index into ``values``."""
    if n_kept == len(values):
        return int(values.argmax())
    return int(np.where(mask, values, -np.inf).argmax())


def _fit_rows(
    cls: type[TransitionModel], q0: np.ndarray, q1: np.ndarray, p0: np.ndarray, rows: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``cls`` fitted to the landmarks ``rows`` (a mask over ``q0``, ``None``: all of them):
    the prediction of every row of ``p0`` (n + 1, 3) and the landmarks' signed residuals with
    their squared norms, (n, 4)."""
    pred = (cls.fit(q0, q1) if rows is None else cls.fit(q0[rows], q1[rows])).apply(p0)
    err = np.empty((len(q1), 4))
    signed = np.subtract(pred[:-1], q1, out=err[:, :3])
    err[:, 3] = (signed * signed).sum(axis=1)
    return pred, err
