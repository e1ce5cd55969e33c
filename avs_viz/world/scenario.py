"""Seeds that matter: what a seed varies of the scene when ``world.vary_scene`` is on.

Without it a seed draws only the noise, the marks' jitter on their ring and the random
path's harmonics, and a run barely changes from seed to seed (conventional AVS's render
Table 1: +- 0.00 px). With it, a stream of the seed's own (the sixth child of
``SeedSequence(seed)``, so the other streams, and every run without it, stay as they were)
draws a :class:`Scenario`: the arm's start posture, the path's phase and direction, the
landmarks' layout and the target's distance, each within a stated range
(:data:`RANGES`). The same seed gives the same scenario in every world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .robot import ARM_SPECS

#: the ranges a scenario is drawn from (uniform)
RANGES = {
    "posture_rad": 0.3,  # each joint of the IK's seed posture: +- this [rad] (the redundant arm starts elsewhere)
    "phase": (0.0, 1.0),  # where on its path the target starts, as a fraction of the path's period
    "ring_scale": (0.8, 1.25),  # the landmarks' ring radius, times the default's
    "ring_rotation": (0.0, 2.0 * np.pi),  # the ring turned about the rig's axis [rad]
    "depth_spread": (0.15, 0.45),  # the landmarks' spread in depth: +- this [m] (default 0.3)
    "target_distance": 0.2,  # the target's start distance: +- this [m] around the scene's
}


@dataclass(frozen=True)
class Scenario:
    """One draw of :data:`RANGES` (the identity, :data:`FIXED`, when ``vary_scene`` is off).

    Attributes:
        posture: offset of the IK's seed posture [rad], (n,) or None for none.
        phase: where on its path the target starts, as a fraction of its period.
        direction: +1 or -1: the path traversed as drawn, or mirrored (the other way round).
        ring_scale, ring_rotation, depth_spread: the landmarks' ring: radius factor,
            rotation [rad], spread in depth [m].
        target_offset: added to the scene's target distance [m].
    """

    posture: np.ndarray | None = None
    phase: float = 0.0
    direction: float = 1.0
    ring_scale: float = 1.0
    ring_rotation: float = 0.0
    depth_spread: float = 0.3
    target_offset: float = 0.0


#: the scene as the settings give it, unvaried
FIXED = Scenario()


def draw_scenario(rng: np.random.Generator, n_joints: int) -> Scenario:
    """A scenario from ``rng`` (the seed's own stream), each value within :data:`RANGES`."""
    r = RANGES
    posture = rng.uniform(-r["posture_rad"], r["posture_rad"], n_joints)
    phase = float(rng.uniform(*r["phase"]))
    direction = float(rng.choice([-1.0, 1.0]))
    ring_scale = float(rng.uniform(*r["ring_scale"]))
    ring_rotation = float(rng.uniform(*r["ring_rotation"]))
    depth_spread = float(rng.uniform(*r["depth_spread"]))
    target_offset = float(rng.uniform(-r["target_distance"], r["target_distance"]))
    return Scenario(posture, phase, direction, ring_scale, ring_rotation, depth_spread, target_offset)


def scenario_of(vary_scene: bool, seeds, arm: str) -> Scenario:
    """The run's scenario: :data:`FIXED`, or, when ``vary_scene`` is on, drawn for the arm's
    joints from the sixth seed child (``seeds[5]`` of ``SeedSequence(seed).spawn(6)``); the
    same in every world. The arm is looked up only then (an unknown one is the world's to refuse)."""
    if not vary_scene:
        return FIXED
    return draw_scenario(np.random.default_rng(seeds[5]), len(ARM_SPECS[arm].q_seed))
