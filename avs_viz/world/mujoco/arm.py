"""The arm as MuJoCo compiles it from example-robot-data's URDF (world side: true dynamics).

MuJoCo reads the URDF itself: the links' inertias, the joints' axes, limits (``range``),
``effort`` (as ``actfrcrange``, the joint's actuator torque limit) and ``damping``. Two edits
make it loadable here: the ``package://`` mesh paths become plain file names, and a
``<mujoco><compiler meshdir=.../meshes/collision/>`` element points MuJoCo at the collision
STL files (it reads STL/OBJ, not the visual ``.dae``; the collision meshes serve as both).
Fixed joints are kept (``fusestatic="false"``) so the flange frame (``panda_hand_tcp``) stays
a body of its own. The panda's finger joints (and the mimic equality between them) are
deleted: the fingers stay welded to the hand at zero opening, as the Pinocchio model locks
them (:mod:`avs_viz.world.robot`), leaving the same 7 joints.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np

from ...errors import ConfigError
from ..robot import ARM_SPECS, urdf_path


@dataclass(frozen=True)
class ArmInfo:
    """What the world needs to know of the compiled arm.

    Attributes:
        name: ``"panda"`` or ``"ur5"``.
        joints: the arm's joint names, base to flange (the Pinocchio model's order).
        flange: the body the stereo rig is fixed to.
        velocity_limit: the URDF's ``velocity`` per joint, (n,) [rad/s] (MuJoCo keeps none).
    """

    name: str
    joints: tuple[str, ...]
    flange: str
    velocity_limit: np.ndarray


def _urdf_text(name: str) -> str:
    """The URDF with plain mesh file names and MuJoCo's compiler element inside ``<robot>``."""
    path = urdf_path(name)
    text = path.read_text()
    mesh_dirs = sorted(path.parent.parent.glob("meshes/**/collision"))
    if not mesh_dirs:
        raise ConfigError(f"no collision meshes found below {path.parent.parent / 'meshes'}")
    # visual .dae and collision .stl alike name the collision STL (MuJoCo reads no .dae)
    text = re.sub(r'filename="package://[^"]*?/([^/"]+)\.(?:dae|stl|STL)"', r'filename="\1.stl"', text)
    compiler = (
        f'<mujoco><compiler meshdir="{mesh_dirs[0]}" fusestatic="false" discardvisual="true" '
        'balanceinertia="false"/></mujoco>'
    )
    text, n = re.subn(r"(<robot\b[^>]*>)", lambda m: m.group(1) + compiler, text, count=1)
    if n != 1:
        raise ConfigError(f"{path} has no <robot> element")
    return text


def _velocity_limits(text: str, joints: tuple[str, ...]) -> np.ndarray:
    root = ET.fromstring(text)
    limits = {}
    for j in root.iter("joint"):
        lim = j.find("limit")
        if lim is not None and "velocity" in lim.attrib:
            limits[j.get("name")] = float(lim.get("velocity"))
    return np.array([limits[j] for j in joints])


def arm_spec(name: str = "panda") -> tuple[mujoco.MjSpec, ArmInfo]:
    """The arm's :class:`mujoco.MjSpec` from its URDF, fingers welded, and what the world needs of it.

    Raises:
        ConfigError: an unknown arm, or a URDF whose meshes MuJoCo cannot load.
    """
    arm = ARM_SPECS.get(name)
    if arm is None:
        raise ConfigError(f"unknown arm {name!r}; choose one of {', '.join(ARM_SPECS)}")
    text = _urdf_text(name)
    try:
        spec = mujoco.MjSpec.from_string(text)
    except ValueError as e:
        raise ConfigError(f"MuJoCo cannot load the {name} URDF: {e}") from e
    spec.compiler.discardvisual = False  # the URDF's visual elements are gone; the scene's marks are visual geoms
    for eq in list(spec.equalities):  # the mimic between the two fingers
        targets = {eq.name1, eq.name2}
        if targets & set(arm.locked) or not eq.name:
            spec.delete(eq)
    for joint in arm.locked:
        spec.delete(spec.joint(joint))
    joints = tuple(j.name for j in spec.joints)
    return spec, ArmInfo(name, joints, arm.flange, _velocity_limits(text, joints))
