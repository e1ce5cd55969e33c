"""The whole MuJoCo scene, built from a kinematic :class:`~avs_viz.world.world.World`'s layout.

The kinematic world of the same configuration and seed supplies what is random or solved for:
the marks' positions (its seeded rings), the start posture ``q0`` (its IK), the rig's place on
the flange (``T_flange_rig``) and the target's start. Copied here into MuJoCo, the same seed
gives the same scene in both worlds. Every mark and the target are mocap bodies, so the world
moves them (the target along its path, a faulty landmark, an occluded one out of view) by
setting ``data.mocap_pos``; the wall behind them is static.

Rendering settings (``/work/shared/ENVIRONMENT.md``): no shadow map, no multisampling, lights
that cast no shadow (about 4-8 ms a 640x480 frame on these machines).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..render import MarkerTextures, clutter_texture
from ..world import World
from .arm import ArmInfo, arm_spec
from .drive import DriveConfig, add_velocity_drives, set_gains
from .marks import add_square, add_square_mesh, add_texture, mark_texture, plane_rotation
from .rig import add_stereo_cameras

#: a texture's own share of its colour (MuJoCo's material ``emission``); the lights add the rest
EMISSION = 0.45
#: where a hidden mark is parked: far behind the cameras, out of every view [m]
PARKED = np.array([0.0, 0.0, -100.0])


@dataclass(frozen=True)
class Scene:
    """A compiled scene and where its parts are.

    Attributes:
        model: the compiled MuJoCo model (the velocity loops' gains set).
        arm: the arm's joints, flange and velocity limits.
        qpos_adr, dof_adr: the arm joints' addresses in ``qpos`` and ``qvel``, (n,).
        flange_id: the flange body's id.
        camera_ids: the left and right cameras' ids.
        landmark_mocap, calibration_mocap: mocap indices of the marks, (L,) and (C,).
        target_mocap: the target's mocap index.
        kv: the velocity loops' gains, (n,) [N m s/rad].
        substeps: physics steps per control period.
    """

    model: mujoco.MjModel
    arm: ArmInfo
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    flange_id: int
    camera_ids: tuple[int, int]
    landmark_mocap: np.ndarray
    calibration_mocap: np.ndarray
    target_mocap: int
    kv: np.ndarray
    substeps: int


def build_scene(
    layout: World, drive: DriveConfig | None = None, texture_seed: int = 0, principal: str = "project"
) -> Scene:
    """The MuJoCo scene of ``layout``'s arm, rig, marks, target and wall.

    Args:
        layout: the kinematic world whose layout is copied (it is not changed).
        drive: the velocity loops and the physics step (default: :class:`DriveConfig`'s).
        texture_seed: seeds the marks' and the wall's textures (the kinematic renderer's ``seed``).
        principal: the cameras' principal point (:mod:`avs_viz.world.mujoco.rig`).
    """
    drive = DriveConfig() if drive is None else drive
    c = layout.config
    spec, info = arm_spec(c.arm)
    n_sub = drive.substeps(layout.dt)
    spec.option.timestep = layout.dt / n_sub
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{drive.integrator.upper()}")
    if not drive.contacts:
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    add_velocity_drives(spec, info.joints, info.velocity_limit, drive)

    vis = spec.visual
    vis.quality.shadowsize = 0
    vis.quality.offsamples = 0
    vis.global_.offwidth = c.width
    vis.global_.offheight = c.height
    vis.headlight.ambient = [0.15, 0.15, 0.15]
    vis.headlight.diffuse = [0.3, 0.3, 0.3]
    vis.headlight.specular = [0.0, 0.0, 0.0]
    vis.map.znear = 0.001  # [fraction of the model's extent] the marks are over a metre away; the hand is behind
    p0 = layout.T_world_rig0[:3, 3]
    spec.worldbody.add_light(
        name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=False,
        dir=layout.forward - 0.5 * layout.up, diffuse=[0.25, 0.25, 0.25], specular=[0.0, 0.0, 0.0],
        pos=p0 + layout.up,
    )  # fmt: skip

    add_stereo_cameras(spec.body(info.flange), layout.T_flange_rig, layout.rig, principal)

    textures = MarkerTextures(seed=texture_seed)
    target = layout.target_marker()
    landmarks = [m for m in layout.static_markers() if m.kind == "landmark"]
    calibration = [m for m in layout.static_markers() if m.kind == "calibration"]
    for kind, size in (("landmark", c.marker_size), ("calibration", c.marker_size), ("target", target.size)):
        add_square_mesh(spec, f"{kind}_square", size, size)
    bodies = []
    for m in landmarks + calibration + [target]:
        name = f"{m.kind}_{m.index:03d}"
        add_texture(spec, name, mark_texture(textures.master(m.kind, m.index)), EMISSION, 1.0)
        bodies.append(add_square(spec.worldbody, name, f"{m.kind}_square", name, m.center, plane_rotation(m), True))

    wall = layout.background_plane()
    add_texture(spec, "wall", clutter_texture(2048, 1536, texture_seed)[0], EMISSION, 1.0)
    add_square_mesh(spec, "wall_square", wall.width, wall.height)
    add_square(spec.worldbody, "wall", "wall_square", "wall", wall.point, plane_rotation(wall), False)

    model = spec.compile()
    joint_ids = np.array([model.joint(j).id for j in info.joints])
    kv = set_gains(model, layout.q0, joint_ids, drive.tau_s)
    body_mocap = model.body_mocapid
    L, C = len(landmarks), len(calibration)
    mocap = [int(body_mocap[model.body(b.name).id]) for b in bodies]
    return Scene(
        model=model,
        arm=info,
        qpos_adr=model.jnt_qposadr[joint_ids].copy(),
        dof_adr=model.jnt_dofadr[joint_ids].copy(),
        flange_id=model.body(info.flange).id,
        camera_ids=(model.camera("left").id, model.camera("right").id),
        landmark_mocap=np.array(mocap[:L], dtype=int),
        calibration_mocap=np.array(mocap[L : L + C], dtype=int),
        target_mocap=mocap[-1],
        kv=kv,
        substeps=n_sub,
    )
