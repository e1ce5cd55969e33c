"""The MuJoCo world: the kinematic world's scene and target, MuJoCo's arm, cameras and truth.

:class:`MujocoWorld` answers the run loop as :class:`~avs_viz.world.world.World` does
(``step``, ``plant.command``, ``project``, ``true_feature(s)``, ``true_jacobian``,
``camera_poses``, ``joint_limits``, the target's path and clock), so the project's visions
(:class:`~avs_viz.world.sensors.GeometricVision` as it is, and
:class:`~avs_viz.world.mujoco.vision.MujocoRenderVision`) and the run loop can use it.

It is a ``World`` for the layout only: the base class draws the seeded marks, solves the
start posture, sets the rig on the flange and owns the target's path and clock, its
occlusions and faulty landmark (the same seed: the same scene). Everything the arm and the
cameras do is MuJoCo's: the joints move under MuJoCo's dynamics through the velocity loops
(:mod:`avs_viz.world.mujoco.plant`), poses come from MuJoCo's kinematics (``xpos``,
``cam_xpos``), projections from MuJoCo's camera model, the image Jacobian from ``mj_jac``.
The Pinocchio arm the base class built is moved out of the way (``drawing_arm``: the demo draws
the links with it at MuJoCo's joints), so no truth here reads it.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ...errors import ConfigError
from ...interface import JointLimits
from ..camera import inv_T, world_to_cam
from ..config import WorldConfig
from ..plant import exposure_times
from ..scenario import FIXED, Scenario
from ..world import StepCheck, World
from .drive import DriveConfig
from .plant import MujocoPlant, MujocoStep
from .rig import camera_intrinsics, camera_pose_cv
from .scene import PARKED, Scene, build_scene


class MujocoWorld(World):
    """Arm, rig, marks and target in MuJoCo: the ground truth of one run in the second world.

    Args:
        config: the world's settings (as the kinematic world's; the plant's lag and
            acceleration bound are not used: MuJoCo's dynamics make them). The lens
            distortion applies to the truth's projections here (:meth:`World._project`) and
            to MuJoCo's images in render vision (remapped); the exposure's sub-frame joints
            are recorded during :meth:`step`.
        rng: the layout's random generator (the kinematic world's, for the same scene).
        dt: the control period [s].
        latency_ticks: the controller's latency (the true delay when ``plant_delay_s`` is ``None``).
        drive: the velocity loops and the physics step.
        texture_seed: seeds the marks' and the wall's textures (the run's seed, as the
            kinematic renderer's).
        principal: the cameras' principal point (:mod:`avs_viz.world.mujoco.rig`).
    """

    def __init__(
        self,
        config: WorldConfig,
        rng: np.random.Generator,
        dt: float = 1.0 / 30.0,
        latency_ticks: int = 1,
        drive: DriveConfig | None = None,
        texture_seed: int = 0,
        principal: str = "project",
        scenario: Scenario = FIXED,
    ):
        super().__init__(config, rng, dt=dt, latency_ticks=latency_ticks, scenario=scenario)
        # the layout's Pinocchio arm: never the truth here, kept for the demo's drawing only
        self._drawing_arm = self.__dict__.pop("arm")
        self.drive = DriveConfig() if drive is None else drive
        self.scene: Scene = build_scene(self, self.drive, texture_seed, principal)
        m = self.model = self.scene.model
        self.data = mujoco.MjData(m)
        self._kin = mujoco.MjData(m)  # scratch state for poses at other joint values
        self._sub = mujoco.MjData(m)  # scratch state for the exposure's sub-frames (rendering)
        s = self.scene
        left, right = (camera_intrinsics(m, i, config.width, config.height) for i in s.camera_ids)
        if left != right:
            raise ConfigError("the two MuJoCo cameras have different intrinsics")
        self.camera = left  # MuJoCo's camera model, read back from the compiled model
        self._limits = JointLimits(
            m.jnt_range[self._joint_ids, 0], m.jnt_range[self._joint_ids, 1], s.arm.velocity_limit
        )
        self.plant = MujocoPlant(m, self.data, s.qpos_adr, s.dof_adr, self._limits,
                                 config.plant_config.delay(dt, latency_ticks), s.substeps)  # fmt: skip
        self.last_plant_step: MujocoStep | None = None
        self.place_arm(self.q0)
        self.sync_scene()

    # ------------------------------------------------------------------ state
    @property
    def q(self) -> np.ndarray:
        """The joints now, (n,) [rad] (a copy). Setting it puts the arm there at rest
        (:meth:`place_arm`), as setting the kinematic world's ``q`` moves its arm."""
        return self._q.copy()

    @q.setter
    def q(self, value: np.ndarray) -> None:
        if "scene" in self.__dict__:
            self.place_arm(value)
        else:  # the base class's constructor: its start posture, placed once the scene exists
            self._q = np.array(value, dtype=float)

    @property
    def _joint_ids(self) -> np.ndarray:
        return np.array([self.model.joint(j).id for j in self.scene.arm.joints])

    @property
    def n_joints(self) -> int:
        return len(self.scene.arm.joints)

    def joint_limits(self) -> JointLimits:
        """The URDF's joint limits (as MuJoCo compiled them) and velocity limits."""
        lim = getattr(self, "_limits", None)
        if lim is None:  # within the base class's constructor: for its plant, replaced at once
            return super().joint_limits()
        return JointLimits(lim.lower.copy(), lim.upper.copy(), lim.velocity.copy())

    @property
    def drawing_arm(self):
        """The Pinocchio arm the demo draws the links with, at MuJoCo's joints :attr:`q` (drawing
        only: no pose, projection or Jacobian here reads it). Its link poses equal MuJoCo's
        bodies' (``xpos``, ``xquat``) to about 1e-15 m (``tests/test_mujoco_world.py``), and the
        scene's forward kinematics may then run on the scene's own thread from a copy of ``q``."""
        return self._drawing_arm

    @property
    def physics_dt(self) -> float:
        """The physics step [s]."""
        return float(self.model.opt.timestep)

    def _kinematics(self, q: np.ndarray | None) -> mujoco.MjData:
        """MuJoCo's state with its poses (bodies, cameras) at joints ``q`` (default: now)."""
        if q is None or np.array_equal(q, self._q):
            return self.data
        d = self._kin
        d.qpos[self.scene.qpos_adr] = q
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)
        return d

    def flange_pose(self, q: np.ndarray | None = None) -> np.ndarray:
        """World pose of the flange body from MuJoCo's kinematics, (4, 4)."""
        d = self._kinematics(None if q is None else np.asarray(q, dtype=float))
        T = np.eye(4)
        T[:3, :3] = d.xmat[self.scene.flange_id].reshape(3, 3)
        T[:3, 3] = d.xpos[self.scene.flange_id]
        return T

    def _pose(self, q: np.ndarray | None = None) -> tuple:
        """``(T_world_rig, (T_world_cam_left, T_world_cam_right), [cw_left; cw_right] (6, 4))``
        from MuJoCo's flange and camera poses at joints ``q`` (default: now), read-only."""
        q = self._q if q is None else np.asarray(q, dtype=float)
        key = q.tobytes()
        cached = self._pose_cache
        if cached is not None and cached[0] == key:
            return cached[1]
        d = self._kinematics(q)
        T = self.flange_pose(q) @ self.T_flange_rig
        poses = tuple(camera_pose_cv(d, i) for i in self.scene.camera_ids)
        views = np.vstack([world_to_cam(P) for P in poses])
        for a in (T, *poses, views):
            a.setflags(write=False)
        self._pose_cache = (key, (T, poses, views))
        return self._pose_cache[1]

    def place_arm(self, q: np.ndarray) -> None:
        """Put the arm at joints ``q`` (n,) [rad], at rest (set-up, tests and benches; a run
        moves it only through :meth:`step`)."""
        d, s = self.data, self.scene
        d.qpos[s.qpos_adr] = q
        d.qvel[:] = 0.0
        mujoco.mj_forward(self.model, d)
        self._q = d.qpos[s.qpos_adr].copy()
        self._pose_cache = None
        self.exposure_q = None  # placed, not moved: the exposure sees it standing here

    def sync_scene(self) -> None:
        """Move the mocap marks to where the world has them now (the target on its path, the
        landmarks (a faulty one moves), occluded ones parked out of view) and bring MuJoCo's
        poses up to date (``mj_kinematics``, ``mj_comPos``, ``mj_camlight``: about 10 us)."""
        s, d = self.scene, self.data
        t_hidden, lm_hidden = self.hidden_masks()
        d.mocap_pos[s.target_mocap] = PARKED if t_hidden else self.target_position()
        d.mocap_pos[s.landmark_mocap] = np.where(lm_hidden[:, None], PARKED, self.landmarks)
        d.mocap_pos[s.calibration_mocap] = self.calibration
        # the bodies' and cameras' poses (what the renderer draws) follow qpos and mocap_pos only
        # here, and the joint axes mj_jac reads (cdof) at mj_comPos
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        mujoco.mj_camlight(self.model, d)

    def subframe_data(self, q: np.ndarray, target: np.ndarray) -> mujoco.MjData:
        """A scratch MuJoCo state for one sub-frame of the exposure: the marks as now
        (:meth:`sync_scene` first), the arm at joints ``q`` (n,) [rad] and the target at
        ``target`` (3,) [m] (parked while it is occluded), its poses computed for the renderer.
        The physics state (:attr:`data`) is left alone; the next call overwrites the result."""
        m, d, s = self.model, self._sub, self.scene
        d.qpos[:] = self.data.qpos
        d.qpos[s.qpos_adr] = q
        d.mocap_pos[:], d.mocap_quat[:] = self.data.mocap_pos, self.data.mocap_quat
        if not self.hidden_masks()[0]:
            d.mocap_pos[s.target_mocap] = target
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        return d

    # ------------------------------------------------------------------ stepping
    def step(self, u: np.ndarray | None = None) -> None:
        """Advance one control period: MuJoCo's physics under the velocity loops.

        ``u``: a command that moves the arm from now on (queued to take effect now); ``None``:
        the commands queued with ``plant.command(u, t_image)``. A non-finite command holds the
        joints, one above a velocity limit is clipped to it, MuJoCo's limit constraints stop a
        joint at its limit; :attr:`last_step` says what had to be corrected.
        """
        if u is not None:
            self.plant.command(u, self.t - self.plant.delay_s)
        e = self.config.exposure_s
        times = None
        if e > 0.0:  # the renderer's sub-frames and geometric vision's midpoint, as the kinematic world's
            t1 = self.t + self.dt
            times = np.concatenate([exposure_times(t1, e, self.EXPOSURE_SUBFRAMES), exposure_times(t1, e, 1)])
        st = self.plant.advance(self.t, self.dt, at=times)
        self.last_plant_step = st
        self.last_step = StepCheck(st.finite, st.speed_frac, st.excess_rad)
        self.exposure_q = None if times is None else (times, st.q_at)
        self._q = st.q
        self.t += self.dt
        if self.target_moving:  # the target's clock and the faulty landmark, as the kinematic world's
            self.path_distance += self.speed_m_s * self.dt
            self.t_track += self.dt
            c = self.config
            if c.moving_landmark is not None and self.t_track > c.moving_landmark_start:
                moved = (self.t_track - c.moving_landmark_start) * c.moving_landmark_speed_mm_s / 1000.0
                self.landmarks[c.moving_landmark] = self.landmarks0[c.moving_landmark] + moved * self.lateral
        self.sync_scene()  # mj_step leaves the poses of its last step's start: recomputed there

    # ------------------------------------------------------------------ truth
    def true_jacobian(self) -> np.ndarray:
        """True image Jacobian ``dx_o/dtheta`` with the target held still, (4, n) [px/rad].

        From MuJoCo's ``mj_jac``: the world velocity ``dp`` of a point fixed to the flange at the
        target ``p``; in camera frame ``dp_c = -R_c^T dp``, and ``u = f x / z + c_x`` gives
        ``du = f (dx z - x dz) / z^2`` (likewise ``v``).
        """
        s = self.scene
        p = self.target_position()
        jacp = np.zeros((3, self.model.nv))
        mujoco.mj_jac(self.model, self.data, jacp, None, p, s.flange_id)
        dp = jacp[:, s.dof_adr]  # (3, n) [m/rad]
        f = self.camera.f
        J = np.zeros((4, self.n_joints))
        for row, T_wc in zip((0, 2), self._pose()[1]):
            R_cw = inv_T(T_wc)[:3, :3]
            x, y, z = R_cw @ (p - T_wc[:3, 3])
            dpc = -R_cw @ dp  # (3, n)
            J[row] = f * (dpc[0] * z - x * dpc[2]) / z**2
            J[row + 1] = f * (dpc[1] * z - y * dpc[2]) / z**2
        return J

    # ------------------------------------------------------------------ the kinematic renderer's scene
    def background_plane(self):
        """The wall (as the kinematic world's; MuJoCo renders it from :mod:`.scene`)."""
        return super().background_plane()
