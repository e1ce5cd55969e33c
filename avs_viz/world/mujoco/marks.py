"""Textured squares in a MuJoCo scene: the marks, the target and the background wall.

Each is a flat mesh of two triangles with its own texture coordinates, so the texture lies on
the square exactly as the project's renderer warps it (:mod:`avs_viz.world.render`): texture
column 0 along the square's left edge and row 0 along its top edge as seen from the front,
the texture's centre at the square's centre. The axes are the kinematic world's marks' own
(``Marker.right_axis``, ``down_axis``); the textures are the project's own:
:class:`~avs_viz.world.render.MarkerTextures` for the marks and
:func:`~avs_viz.world.render.clutter_texture` for the wall, BGR turned to RGB.
"""

from __future__ import annotations

import cv2
import mujoco
import numpy as np

#: texture size of a mark [px] (MuJoCo builds the mipmaps)
MARK_TEXTURE_PX = 128


def plane_rotation(plane) -> np.ndarray:
    """Rotation (3, 3) whose columns are a square's right, up and normal directions (world), from
    a kinematic :class:`~avs_viz.world.render.Marker` or :class:`~avs_viz.world.render.BackgroundPlane`
    (their texture axes ``right_axis`` and ``down_axis``, so the texture lies as the kinematic
    renderer draws it)."""
    return np.column_stack([plane.right_axis, -np.asarray(plane.down_axis), plane.normal])


def add_texture(spec: mujoco.MjSpec, name: str, bgr: np.ndarray, emission: float, lit: float) -> str:
    """A 2-D RGB texture from a BGR image and a material showing it; returns the material's name.

    ``emission`` and ``lit`` (the diffuse reflectance) set how much of the texture's colour is
    its own and how much comes from the lights.
    """
    rgb = np.ascontiguousarray(bgr[..., ::-1])
    h, w = rgb.shape[:2]
    tex = spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D, width=w, height=h, nchannel=3)
    tex.data = rgb.tobytes()
    mat = spec.add_material(name=name)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = name
    mat.emission = emission
    mat.rgba = [lit, lit, lit, 1.0]
    mat.specular = 0.0
    mat.shininess = 0.0
    mat.reflectance = 0.0
    return name


def add_square_mesh(spec: mujoco.MjSpec, name: str, width: float, height: float) -> str:
    """A ``width x height`` [m] square mesh in its x-y plane facing +z, texture row 0 at +y."""
    a, b = width / 2.0, height / 2.0
    mesh = spec.add_mesh(name=name)
    mesh.uservert = [-a, b, 0.0, a, b, 0.0, a, -b, 0.0, -a, -b, 0.0]  # top-left, top-right, bottom-right, bottom-left
    mesh.usertexcoord = [0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0]
    mesh.userface = [3, 2, 1, 3, 1, 0]  # counter-clockwise seen from +z
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    return name


def add_square(
    parent: mujoco.MjsBody,
    name: str,
    mesh: str,
    material: str,
    center: np.ndarray,
    R: np.ndarray,
    mocap: bool,
) -> mujoco.MjsBody:
    """A body at ``center`` (3,) [m] with rotation ``R`` (:func:`plane_rotation`) carrying the
    square ``mesh``; ``mocap``: its position is set from ``data.mocap_pos`` each tick."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    body = parent.add_body(name=name, pos=np.asarray(center, dtype=float), quat=q, mocap=mocap)
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=mesh,
        material=material,
        contype=0,
        conaffinity=0,
        mass=0.01,
    )
    return body


def mark_texture(master_bgr: np.ndarray, size: int = MARK_TEXTURE_PX) -> np.ndarray:
    """A mark's texture at ``size`` px, area-averaged from the renderer's master texture."""
    return cv2.resize(master_bgr, (size, size), interpolation=cv2.INTER_AREA)
