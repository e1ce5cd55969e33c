"""The initial exploration: small joint moves give ``J0`` (METHOD Sec. 5).

Each cycle moves every joint by ``+explore_step`` and back (:func:`.jacobian.exploration_moves`),
then lets the pipeline flush. The target being still, every pose seen is
``x_o = x_0 + J (theta - theta_0) + noise``, so ``J0`` is the least-squares fit of the poses'
deviations from their mean (:func:`.jacobian.jacobian_from_exploration`): each image's noise
enters once, where the changes from tick to tick would carry it twice, and a lagging drive
would make them small.

Until the Jacobian is known (``explore_until_known``, an addition to the published method):
after ``explore_cycles`` cycles, while the fit's relative standard error exceeds
``explore_rel_se``, another cycle with steps twice as long, each held for
:data:`EXPLORE_DWELL` ticks (a lagging or acceleration-bound drive reaches the pose, and the
pose is seen more than once), up to ``explore_max_cycles`` cycles in all.

A target that does not wait (``explore_target_motion``, an addition to the published method):
a target that moves during the exploration adds its own image motion to every pose,
``x_o(t) = x_0 + J (theta - theta_0) + s(t) + noise``, and a fit without ``s`` books what of
``s`` it can to the joints (a 1050 mm/s line: ``J0`` off by 320 % and the relative standard
error above 10 % for the whole 10 s the exploration may last). The designed moves alternate
from tick to tick (a dither) while ``s`` is smooth in time, so
:func:`jacobian_with_target_motion` fits ``J`` and ``s`` together, ``s`` a cubic spline in
time per feature coordinate with knots :data:`TARGET_KNOT_S` apart, each pose's equation
once; the relative standard error is then ``J``'s alone, ``s``'s share of the data taken out.
``s`` is kept only where the data show it (an F test of the spline against a constant at
:data:`TARGET_MOTION_ALPHA`) and it leaves ``J`` better known: a target that waits gives the
fit without it, as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import interpolate, stats

from ..interface import Observation
from .config import ControllerConfig
from .jacobian import exploration_moves, jacobian_from_exploration

__all__ = [
    "EXPLORE_DWELL",
    "TARGET_KNOT_S",
    "TARGET_MOTION_ALPHA",
    "Exploration",
    "ExplorationTick",
    "jacobian_with_target_motion",
    "longest_exploration_ticks",
    "spline_basis",
]

#: ticks each step of an exploration cycle past ``explore_cycles`` is held
EXPLORE_DWELL = 2
#: knot spacing of the target's own image motion in the exploration's fit [s]: the target's
#: path is a cubic between knots, the joints' dither (a move every tick or every third) is not.
#: Chosen on the dev split (moving-start-dev, seeds 100-105, the poses refitted offline):
#: 0.25 s ended the 2 px explorations after 174 ticks on average at 450 mm/s (0.4 s: 211;
#: 0.15 s: 256, the spline taking the held steps; 0.6 s: 301, the reversals left in the residual)
TARGET_KNOT_S = 0.25
#: the F test's level for keeping the target's motion in the fit (the chance that a target that
#: waits is given one)
TARGET_MOTION_ALPHA = 0.01


@dataclass
class ExplorationTick:
    """One tick of the exploration: the command ``u`` (n,) [rad/s]; a ``notice`` to show
    (``None``: leave the shown one); at the end ``J0`` (m, n) [px/rad] and its relative
    standard error ``rel_se``; ``failed`` when the target was not seen enough to fit ``J0``."""

    u: np.ndarray
    notice: str | None = None
    J0: np.ndarray | None = None
    rel_se: float = math.nan
    failed: bool = False


class Exploration:
    """The exploration of an ``n``-joint arm seen as an ``m``-coordinate feature, from its start.

    Args:
        n: joints.
        m: feature coordinates (4: ``[x1, y1, x2, y2]``).
        c: the settings (``explore_step``, ``explore_cycles``).
    """

    def __init__(self, n: int, m: int, c: ControllerConfig):
        self.n, self.m = n, m
        self.moves = np.tile(exploration_moves(n, c.explore_step), (c.explore_cycles, 1))  # (k, n) [rad]
        self.move_i = self.flush = 0  # the next move; flush ticks done after the moves
        self.cycles = c.explore_cycles  # cycles planned so far
        self.data: list[tuple[np.ndarray, np.ndarray, float]] = []  # (theta, x_o, t) of every pose seen

    def step(self, obs: Observation, c: ControllerConfig) -> ExplorationTick:
        """Take in ``obs`` and give this tick's move; the last tick fits ``J0``."""
        if obs.target_ok and np.isfinite(obs.x_o).all():
            self.data.append((obs.theta.copy(), obs.x_o.copy(), float(obs.t)))
        if self.move_i < len(self.moves):
            self.move_i += 1
            return ExplorationTick(self.moves[self.move_i - 1] / c.dt)
        if self.flush < c.latency_ticks + 2:
            self.flush += 1
            return ExplorationTick(np.zeros(self.n))  # let the pipeline flush
        th = np.array([t for t, _, _ in self.data]).reshape(-1, self.n)
        xs = np.array([x for _, x, _ in self.data]).reshape(-1, self.m)
        ts = np.array([t for _, _, t in self.data])
        J0 = None
        if len(th) > self.n:
            try:
                if c.explore_target_motion:
                    J0, rel_se, _ = jacobian_with_target_motion(th, xs, ts)
                else:
                    J0, rel_se = jacobian_from_exploration(th - th.mean(axis=0), xs - xs.mean(axis=0), with_error=True)
            except ValueError:
                J0 = None
        if J0 is None:
            return ExplorationTick(np.zeros(self.n), failed=True)
        if c.explore_until_known and rel_se > c.explore_rel_se and self.cycles < c.explore_max_cycles:
            more = exploration_moves(self.n, 2.0 * c.explore_step, hold=EXPLORE_DWELL)
            self.moves = np.vstack([self.moves, more])
            self.cycles += 1
            self.flush = 0
            self.move_i += 1
            return ExplorationTick(
                more[0] / c.dt, notice=f"exploring on: the Jacobian's relative standard error is {rel_se:.2f}"
            )
        notice = (
            f"exploration ended after {self.cycles} cycles with the Jacobian's relative standard error at "
            f"{rel_se:.2f} (asked: {c.explore_rel_se:g})"
            if rel_se > c.explore_rel_se
            else ""
        )
        return ExplorationTick(np.zeros(self.n), notice=notice, J0=J0, rel_se=rel_se)


