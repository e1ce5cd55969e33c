"""The interface of a servoing mode: what it learns from a tracking tick, what it feeds forward.

Every mode commands with the same law (eq. 29, :func:`~avs_viz.controller.law.servo_command`)
and the same guard; a mode decides the rest of a tracking tick:

* :attr:`Mode.estimate` and :meth:`Mode.make_estimator`: what is estimated online from the
  exploration's ``J0``, ``J`` alone (eq. 6) or ``[J | v]``;
* :meth:`Mode.learn`: which image motion teaches the estimate (the whole observed change,
  or the VSTIF's self-motion part, eq. 26) and what tracks the target's motion;
* :meth:`Mode.feed_forward`: the :math:`\\dot x'_{ro}` of eq. 29 (and an acceleration);
* :meth:`Mode.target_lost`: what is forgotten while the target is not seen.

A mode holds the state of its own (a cache, counters) and reads the controller's shared
parts through its :class:`ModeHost`. A new mode is a subclass in a file of its own and a line
in :data:`avs_viz.controller.modes.MODES` (its name also in :data:`avs_viz.controller.config.MODES`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar, Protocol

import numpy as np

from ...interface import Observation
from ..config import ControllerConfig
from ..dynamic_broyden import DynamicEstimator
from ..jacobian import JacobianEstimator, make_estimator
from ..landmarks import LandmarkQualifier
from ..predictor import DriveModel
from ..status import ControllerStatus
from ..stereo import StereoRectifier
from ..target_motion import TargetFilter

__all__ = ["FeedForward", "Mode", "ModeHost"]

#: ``(v_ro (m,) [px/s] or None, a_ro (m,) [px/s^2] or None)``: what eq. 29 feeds forward
FeedForward = tuple[np.ndarray | None, np.ndarray | None]


class ModeHost(Protocol):
    """What a mode sees of the controller (:class:`~avs_viz.controller.control.AVSController`)."""

    config: ControllerConfig
    estimator: JacobianEstimator | DynamicEstimator
    filter: TargetFilter  # the target-motion estimate (``config.ff_model``, ``ff_filter``)
    status: ControllerStatus
    landmarks: LandmarkQualifier | None
    rectifier: StereoRectifier | None
    drive: DriveModel  # the identified joint drive (``config.drive_id``): ``drive.ahead()``


class Mode(ABC):
    """One servoing mode, bound to the controller it serves.

    Args:
        host: the controller (its settings, estimate, target filter, status, landmarks).
    """

    #: the mode's name, as ``ControllerConfig.mode`` spells it
    name: ClassVar[str]
    #: does a tracking tick need the stereo rectification (``AVSController.calibrate``)?
    needs_rectifier: ClassVar[bool] = False
    #: what the estimator estimates: ``"J"`` or ``"J|v"``; a live switch between modes that
    #: differ here builds the new mode's estimator from the current ``J``
    estimate: ClassVar[str] = "J"

    def __init__(self, host: ModeHost):
        self.host = host

    def make_estimator(self, config: ControllerConfig, J0: np.ndarray) -> JacobianEstimator | DynamicEstimator:
        """The online estimate from the exploration's ``J0`` (m, n) [px/rad]: of ``J`` (eq. 6),
        RLS or Broyden as ``config.estimator`` says."""
        return make_estimator(config, J0)

    def begin_tick(self) -> None:
        """A tracking tick starts (the status fields the mode does not fill are cleared here)."""
        return None  # nothing to clear by default

    def target_lost(self) -> None:
        """The target is not seen this tick: forget what the mode knows of its motion."""
        return None  # nothing of the target's motion kept by default

    @abstractmethod
    def learn(self, prev: Observation, obs: Observation) -> None:
        """Teach the estimate (and the target filter) from the step ``prev`` -> ``obs``, both
        with the target seen."""

    @abstractmethod
    def feed_forward(self) -> FeedForward:
        """The target's image velocity (and acceleration) eq. 29 feeds forward this tick."""
