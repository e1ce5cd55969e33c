"""The 3-D scene of the demo: the arm (and the translucent compared arm), the camera
frustums on the flange, the landmarks and calibration marks, the target, its trail and the
camera rays.

Built once; per tick only node poses change (viser's performance advice), grouped by the
caller in one ``server.atomic()`` batch. Everything shown here is the world's truth (the
target in 3-D is labelled so).
"""

from __future__ import annotations

import copy
import functools
import warnings
from dataclasses import dataclass, replace

import cv2
import numpy as np
import viser
import viser.transforms as vtf

from ..world import robot as robot_mod
from ..world.markers import KIND_COLORS

_RGB = {k: tuple(int(c) for c in reversed(v)) for k, v in KIND_COLORS.items()}  # KIND_COLORS are BGR
GHOST_RGB = (255, 140, 30)
_RAY_RGB = np.array([[[40, 90, 220]] * 2, [[220, 120, 30]] * 2], np.uint8)  # left, right camera
_RAY_LOST_RGB = np.full((2, 2, 3), (230, 30, 30), np.uint8)


def wxyz_of(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(w, x, y, z)`` of rotation matrices, (..., 3, 3) -> (..., 4)."""
    return vtf.SO3.from_matrix(np.asarray(R, dtype=np.float64)).wxyz


def _marker_wxyz(marker) -> np.ndarray:
    # (right, down, -normal) is right-handed (markers._plane_axes); a thin box's local z is the normal
    return wxyz_of(np.column_stack([marker.right_axis, marker.down_axis, -marker.normal]))


# ---------------------------------------------------------------------------- arm meshes
@functools.lru_cache(maxsize=4)
def arm_link_meshes(arm_name: str, collision: bool) -> dict[str, list]:
    """The arm's visual (or collision) meshes per URDF link, in the link's frame.

    Loaded with yourdfpy; ``package://`` URIs resolve against ``robot.data_root()``.
    Cached per process: do not modify the returned meshes.
    """
    import yourdfpy

    root = robot_mod.data_root()

    def filename_handler(fname: str) -> str:  # yourdfpy calls it with fname=...
        if fname.startswith("package://"):
            return str(root / fname[len("package://") :])
        return fname

    with warnings.catch_warnings():  # yourdfpy uses a trimesh API deprecated upstream
        warnings.simplefilter("ignore", DeprecationWarning)
        urdf = yourdfpy.URDF.load(
            str(robot_mod.urdf_path(arm_name)),
            build_scene_graph=not collision,
            load_meshes=not collision,
            build_collision_scene_graph=collision,
            load_collision_meshes=collision,
            filename_handler=filename_handler,
        )
    scene = urdf.collision_scene if collision else urdf.scene
    out: dict[str, list] = {}
    for geom_name, mesh in scene.geometry.items():
        link = scene.graph.transforms.parents[geom_name]
        T_link_geom = urdf.get_transform(geom_name, link, collision_geometry=collision)
        m = mesh.copy()
        m.apply_transform(T_link_geom)
        out.setdefault(link, []).append(m)
    return out


class ArmNodes:
    """The arm in the scene: one frame per joint, nested as the kinematic tree (each below
    its parent joint's frame), set per tick from Pinocchio's placements (~2.5x cheaper than
    ``ViserUrdf.update_cfg``). A revolute joint's origin stays put in its parent's frame, so
    a tick sets one property per revolute joint (its rotation ``R_parent^T R_joint``), two
    for any other. Each link's meshes are added once below the frame of the joint that
    carries it, at the link's fixed placement; links on one joint (the panda's hand and its
    locked fingers on joint 7) share one frame.

    Args:
        server: the viser server.
        root: scene-tree name, e.g. ``"/arm"``.
        arm: the :class:`~avs_viz.world.robot.Arm` (its reduced Pinocchio model names the links).
        collision: collision meshes (light scene) instead of the visual ones.
        color, opacity: one colour (and opacity) instead of the meshes' own materials.
        shadows: meshes cast and receive shadows.

    ``frames`` and ``paths`` by joint name, ``parent``: joint name -> its parent's (``None``
    for the base); a frame's pose is relative to its parent's frame.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        root: str,
        arm,
        collision: bool,
        color: tuple[int, int, int] | None = None,
        opacity: float | None = None,
        shadows: bool = True,
    ):
        import trimesh

        meshes = arm_link_meshes(arm.name, collision)
        model = arm.model
        groups: dict[int, list] = {}
        for link in meshes:
            if model.existFrame(link):
                fr = model.frames[model.getFrameId(link)]
                groups.setdefault(int(fr.parentJoint), []).append((link, fr.placement.homogeneous))
        self.root = server.scene.add_frame(root, show_axes=False)
        names = [model.names[j] for j in range(model.njoints)]  # a parent's index is below its child's
        self.joint_names = names
        self.parent = {names[0]: None, **{names[j]: names[model.parents[j]] for j in range(1, model.njoints)}}
        self.paths = {names[0]: f"{root}/{names[0]}"}
        for n in names[1:]:
            self.paths[n] = f"{self.paths[self.parent[n]]}/{n}"
        self.frames = {n: server.scene.add_frame(self.paths[n], show_axes=False) for n in names}
        for j, links in groups.items():
            for link, T_joint_link in links:
                pose = dict(wxyz=wxyz_of(T_joint_link[:3, :3]), position=T_joint_link[:3, 3])
                path = self.paths[names[j]]
                if color is None and not collision:
                    for i, m in enumerate(meshes[link]):
                        server.scene.add_mesh_trimesh(
                            f"{path}/{link}_{i}", m, cast_shadow=shadows, receive_shadow=shadows, **pose
                        )
                else:  # one mesh per link in one colour
                    m = trimesh.util.concatenate(meshes[link])
                    server.scene.add_mesh_simple(
                        f"{path}/{link}",
                        np.asarray(m.vertices, np.float32),
                        np.asarray(m.faces, np.int32),
                        color=color or (200, 202, 210),
                        opacity=opacity,
                        cast_shadow=shadows,
                        receive_shadow=shadows,
                        **pose,
                    )
        self._moving = names[1:]  # the base's frame is the arm's mounting, fixed
        self._moving_frames = [self.frames[n] for n in self._moving]
        self._parent_index = np.array([model.parents[j] for j in range(1, model.njoints)])  # into [base, *moving]
        self._revolute = [model.joints[j].shortname().startswith("JointModelR") for j in range(1, model.njoints)]
        q0 = arm.clamp(np.zeros(arm.nq))
        T0 = self._local_poses(arm, q0)
        self.frames[names[0]].wxyz = wxyz_of(arm.T_world_base[:3, :3])
        self.frames[names[0]].position = arm.T_world_base[:3, 3]
        for frame, T in zip(self._moving_frames, T0):  # a revolute joint's origin, set once
            frame.position = T[:3, 3]
        self.set_q(arm, q0)

    def _local_poses(self, arm, q: np.ndarray) -> np.ndarray:
        """Each moving joint's pose in its parent joint's frame, ``T_parent^-1 T_joint``, (n, 4, 4)."""
        T = np.stack(arm.frame_poses(q, self.joint_names))  # (n + 1, 4, 4) world poses
        R, p = T[:, :3, :3], T[:, :3, 3]
        Rp_t = np.swapaxes(R[self._parent_index], -1, -2)  # (n, 3, 3)
        out = np.tile(np.eye(4), (len(self._moving), 1, 1))
        out[:, :3, :3] = Rp_t @ R[1:]
        out[:, :3, 3] = (Rp_t @ (p[1:] - p[self._parent_index])[..., None])[..., 0]
        return out

    def set_q(self, arm, q: np.ndarray) -> None:
        """Move the joint frames to configuration ``q`` (one property set per revolute joint)."""
        T = self._local_poses(arm, q)
        for frame, wxyz, Ti, revolute in zip(self._moving_frames, wxyz_of(T[:, :3, :3]), T, self._revolute):
            frame.wxyz = wxyz
            if not revolute:
                frame.position = Ti[:3, 3]

    def joint_frame_of(self, arm, frame_name: str) -> str:
        """Name of the joint whose scene frame carries Pinocchio frame ``frame_name``."""
        model = arm.model
        return model.names[int(model.frames[model.getFrameId(frame_name)].parentJoint)]

    @property
    def visible(self) -> bool:
        return self.root.visible

    @visible.setter
    def visible(self, value: bool) -> None:
        self.root.visible = bool(value)