def spline_basis(ts: np.ndarray, knot_s: float) -> np.ndarray:
    """Uniform cubic B-splines over the times ``ts`` (k,) [s], knots ``knot_s`` apart from
    ``min(ts)``: (k, p), ``p = ceil(span / knot_s) + 3`` columns (SciPy's
    ``BSpline.design_matrix``). Their span holds every cubic on each knot interval, joined with
    continuous slope and curvature, constants included (the columns sum to 1)."""
    ts = np.asarray(ts, dtype=float)
    t0 = float(ts.min())
    intervals = max(1, math.ceil((float(ts.max()) - t0) / knot_s - 1e-9))
    knots = t0 + knot_s * np.arange(-3, intervals + 4)  # p + 4 knots, the base interval [t0, t0 + span]
    return interpolate.BSpline.design_matrix(ts, knots, 3, extrapolate=True).toarray()


def jacobian_with_target_motion(
    thetas: np.ndarray,
    xs: np.ndarray,
    ts: np.ndarray,
    knot_s: float = TARGET_KNOT_S,
    alpha: float = TARGET_MOTION_ALPHA,
) -> tuple[np.ndarray, float, bool]:
    """The Jacobian from the exploration's poses, the target's own image motion beside it.

    Every pose seen, joints ``theta_i`` (n,), feature ``x_i`` (m,) at ``t_i``, is one equation
    ``x_i = J (theta_i - mean theta) + s(t_i) + e_i``, ``s`` a cubic spline in time per feature
    coordinate (:func:`spline_basis`, knots ``knot_s`` apart): one least-squares fit
    (``numpy.linalg.lstsq``) of ``[theta - mean theta | B(t)]`` for ``J`` and the spline's
    coefficients together. The joints' moves alternate tick by tick, the target's motion is
    smooth: the spline takes the target's motion and little of the moves. The relative standard
    error is ``J``'s alone, :math:`\\sqrt{\\sum_i \\hat\\sigma_i^2 \\, \\mathrm{tr}(C_{JJ})} / \\|J\\|_F`,
    ``C_JJ`` the joints' block of the fit's ``(A^T A)^{-1}``, the residual variances with the
    spline's parameters taken from the degrees of freedom.

    The spline is kept only when it explains significantly more than a constant (an F test
    pooled over the coordinates, their noise taken alike, at level ``alpha``) and ``J``'s
    relative standard error with it is below the one without: otherwise, or with too few poses
    for it, the target is taken as still (:func:`.jacobian.jacobian_from_exploration`, the fit
    of the poses' deviations from their mean). The second condition keeps a tracker's slowly
    varying error (render vision's templates) from lengthening a waiting target's exploration;
    a moving target's motion, left in the residual, makes the fit without it the less certain.

    Args:
        thetas: (k, n) joint values [rad]; xs: (k, m) features [px]; ts: (k,) times [s].

    Returns:
        ``(J (m, n), relative standard error, whether the target's motion was kept)``.

    Raises:
        ValueError: as :func:`.jacobian.jacobian_from_exploration`.
    """
    thetas = np.asarray(thetas, dtype=float)
    xs = np.asarray(xs, dtype=float)
    ts = np.asarray(ts, dtype=float)
    D = thetas - thetas.mean(axis=0)
    J_still, se_still = jacobian_from_exploration(D, xs - xs.mean(axis=0), with_error=True)
    k, n = D.shape
    if len(ts) != k or not np.isfinite(ts).all():
        raise ValueError("ts (k,) must be finite, one per pose")
    A = np.hstack([D, spline_basis(ts, knot_s)])
    rank = int(np.linalg.matrix_rank(A))
    dof = k - rank
    if dof < 1 or rank <= n + 1:
        return J_still, se_still, False
    X, *_ = np.linalg.lstsq(A, xs, rcond=None)  # (n + p, m)
    r = xs - A @ X
    rss = (r * r).sum(axis=0)  # (m,)
    r0 = (xs - xs.mean(axis=0)) - D @ J_still.T
    rss0 = float((r0 * r0).sum())
    extra = rank - (n + 1)  # the spline's parameters past the constant
    m = xs.shape[1]
    f = ((rss0 - float(rss.sum())) / (m * extra)) / max(float(rss.sum()) / (m * dof), 1e-300)
    if not stats.f.sf(f, m * extra, m * dof) < alpha:
        return J_still, se_still, False
    J = X[:n].T
    C = np.linalg.pinv(A.T @ A)
    norm = math.sqrt(float((J * J).sum()))
    rel_se = math.sqrt(float((rss / dof).sum()) * float(np.trace(C[:n, :n]))) / norm if norm > 0 else math.inf
    if not rel_se < se_still:  # the motion found does not make J better known (a tracker's slow error)
        return J_still, se_still, False
    return J, rel_se, True


def longest_exploration_ticks(n: int, c: ControllerConfig) -> int:
    """The ticks an exploration of ``n`` joints takes at most with the settings ``c``, if it
    does not restart: ``explore_max_cycles`` cycles (``explore_cycles`` without
    ``explore_until_known``), those past ``explore_cycles`` with held steps, each followed by
    the pipeline's flush."""
    base = len(exploration_moves(n, c.explore_step))
    held = len(exploration_moves(n, c.explore_step, hold=EXPLORE_DWELL))
    cycles = c.explore_max_cycles if c.explore_until_known else c.explore_cycles
    return c.explore_cycles * base + (cycles - c.explore_cycles) * held + cycles * (c.latency_ticks + 2)
