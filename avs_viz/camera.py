"""Pinhole cameras and the stereo rig, as the simulated world knows them (ground truth).

Camera frames follow OpenCV: x right, y down, z along the optical axis. Poses are 4x4
homogeneous matrices named ``T_a_b`` (maps points in frame b to frame a).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def rot_y(angle: float) -> np.ndarray:
    """Rotation about y by ``angle`` [rad]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    Ti = np.eye(4)
    Ti[:3, :3] = R.T
    Ti[:3, 3] = -R.T @ t
    return Ti


@dataclass(frozen=True)
class PinholeCamera:
    """An ideal pinhole camera.

    Attributes:
        f: focal length [px] (square pixels).
        width, height: image size [px].
        cx, cy: principal point [px]; defaults to the image centre.
    """

    f: float = 324.0
    width: int = 640
    height: int = 480
    cx: float | None = None
    cy: float | None = None

    @property
    def K(self) -> np.ndarray:  # (3, 3)
        cx = self.width / 2.0 if self.cx is None else self.cx
        cy = self.height / 2.0 if self.cy is None else self.cy
        return np.array([[self.f, 0.0, cx], [0.0, self.f, cy], [0.0, 0.0, 1.0]])

    @property
    def fov_y(self) -> float:
        """Vertical field of view [rad]."""
        return 2.0 * np.arctan2(self.height / 2.0, self.f)

    def project(self, T_world_cam: np.ndarray, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points.

        Args:
            T_world_cam: camera pose in the world, (4, 4).
            p_world: points, (N, 3) [m].

        Returns:
            ``(uv, z)``: pixel coordinates (N, 2) and depth along the optical axis (N,) [m].
        """
        p = np.atleast_2d(np.asarray(p_world, dtype=float))
        T_cam_world = inv_T(T_world_cam)
        pc = p @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        z = pc[:, 2]
        K = self.K
        with np.errstate(divide="ignore", invalid="ignore"):
            u = K[0, 0] * pc[:, 0] / z + K[0, 2]
            v = K[1, 1] * pc[:, 1] / z + K[1, 2]
        return np.stack([u, v], axis=1), z

    def in_image(self, uv: np.ndarray, z: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Mask of points in front of the camera and inside the image by ``margin`` [px]."""
        return (
            (z > 1e-6)
            & (uv[:, 0] >= margin)
            & (uv[:, 0] <= self.width - 1 - margin)
            & (uv[:, 1] >= margin)
            & (uv[:, 1] <= self.height - 1 - margin)
        )


@dataclass(frozen=True)
class StereoRig:
    """Two equal cameras fixed to each other, each toed in towards a vergence point.

    The rig frame has OpenCV axes; the left camera sits at ``x = -baseline/2``, the right
    at ``x = +baseline/2``, both rotated about y so their optical axes meet on the rig's z
    axis at ``vergence_distance``.

    Attributes:
        camera: the intrinsics shared by both cameras.
        baseline: distance between the optical centres [m].
        vergence_distance: where the optical axes cross [m]; ``inf`` gives a parallel rig.
    """

    camera: PinholeCamera = PinholeCamera()
    baseline: float = 0.1
    vergence_distance: float = 1.5

    @property
    def toe_in(self) -> float:
        """Toe-in angle of each camera [rad]."""
        if not np.isfinite(self.vergence_distance):
            return 0.0
        return float(np.arctan2(self.baseline / 2.0, self.vergence_distance))

    @property
    def T_rig_cam_left(self) -> np.ndarray:
        return make_T(rot_y(self.toe_in), np.array([-self.baseline / 2.0, 0.0, 0.0]))

    @property
    def T_rig_cam_right(self) -> np.ndarray:
        return make_T(rot_y(-self.toe_in), np.array([self.baseline / 2.0, 0.0, 0.0]))

    def camera_poses(self, T_world_rig: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World poses of the left and right cameras for a rig pose."""
        return T_world_rig @ self.T_rig_cam_left, T_world_rig @ self.T_rig_cam_right

    def project(self, T_world_rig: np.ndarray, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Project world points into both cameras: ``(uv_left, z_left, uv_right, z_right)``."""
        T_l, T_r = self.camera_poses(T_world_rig)
        uv_l, z_l = self.camera.project(T_l, p_world)
        uv_r, z_r = self.camera.project(T_r, p_world)
        return uv_l, z_l, uv_r, z_r
