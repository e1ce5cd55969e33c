"""The stereo rig as two MuJoCo cameras on the flange, and their pinhole model.

Axes: the project's cameras (:mod:`avs_viz.world.camera`) follow OpenCV (x right, y down,
looking along +z); MuJoCo's look along -z with y up and x right. The two differ by a half turn
about x, ``R_mj = R_cv diag(1, -1, -1)``, at the same optical centre.

Intrinsics: MuJoCo's image spans the vertical field of view ``fovy = 2 atan(h / (2 f))``
edge to edge, so with ``fovy`` alone its principal point is the image's geometric centre,
``((w - 1) / 2, (h - 1) / 2)`` in OpenCV's pixel-centre convention (pixel ``(u, v)`` has its
centre at ``(u, v)``). The project's :class:`~avs_viz.world.camera.PinholeCamera` puts it at
``(w / 2, h / 2)``, half a pixel right and down. ``principal="project"`` (the default) gives
the MuJoCo camera the project's intrinsics through MuJoCo's own ``focalpixel``/``principalpixel``
camera model (the same ``fovy``), so both worlds see a point at the same pixel;
``principal="centre"`` keeps MuJoCo's ``fovy`` camera. Either way the projection used for the
truth (:func:`camera_intrinsics`) is read back from the compiled model, not assumed.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ...errors import ConfigError
from ..camera import PinholeCamera, StereoRig

#: OpenCV camera axes to MuJoCo's (and back: it is its own inverse)
CV_TO_MJ = np.diag([1.0, -1.0, -1.0])

PRINCIPAL = ("project", "centre")
CAMERA_NAMES = ("left", "right")


def fovy_deg(f_px: float, height_px: int) -> float:
    """Vertical field of view [deg] of a focal length ``f_px`` [px] over ``height_px`` [px]."""
    return float(np.degrees(2.0 * np.arctan2(height_px / 2.0, f_px)))


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    return q


def add_stereo_cameras(
    body: mujoco.MjsBody, T_flange_rig: np.ndarray, rig: StereoRig, principal: str = "project"
) -> tuple[str, str]:
    """The rig's left and right cameras on the flange body, posed as
    ``T_flange_rig @ rig.T_rig_cam_*`` (OpenCV), in MuJoCo's axes. Returns their names."""
    if principal not in PRINCIPAL:
        raise ConfigError(f"principal must be one of {PRINCIPAL}, got {principal!r}")
    cam = rig.camera
    for name, T_rig_cam in zip(CAMERA_NAMES, (rig.T_rig_cam_left, rig.T_rig_cam_right)):
        T = T_flange_rig @ T_rig_cam
        c = body.add_camera(name=name, pos=T[:3, 3], quat=_quat(T[:3, :3] @ CV_TO_MJ))
        c.fovy = fovy_deg(cam.f, cam.height)
        if principal == "project":
            # MuJoCo's intrinsic camera: sensor in units of the focal length, offsets in pixels
            # (MuJoCo's principal offset moves the principal point by minus its value on both axes)
            cx, cy = cam._fcc[1], cam._fcc[2]
            c.resolution = [cam.width, cam.height]
            c.sensor_size = [cam.width / cam.f, cam.height / cam.f]
            c.focal_length = [1.0, 1.0]
            c.principal_pixel = [(cam.width - 1) / 2.0 - cx, (cam.height - 1) / 2.0 - cy]
    return CAMERA_NAMES


def camera_intrinsics(model: mujoco.MjModel, cam_id: int, width: int, height: int) -> PinholeCamera:
    """The pinhole camera (OpenCV convention, pixel centres at integers) a compiled MuJoCo camera
    images ``width x height`` [px] with: from its ``fovy`` alone, or from its sensor, focal
    length and principal offset when it has a sensor size."""
    sensor = model.cam_sensorsize[cam_id]
    if np.all(sensor > 0):
        fx_l, fy_l, px_l, py_l = model.cam_intrinsic[cam_id]
        fx, fy = fx_l * width / sensor[0], fy_l * height / sensor[1]
        if not np.isclose(fx, fy, rtol=1e-6, atol=0.0):
            raise ConfigError(f"camera {cam_id}: non-square pixels (fx {fx}, fy {fy})")
        cx = (width - 1) / 2.0 - px_l * width / sensor[0]
        cy = (height - 1) / 2.0 - py_l * height / sensor[1]
        return PinholeCamera(f=float(fx), width=width, height=height, cx=float(cx), cy=float(cy))
    f = (height / 2.0) / np.tan(np.radians(model.cam_fovy[cam_id]) / 2.0)
    return PinholeCamera(f=float(f), width=width, height=height, cx=(width - 1) / 2.0, cy=(height - 1) / 2.0)


def camera_pose_cv(data: mujoco.MjData, cam_id: int) -> np.ndarray:
    """World pose of a MuJoCo camera in OpenCV axes, ``T_world_cam`` (4, 4), from
    ``data.cam_xpos`` and ``data.cam_xmat`` (valid after ``mj_kinematics`` and ``mj_camlight``)."""
    T = np.eye(4)
    T[:3, :3] = data.cam_xmat[cam_id].reshape(3, 3) @ CV_TO_MJ
    T[:3, 3] = data.cam_xpos[cam_id]
    return T
