"""The initial exploration: small joint moves with the target still give ``J0`` (METHOD Sec. 5).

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..interface import Observation
from .config import ControllerConfig
from .jacobian import exploration_moves, jacobian_from_exploration

__all__ = ["EXPLORE_DWELL", "Exploration", "ExplorationTick", "longest_exploration_ticks"]

#: ticks each step of an exploration cycle past ``explore_cycles`` is held
EXPLORE_DWELL = 2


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
        self.data: list[tuple[np.ndarray, np.ndarray]] = []  # (theta, x_o) of every pose seen

    def step(self, obs: Observation, c: ControllerConfig) -> ExplorationTick:
        """Take in ``obs`` and give this tick's move; the last tick fits ``J0``."""
        if obs.target_ok and np.isfinite(obs.x_o).all():
            self.data.append((obs.theta.copy(), obs.x_o.copy()))
        if self.move_i < len(self.moves):
            self.move_i += 1
            return ExplorationTick(self.moves[self.move_i - 1] / c.dt)
        if self.flush < c.latency_ticks + 2:
            self.flush += 1
            return ExplorationTick(np.zeros(self.n))  # let the pipeline flush
        th = np.array([t for t, _ in self.data]).reshape(-1, self.n)
        xs = np.array([x for _, x in self.data]).reshape(-1, self.m)
        J0 = None
        if len(th) > self.n:
            try:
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


def longest_exploration_ticks(n: int, c: ControllerConfig) -> int:
    """The ticks an exploration of ``n`` joints takes at most with the settings ``c``, if it
    does not restart: ``explore_max_cycles`` cycles (``explore_cycles`` without
    ``explore_until_known``), those past ``explore_cycles`` with held steps, each followed by
    the pipeline's flush."""
    base = len(exploration_moves(n, c.explore_step))
    held = len(exploration_moves(n, c.explore_step, hold=EXPLORE_DWELL))
    cycles = c.explore_max_cycles if c.explore_until_known else c.explore_cycles
    return c.explore_cycles * base + (cycles - c.explore_cycles) * held + cycles * (c.latency_ticks + 2)