def fade_colors(n: int) -> np.ndarray:
    """Segment colours from faint (oldest) to the target's red (newest), (n, 2, 3) uint8."""
    a = np.linspace(0.0, 1.0, max(n, 1))[:, None]
    c = (1 - a) * np.array([235, 235, 235]) + a * np.array(_RGB["target"])
    return np.repeat(c[:, None], 2, axis=1).astype(np.uint8)


@dataclass(frozen=True)
class SceneFrame:
    """One state of the scene's moving nodes: the arms' joints, the target, its trail, the rays."""

    q: np.ndarray  # (n,) [rad] the main arm
    q2: np.ndarray | None  # (n,) [rad] the compared arm; None: leave it where it is
    target: np.ndarray  # (3,) [m]
    trail: np.ndarray | None  # (k, 3) [m] the target's recent positions; None: leave the trail
    cams: np.ndarray | None  # (2, 3) [m] the cameras' centres for the rays; None: no rays
    lost: bool  # the target is not tracked (red rays)

    @staticmethod
    def after(older: SceneFrame, newer: SceneFrame) -> SceneFrame:
        """``newer``, with what it leaves as it is (the compared arm, the trail) taken from
        ``older``: a frame replaced before it was drawn loses none of its updates."""
        return replace(
            newer,
            q2=older.q2 if newer.q2 is None else newer.q2,
            trail=older.trail if newer.trail is None else newer.trail,
        )


