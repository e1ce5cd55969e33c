"""The simulated world: the only code that holds the ground truth.

An arm (Pinocchio) carries a toed-in stereo rig on its flange; stationary landmarks and
calibration marks stand about 1.4 m in front; a target about 1.5 m away is moved along a
path the controller does not know. The world drives the joints through the plant of real
hardware (:class:`~avs_viz.world.plant.JointPlant`: lag, acceleration bound, a delay in
seconds; ideal by default), projects or renders what the cameras see (through the lens's
distortion, over the exposure), and answers evaluation questions (true feature, true VSTIF,
true image Jacobian) that are never fed back to the controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..interface import JointLimits, StepCheck
from .camera import PinholeCamera, StereoRig, inv_T, make_T, project_cw, world_to_cam
from .config import WorldConfig
from .lens import distort_px
from .markers import BackgroundPlane, Marker
from .paths import LinePath
from .plant import JointPlant, PlantStep, exposure_times
from .robot import Arm
from .scenario import FIXED, Scenario

# ---------------------------------------------------------------------------- paths
#: the paths along one direction, which a finite ``target_accel`` turns into a :class:`LinePath`
LINE_PATHS = ("line", "depth")


class TargetPath:
    """A closed curve traversed at constant speed (arc-length parametrised).

    Args:
        points: samples of the closed curve relative to its start, (S, 3) [m]; the first
            sample is the start (offset zero).
    """

    def __init__(self, kind: str, points: np.ndarray):
        self.kind = kind
        pts = np.vstack([points, points[:1]])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        self._s = np.concatenate([[0.0], np.cumsum(seg)])
        self._pts = pts
        self.length = float(self._s[-1])

    def offset(self, distance: float) -> np.ndarray:
        """Offset from the start after travelling ``distance`` [m] along the path, (3,)."""
        if self.length <= 0:
            return np.zeros(3)
        s = distance % self.length
        i = int(np.searchsorted(self._s, s, side="right")) - 1
        i = min(max(i, 0), len(self._s) - 2)
        w = (s - self._s[i]) / max(self._s[i + 1] - self._s[i], 1e-15)
        return (1 - w) * self._pts[i] + w * self._pts[i + 1]


def make_path(
    kind: str,
    amplitude: float,
    lateral: np.ndarray,
    up: np.ndarray,
    forward: np.ndarray,
    rng: np.random.Generator,
    samples: int = 4096,
    mirror: float = 1.0,
) -> TargetPath:
    """Target paths through the start point.

    ``line``: back and forth along ``lateral`` over +-amplitude (the paper's experiment);
    ``depth``: back and forth along ``forward``, towards and away from the rig, over
    +-amplitude (the disparity and the VSTIF's ``d`` move); ``circle``: radius ``amplitude``
    around the start, reached along a radius; ``eight``: a lemniscate of Gerono, +-amplitude
    wide; ``random``: a smooth closed curve of random harmonics within about +-amplitude
    laterally, +-0.7 amplitude vertically and +-0.1 m in depth; ``lissajous``: a 3-D Lissajous
    curve, +-amplitude laterally, +-0.6 amplitude vertically, +-0.5 amplitude in depth.
    ``mirror = -1`` traverses the path the other way round (its first axis mirrored).
    """
    A = amplitude
    if kind in LINE_PATHS:
        y = mirror * np.array([0.0, A, 0.0, -A])
        pts = np.outer(y, lateral if kind == "line" else forward)
        return TargetPath(kind, pts)
    phi = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    if kind == "circle":
        # out from the start along the lateral axis, once around, and back: a closed loop
        leg = np.linspace(0.0, A, 64, endpoint=False)
        a = np.concatenate([leg, A * np.cos(phi), A - leg])
        b = np.concatenate([np.zeros_like(leg), A * np.sin(phi), np.zeros_like(leg)])
        c = np.zeros_like(a)
    elif kind == "eight":
        a, b, c = A * np.sin(phi), 0.5 * A * np.sin(2 * phi), np.zeros_like(phi)
    elif kind == "lissajous":
        a, b, c = A * np.sin(phi), 0.6 * A * np.sin(2 * phi), 0.5 * A * np.sin(3 * phi)
    elif kind == "random":
        comps = []
        for scale in (A, 0.7 * A, 0.1):
            f = np.zeros_like(phi)
            for k in range(1, 5):
                amp, ph = rng.normal() / k, rng.uniform(0, 2 * np.pi)
                f += amp * (np.sin(k * phi + ph) - np.sin(ph))
            comps.append(scale * f / max(np.abs(f).max(), 1e-9))
        a, b, c = comps
    else:
        raise ValueError(f"unknown path {kind!r}")
    pts = np.outer(mirror * a, lateral) + np.outer(b, up) + np.outer(c, forward)
    return TargetPath(kind, pts)


# ---------------------------------------------------------------------------- world
@dataclass(frozen=True)
class Projection:
    """Where everything projects at one instant (truth)."""

    target_left: np.ndarray  # (2,)
    target_right: np.ndarray  # (2,)
    target_visible: bool
    landmarks_left: np.ndarray  # (L, 2)
    landmarks_right: np.ndarray  # (L, 2)
    landmarks_visible: np.ndarray  # (L,)
    calibration_left: np.ndarray  # (C, 2)
    calibration_right: np.ndarray  # (C, 2)
    calibration_visible: np.ndarray  # (C,)


class World:
    """Arm, rig, marks and target: the ground truth of one simulated run.

    Args:
        config: the world's settings.
        rng: the world's random generator (scene layout, random path).
        dt: simulation step [s].
        latency_ticks: the controller's latency; the true delay when ``config.plant_delay_s``
            is ``None`` (the ideal world, where the controller is told the truth).
    """

    #: sub-frames over the exposure a renderer averages (motion blur); geometric vision projects at its midpoint
    EXPOSURE_SUBFRAMES = 4

    def __init__(
        self,
        config: WorldConfig,
        rng: np.random.Generator,
        dt: float = 1.0 / 30.0,
        latency_ticks: int = 1,
        scenario: Scenario = FIXED,
    ):
        self.config = config
        self.scenario = scenario
        self.dt = dt
        self.arm = Arm(config.arm)
        cam = PinholeCamera(f=config.focal_px, width=config.width, height=config.height)
        self.rig = StereoRig(camera=cam, baseline=config.baseline, vergence_distance=config.vergence_m)
        self.camera = cam

        # start pose: the flange at the arm's start position, looking along world +x
        spec = self.arm.spec
        p_rig0 = np.array(spec.start_position, dtype=float)
        forward = np.array([1.0, 0.0, 0.0])
        q_seed = np.array(spec.q_seed) if scenario.posture is None else np.array(spec.q_seed) + scenario.posture
        q0 = self.arm.ik_look(p_rig0, forward, q_seed)
        T_world_flange0 = self.arm.fk(q0)
        # rig axes (OpenCV): x right (world -y), y down (world -z), z forward (world +x)
        R_world_rig0 = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], forward])
        self.T_world_rig0 = make_T(R_world_rig0, p_rig0)
        self.T_flange_rig = inv_T(T_world_flange0) @ self.T_world_rig0
        self.q0 = q0
        self.q = q0.copy()
        self.lateral = R_world_rig0[:, 0]  # world direction of image +x
        self.up = -R_world_rig0[:, 1]
        self.forward = forward

        # target: starts on the rig axis at target_distance, path through that point
        self.target_start = p_rig0 + (config.target_distance + scenario.target_offset) * forward
        self.path = make_path(
            config.path, config.amplitude_m, self.lateral, self.up, forward, rng, mirror=scenario.direction
        )
        if config.path in LINE_PATHS and np.isfinite(config.target_accel):
            self.path = self._line_path(self.speed_m_s, config.target_accel)
        k, rot = scenario.ring_scale, scenario.ring_rotation
        self.landmarks = self._ring(
            rng, config.landmarks, config.landmark_distance, (0.48 * k, 0.68 * k), scenario.depth_spread, rot
        )
        self.calibration = self._ring(
            rng,
            config.calibration_marks,
            config.landmark_distance,
            (0.55 * k, 0.8 * k),
            0.35,
            rot + np.pi / max(config.calibration_marks, 1),
        )
        self.landmarks0 = self.landmarks.copy()
        self.t = 0.0
        self.t_track = 0.0  # time since the target started moving [s]
        #: where on its path the target starts (the scenario's phase): a distance [m] along a
        #: closed path; a :class:`LinePath`'s is in its time origin
        self.path_start = scenario.phase * self.path.length if isinstance(self.path, TargetPath) else 0.0
        self.path_distance = self.path_start
        self.target_moving = False
        self.last_step = StepCheck()  # what the last step had to correct (none yet)
        self.latency_ticks = latency_ticks
        self.plant = JointPlant(config.plant_config, self.joint_limits(), config.plant_config.delay(dt, latency_ticks))
        self.last_plant_step: PlantStep | None = None
        #: joints at the exposure's sample times of the image taken now, (K, n) [rad]; ``None``:
        #: no exposure (or no step yet: the arm stood still before)
        self.exposure_q: np.ndarray | None = None
        self._pose_cache: tuple | None = None  # (q bytes, T_world_rig, camera poses, world-to-camera)
        self._target_cache: tuple | None = None  # (path, distance, position)
        self._target_marker = None

    def _line_direction(self) -> np.ndarray:
        """The world direction of a line path's ``+y`` (mirrored by the scenario's direction)."""
        axis = self.lateral if self.config.path == "line" else self.forward
        return self.scenario.direction * axis

    def _line_path(self, speed: float, accel: float, t0: float = 0.0) -> LinePath:
        """The config's line (``line``, ``depth``) at ``speed`` [m/s] with reversals at ``accel``
        [m/s^2], its time origin ``t0`` [s] moved back by the scenario's phase of a period."""
        A = self.config.amplitude_m
        period = 2.0 * (2.0 * A / speed + speed / accel) if speed > 0 else 0.0
        return LinePath(A, self._line_direction(), speed, accel, t0=t0 - self.scenario.phase * period)

    def set_path(self, kind: str, rng: np.random.Generator) -> None:
        """A new target path; the target restarts at its start point."""
        self.path = make_path(
            kind, self.config.amplitude_m, self.lateral, self.up, self.forward, rng, mirror=self.scenario.direction
        )
        if kind in LINE_PATHS and np.isfinite(self.config.target_accel):
            self.path = self._line_path(self.speed_m_s, self.config.target_accel, t0=self.t_track)
        self.path_start = self.path_distance = 0.0

    def retimed_line(self, speed_mm_s: float, target_accel: float) -> LinePath | None:
        """The line path at a new speed [mm/s] and reversal acceleration [m/s^2], the target where it
        is now and moving the same way (:meth:`LinePath.retimed`); ``None`` when the path is not a
        line, or stays the instant line it is. Raises ``ConfigError`` (nothing changes) for a speed
        the acceleration cannot reach. Install it with :meth:`set_line`."""
        if self.config.path not in LINE_PATHS:
            return None
        v = speed_mm_s / 1000.0
        path = self.path
        d = self._line_direction()
        if not isinstance(path, LinePath):
            if not np.isfinite(target_accel):
                return None
            # the instant line as a LinePath at the target's place on it: same position and direction
            old_v = self.speed_m_s
            if old_v > 0:
                path = LinePath(self.config.amplitude_m, d, old_v, np.inf, t0=self.t_track - self.path_distance / old_v)
            else:
                y = float(self.path.offset(self.path_distance) @ d)
                path = LinePath(self.config.amplitude_m, d, 0.0, np.inf, hold=y)
        return path.retimed(v, self.t_track, accel=target_accel)

    def set_line(self, path: LinePath) -> None:
        """Install a path from :meth:`retimed_line` (between ticks)."""
        self.path = path

    def _ring(self, rng, count, distance, radius, depth_spread, phase) -> np.ndarray:
        """Marks on a ring around the target's path, facing the rig (not coplanar)."""
        if count == 0:
            return np.zeros((0, 3))
        ang = phase + 2 * np.pi * (np.arange(count) + rng.uniform(-0.25, 0.25, count)) / count
        r = rng.uniform(*radius, count)
        depth = distance + rng.uniform(-depth_spread, depth_spread, count)
        p0 = self.T_world_rig0[:3, 3]
        return (
            p0
            + np.outer(depth, self.forward)
            + np.outer(1.25 * r * np.cos(ang), self.lateral)
            + np.outer(0.95 * r * np.sin(ang), self.up)
        )

    # ------------------------------------------------------------------ state
    @property
    def n_joints(self) -> int:
        return self.arm.nq

    def joint_limits(self) -> JointLimits:
        """The arm's published joint limits, as a robot controller would be given them."""
        return JointLimits(self.arm.lower.copy(), self.arm.upper.copy(), self.arm.velocity_limit.copy())

    def _pose(self, q: np.ndarray | None = None) -> tuple:
        """``(T_world_rig, (T_world_cam_left, T_world_cam_right), [cw_left; cw_right] (6, 4))`` of
        joints ``q`` (default: now), read-only; kept for the last ``q`` (a tick asks for it
        several times)."""
        q = self.q if q is None else np.asarray(q, dtype=float)
        key = q.tobytes()
        cached = self._pose_cache
        if cached is not None and cached[0] == key:
            return cached[1]
        T = self.arm.fk(q) @ self.T_flange_rig
        poses = self.rig.camera_poses(T)
        views = np.vstack([world_to_cam(P) for P in poses])  # (6, 4): left rows 0-2, right 3-5
        for a in (T, *poses, views):
            a.setflags(write=False)
        self._pose_cache = (key, (T, poses, views))
        return self._pose_cache[1]

    def T_world_rig(self, q: np.ndarray | None = None) -> np.ndarray:
        return self._pose(q)[0].copy()

    def target_position(self, distance: float | None = None) -> np.ndarray:
        """The target's position [m], (3,): now, or (instant line, circle, eight, random) after
        ``distance`` [m] along its path; a :class:`LinePath` (finite reversals) reads the
        target's clock ``t_track`` instead (``distance`` is then a time [s])."""
        line = isinstance(self.path, LinePath)
        d = (self.t_track if line else self.path_distance) if distance is None else distance
        cached = self._target_cache
        if cached is None or cached[0] is not self.path or cached[1] != d:
            off = self.path.offset_at(d) if line else self.path.offset(d)
            cached = self._target_cache = (self.path, d, self.target_start + off)
        return cached[2].copy()

    def target_back(self, seconds: float) -> np.ndarray:
        """Where the target was ``seconds`` [s] ago, (3,) [m] (it stood still before tracking began)."""
        if not self.target_moving or seconds <= 0.0:
            return self.target_position()
        if isinstance(self.path, LinePath):
            return self.target_position(max(self.t_track - seconds, 0.0))
        return self.target_position(max(self.path_distance - self.speed_m_s * seconds, self.path_start))

    def exposure_state(self, samples: int) -> tuple[np.ndarray, np.ndarray]:
        """Joints (K, n) [rad] and target positions (K, 3) [m] at ``samples`` times spread over
        the exposure of the image taken now (:func:`~avs_viz.world.plant.exposure_times`;
        ``samples = 1``: its midpoint). Without exposure: the state now, (1, n) and (1, 3)."""
        e = self.config.exposure_s
        if e <= 0.0:
            return self.q[None].copy(), self.target_position()[None]
        times = exposure_times(self.t, e, samples)
        q = self._exposure_q(times)
        back = self.t - times  # [s] (K,)
        if self.target_moving and isinstance(self.path, LinePath) and (back > 0.0).all():
            # target_back of each, in one pass along the line (the same numbers)
            return q, self.target_start + self.path.offset_at(np.maximum(self.t_track - back, 0.0))
        return q, np.array([self.target_back(s) for s in back.tolist()])

    def _exposure_q(self, times: np.ndarray) -> np.ndarray:
        """Joints at ``times`` within the last tick (from the plant's closed form; before the tick
        began, or before any step, the pose at its start)."""
        got = self.exposure_q
        if got is None:
            return np.repeat(self.q[None], len(times), axis=0)
        near = np.abs(times[:, None] - got[0][None, :]) <= 1e-12  # (K, stored)
        if not near.any(axis=1).all():
            return np.repeat(self.q[None], len(times), axis=0)
        return got[1][near.argmax(axis=1)]

    def _project(self, q: np.ndarray | None, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(uv_left, z_left, uv_right, z_right)`` of world points (N, 3) seen from joints ``q``,
        where the cameras image them: the pinhole projection, then the lens's radial distortion
        (``distortion_k1``, :func:`~avs_viz.world.lens.distort_px`; 0: the pinhole alone)."""
        uv, z = project_cw(self.camera._fcc, self._pose(q)[2], pts)
        k1 = self.config.distortion_k1
        if k1 != 0.0:
            uv = distort_px(uv, self.camera.f, self.camera._fcc[3], k1)
        return uv[:, 0], z[:, 0], uv[:, 1], z[:, 1]

    @property
    def speed_m_s(self) -> float:
        return self.config.speed_mm_s / 1000.0

    def retune_plant(self, latency_ticks: int | None = None) -> None:
        """Take the plant settings of :attr:`config` (and the controller's latency, the true delay
        when ``plant_delay_s`` is ``None``) between ticks."""
        if latency_ticks is not None:
            self.latency_ticks = latency_ticks
        pc = self.config.plant_config
        self.plant.retune(pc, pc.delay(self.dt, self.latency_ticks))

    def step(self, u: np.ndarray | None = None) -> None:
        """Advance the world by one step: the joints through the plant, within the arm's limits.

        ``u``: a joint-velocity command that moves the arm from now on (queued to take effect
        now, whatever the plant's delay); ``None``: the commands queued with
        ``plant.command(u, t_image)`` (the closed loop, whose commands take effect a delay after
        their image). The drives correct what a real arm's would: a non-finite command is
        ignored (the joints hold), a speed above a joint's velocity limit is clipped to it, and a
        motion past a joint limit stops at the limit. What they had to correct is in
        :attr:`last_step` (:class:`StepCheck`; with the ideal drive measured on the command as
        given, before those clamps).
        """
        if u is not None:
            self.plant.command(u, self.t - self.plant.delay_s)
        e = self.config.exposure_s
        times = None
        if e > 0.0:  # the renderer's sub-frames and geometric vision's midpoint
            t1 = self.t + self.dt
            times = np.concatenate([exposure_times(t1, e, self.EXPOSURE_SUBFRAMES), exposure_times(t1, e, 1)])
        st = self.plant.advance(self.q, self.t, self.dt, at=times)
        self.last_plant_step = st
        self.last_step = StepCheck(st.finite, st.speed_frac, st.excess_rad)
        self.exposure_q = None if times is None else (times, st.q_at)
        self.q = st.q
        self.t += self.dt
        if self.target_moving:
            self.path_distance += self.speed_m_s * self.dt
            self.t_track += self.dt
            c = self.config
            if c.moving_landmark is not None and self.t_track > c.moving_landmark_start:
                moved = (self.t_track - c.moving_landmark_start) * c.moving_landmark_speed_mm_s / 1000.0
                self.landmarks[c.moving_landmark] = self.landmarks0[c.moving_landmark] + moved * self.lateral

    def hidden_masks(self) -> tuple[bool, np.ndarray]:
        """Injected occlusions now: (target hidden, landmarks hidden (L,))."""
        c, t = self.config, self.t_track
        if not c.occlusions:
            return False, np.zeros(len(self.landmarks), dtype=bool)
        lm = np.array([c.hidden("landmark", i, t) for i in range(len(self.landmarks))], dtype=bool)
        return c.hidden("target", 0, t), lm

    # ------------------------------------------------------------------ truth
    def project(
        self,
        q: np.ndarray | None = None,
        target: np.ndarray | None = None,
        margin: float = 12.0,
        calibration: bool = True,
    ) -> Projection:
        """True projections of target, landmarks and (unless ``calibration=False``: empty)
        calibration marks."""
        p_t = self.target_position() if target is None else np.asarray(target, dtype=float)
        pts = np.vstack([p_t[None], self.landmarks, self.calibration] if calibration else [p_t[None], self.landmarks])
        uv_l, z_l, uv_r, z_r = self._project(q, pts)
        vis = self.camera.in_image(np.stack([uv_l, uv_r]), np.stack([z_l, z_r]), margin).all(axis=0)
        L = len(self.landmarks)
        return Projection(
            uv_l[0],
            uv_r[0],
            bool(vis[0]),
            uv_l[1 : 1 + L],
            uv_r[1 : 1 + L],
            vis[1 : 1 + L],
            uv_l[1 + L :],
            uv_r[1 + L :],
            vis[1 + L :],
        )

    def true_feature(self, q: np.ndarray | None = None, target: np.ndarray | None = None) -> np.ndarray:
        """True target feature ``[x1, y1, x2, y2]`` [px]."""
        p_t = self.target_position() if target is None else np.asarray(target, dtype=float)
        return self.true_features(p_t[None], q)[0]

    def true_features(self, points: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
        """True features ``[x1, y1, x2, y2]`` [px] of world points (K, 3), (K, 4)."""
        uv_l, _, uv_r, _ = self._project(q, np.asarray(points, dtype=float))
        return np.concatenate([uv_l, uv_r], axis=1)

    def true_jacobian(self) -> np.ndarray:
        """True image Jacobian ``dx_o/dtheta`` with the target held still, (4, n) [px/rad].

        Analytic: with the flange's world-aligned Jacobian ``(v, w)`` (origin ``o``), a
        still point ``p`` moves in camera frame as ``dp_c = -R_c^T (v + w x (p - o))``,
        and ``u = f x/z + c_x`` gives ``du = f (dx z - x dz) / z^2`` (likewise ``v``).
        """
        pin = self.arm.pin
        arm = self.arm
        q = self.q
        pin.forwardKinematics(arm.model, arm.data, q)
        pin.updateFramePlacement(arm.model, arm.data, arm.flange_id)
        Jf = pin.computeFrameJacobian(arm.model, arm.data, q, arm.flange_id, pin.LOCAL_WORLD_ALIGNED)  # (6, n)
        Rb = arm.T_world_base[:3, :3]
        v, w = Rb @ Jf[:3], Rb @ Jf[3:]
        o = arm.T_world_base[:3, :3] @ arm.data.oMf[arm.flange_id].translation + arm.T_world_base[:3, 3]
        p = self.target_position()
        dp_world = v + np.cross(w.T, p - o).T  # (3, n): velocity of a point fixed to the flange at p
        f = self.camera.f
        J = np.zeros((4, self.n_joints))
        for row, T_wc in zip((0, 2), self._pose()[1]):
            R = T_wc[:3, :3]
            pc = R.T @ (p - T_wc[:3, 3])
            dpc = -R.T @ dp_world  # (3, n)
            x, y, z = pc
            J[row] = f * (dpc[0] * z - x * dpc[2]) / z**2
            J[row + 1] = f * (dpc[1] * z - y * dpc[2]) / z**2
        return J

    # ------------------------------------------------------------------ rendering
    def background_plane(self):
        """A large cluttered wall behind the scene, facing the rig."""
        p0 = self.T_world_rig0[:3, 3]
        return BackgroundPlane(p0 + 3.2 * self.forward, -self.forward, self.up, 12.0, 9.0)

    def static_markers(self) -> list:
        """Landmark and calibration markers (they never move), facing the rig's start position."""
        p0 = self.T_world_rig0[:3, 3]
        out = []
        for kind, pts in (("landmark", self.landmarks), ("calibration", self.calibration)):
            for i, p in enumerate(pts):
                n = p0 - p
                out.append(Marker(p, n / np.linalg.norm(n), self.config.marker_size, kind, i, up=self.up))
        return out

    def scene_markers(self, static: list) -> list:
        """The markers in view now: ``static`` (from :meth:`static_markers`; pass the same
        objects every tick, a renderer keeps their geometry) without the occluded ones, the
        moving landmark where it has got to, and the target unless it is occluded."""
        t_hidden, lm_hidden = self.hidden_masks()
        moving = self.config.moving_landmark
        out = []
        for m in static:
            if m.kind == "landmark":
                if lm_hidden[m.index]:
                    continue
                if m.index == moving:
                    m = m.moved_to(self.landmarks[m.index])
            out.append(m)
        if not t_hidden:
            out.append(self.target_marker())
        return out

    def target_marker(self):
        p = self.target_position()
        size = self.config.target_size
        if self._target_marker is None or self._target_marker.size != size:
            self._target_marker = Marker(p, -self.forward, size, "target", 0, up=self.up)
            return self._target_marker
        return self._target_marker.moved_to(p)

    @property
    def drawing_arm(self) -> Arm:
        """The arm model the demo draws the links with (at :attr:`q`): here the world's own."""
        return self.arm

    def camera_poses(self) -> tuple[np.ndarray, np.ndarray]:
        T_l, T_r = self._pose()[1]
        return T_l.copy(), T_r.copy()