class Scene:
    """The 3-D scene of one world (the main simulation's), and the compared arm.

    Args:
        server: the viser server.
        truth: the main simulation's world truth (``sim.world.truth``, a
            :class:`~avs_viz.world.world.World` or MuJoCo's
            :class:`~avs_viz.world.mujoco.world.MujocoWorld`: the arm model to draw with
            (``drawing_arm``) and its mounting, the static markers, the camera poses; the demo
            draws a world that has one).
        trail_len: points kept in the target's trail.
        light: light scene for software WebGL (collision meshes, no shadows).
    """

    def __init__(self, server: viser.ViserServer, truth, trail_len: int, light: bool):
        s, w = server, truth
        shadows = not light
        s.scene.set_up_direction("+z")
        s.scene.configure_default_lights(enabled=True, cast_shadow=shadows)
        s.scene.add_grid(
            "/grid",
            width=4.0,
            height=3.0,
            cell_size=0.25,
            section_size=1.0,
            position=(1.2, 0.0, 0.0),
            shadow_opacity=0.15 if shadows else 0.0,
        )
        s.initial_camera.position = (0.55, -2.95, 1.75)
        s.initial_camera.look_at = (0.95, 0.0, 0.6)
        # the scene's own forward kinematics: pinocchio's Data is not shared with the world, so
        # the scene may be drawn on another thread while the simulation ticks
        # (the truth's ``drawing_arm``: the kinematic world's own arm, or in MuJoCo a Pinocchio arm
        # kept for drawing, whose links agree with MuJoCo's bodies to ~1e-15 m)
        arm = w.drawing_arm
        self._fk_arm = copy.copy(arm)
        self._fk_arm.data = arm.model.createData()
        self.arm = ArmNodes(s, "/arm", arm, collision=light, shadows=shadows)
        self.ghost = ArmNodes(s, "/ghost", arm, collision=light, color=GHOST_RGB, opacity=0.35, shadows=False)
        self.ghost.visible = False
        # the cameras are rigid on the flange: their frustums hang below the flange joint's
        # frame at the fixed T_joint_cam, so they move with the arm at no cost per tick
        cam = w.camera
        jname = self.arm.joint_frame_of(arm, arm.spec.flange)
        T_world_joint = self._fk_arm.frame_poses(w.q, [jname])[0]
        blank = np.zeros((cam.height // 4, cam.width // 4, 3), np.uint8)
        self.frustums = []
        for side, T_world_cam, color in zip(("left", "right"), w.camera_poses(), ((40, 90, 220), (220, 120, 30))):
            T_joint_cam = np.linalg.solve(T_world_joint, T_world_cam)
            self.frustums.append(
                s.scene.add_camera_frustum(
                    f"{self.arm.paths[jname]}/T_joint_cam_{side}",
                    fov=cam.fov_y,
                    aspect=cam.width / cam.height,
                    scale=0.14,
                    thickness=0.004,
                    color=color,
                    image=blank,
                    format="jpeg",
                    jpeg_quality=70,
                    cast_shadow=False,
                    receive_shadow=False,
                    wxyz=wxyz_of(T_joint_cam[:3, :3]),
                    position=T_joint_cam[:3, 3],
                )
            )
        for marker in w.static_markers():
            s.scene.add_box(
                f"/markers/{marker.kind}_{marker.index}",
                color=_RGB[marker.kind],
                dimensions=(marker.size, marker.size, 0.01),
                wxyz=_marker_wxyz(marker),
                position=marker.center,
                cast_shadow=shadows,
                receive_shadow=shadows,
            )
        tm = w.target_marker()
        self.target = s.scene.add_box(
            "/target",
            color=_RGB["target"],
            dimensions=(tm.size, tm.size, 0.03),
            wxyz=_marker_wxyz(tm),
            position=tm.center,
            cast_shadow=shadows,
            receive_shadow=shadows,
        )
        s.scene.add_label("/target/label", "target (truth)", position=(0.0, -0.6 * tm.size, 0.0))
        self._trail_colors = fade_colors(trail_len - 1)
        self.trail = s.scene.add_line_segments(
            "/target_trail", np.repeat(tm.center[None, None], 2, 1), self._trail_colors[-1:], thickness=0.015
        )
        self._trail_drawn = 2  # points the trail's colours are for
        self.rays = s.scene.add_line_segments("/rays", np.zeros((2, 2, 3)), _RAY_RGB, thickness=0.003, visible=False)

    def frame(self, sim, sim2, trail, rays: bool, lost: bool, draw_trail: bool, draw_ghost: bool = True) -> SceneFrame:
        """What :meth:`draw` shows of the simulations now: copies, so another thread may draw it.

        Args:
            sim, sim2: the main and the compared simulation (``None`` when off).
            trail: the target's recent positions, (n, 3).
            rays: draw the lines from each camera to the target.
            lost: the target is not tracked (the rays turn red).
            draw_trail: redraw the trail with this frame.
            draw_ghost: move the compared arm with this frame.
        """
        w = sim.world.truth
        p = np.array(w.target_position(), dtype=np.float64)
        cams = None
        if rays:
            T_l, T_r = w.camera_poses()
            cams = np.array([T_l[:3, 3], T_r[:3, 3]])
        return SceneFrame(
            q=np.array(w.q, dtype=np.float64),
            q2=np.array(sim2.world.truth.q, dtype=np.float64) if sim2 is not None and draw_ghost else None,
            target=p,
            trail=np.asarray(trail, dtype=np.float32) if draw_trail and len(trail) >= 2 else None,
            cams=cams,
            lost=bool(lost),
        )

    def draw(self, f: SceneFrame) -> None:
        """Move the nodes to frame ``f`` (call inside ``server.atomic()``). Forward kinematics
        runs on the scene's own copy of the arm, so this may run on any one thread at a time."""
        self.arm.set_q(self._fk_arm, f.q)
        if f.q2 is not None:
            self.ghost.set_q(self._fk_arm, f.q2)
        self.target.position = f.target
        if f.trail is not None:
            pts = f.trail
            self.trail.points = np.stack([pts[:-1], pts[1:]], axis=1)
            if len(pts) != self._trail_drawn:  # the colours change only while the trail grows
                self.trail.colors = self._trail_colors[-(len(pts) - 1) :]
                self._trail_drawn = len(pts)
        if f.cams is not None:
            self.rays.points = np.stack([f.cams, np.repeat(f.target[None], 2, axis=0)], axis=1).astype(np.float32)
            self.rays.colors = _RAY_LOST_RGB if f.lost else _RAY_RGB

    def show(self, compare: bool, rays: bool) -> None:
        """Show or hide the compared arm and the rays."""
        self.ghost.visible = compare
        self.rays.visible = rays

    def set_frustum_images(self, images) -> None:
        """The frustums show the camera images at half the shown size."""
        for frustum, im in zip(self.frustums, images):
            frustum.image = cv2.resize(im, (im.shape[1] // 2, im.shape[0] // 2), interpolation=cv2.INTER_AREA)
