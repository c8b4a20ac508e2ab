"""The filter's input v~d from the camera: marker poses -> base in the surface frame -> the
sole's contact point on the surface -> its world velocity from the known surface motion.

Per frame with a camera pose (pose.py): the base pose in the surface frame follows from the
camera extrinsics (the URDF's camera frame in the IMU frame); each sole's point
r_s = R_cs^T (R_bc^T (p_b,sole - p_bc) - t_cs) in surface coordinates (p_b,sole from the
kinematics interpolated at the frame time); its world velocity is the surface's
v_s + w_s x R_s r_s plus the belt R_s u_belt (surface.csv at the frame time,
SurfaceAt.point_velocity). Covariance: the PnP covariance pushed through r_s (numerical
Jacobian) and w_s x R_s, plus the surface orientation noise times the belt speed. A frame
without a pose gives no sample.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import LogFormatError
from ..lie import hat
from ..streams import FootVelocityStream, WalkingLog
from .markers import camera_model, marker_map
from .pose import CameraPoses, PoseReport, estimate_camera_poses

VELOCITY_STD_FLOOR = 0.002   # m/s: the filter's v~d noise is never taken below this


@dataclass(frozen=True)
class CameraFootVelocity:
    stream: FootVelocityStream   # (N, F, 3) world velocity of each sole's contact point
    std: np.ndarray              # (N, F, 3) its standard deviation
    r_surface_sole: np.ndarray   # (N, F, 3) the contact points in the surface frame
    poses: CameraPoses
    report: PoseReport

    def noise_std(self) -> float:
        """One per-sample std for the filter: the RMS of the per-axis stds, floored."""
        if self.std.size == 0:
            return VELOCITY_STD_FLOOR
        return float(max(np.sqrt(np.mean(self.std ** 2)), VELOCITY_STD_FLOOR))


def _points_in_surface(rvec, t_cs, x_camera):
    """(F, 3) surface-frame points of camera-frame points x_camera (F, 3) for one pose."""
    import cv2
    R = cv2.Rodrigues(np.asarray(rvec, float))[0]
    return (x_camera - t_cs) @ R


def camera_foot_velocity(log: WalkingLog, poses: CameraPoses | None = None,
                         report: PoseReport | None = None) -> CameraFootVelocity:
    """v~d of every foot at the frames with a camera pose (poses from aruco.csv unless given)."""
    from ..inekf.inputs import interp_columns, belt_velocity_surface, kinematics_from_log, surface_at
    camera = camera_model(log.metadata.camera)
    if poses is None:
        if log.aruco is None:
            raise LogFormatError("aruco.csv: not found (run `drs-smoother detect LOG` on the camera frames)")
        poses, report = estimate_camera_poses(log.aruco, camera, marker_map(log.metadata.markers))
    robot = log.robot_model() if log.metadata.robot is not None else None
    if robot is None:
        raise LogFormatError("metadata.json: robot (URDF) is needed for the camera extrinsics")
    R_bc, p_bc = robot.frame_pose_in_imu(camera.frame, np.zeros(robot.nq))
    kin = kinematics_from_log(log, 0.0)
    t = poses.t
    F = len(log.foot_names)
    p_bs = interp_columns(t, kin.t, kin.p_base_sole.reshape(len(kin.t), -1)).reshape(len(t), F, 3)
    x_cam = np.einsum("ji,nfj->nfi", R_bc, p_bs - p_bc)                # R_bc^T (p - p_bc)
    r = np.einsum("nji,nfj->nfi", poses.R_camera_surface, x_cam - poses.t_camera_surface[:, None])
    surf = surface_at(log, t)
    u_belt = belt_velocity_surface(log)
    x_world = surf.p[:, None] + np.einsum("nij,nfj->nfi", surf.R, r)
    v = np.stack([surf.point_velocity(x_world[:, f], u_belt) for f in range(F)], axis=1)
    # covariance: numerical Jacobian of r_s in [rvec, tvec]
    std = np.empty_like(v)
    so = log.metadata.noise.get("surface_orientation", 0.0) * np.linalg.norm(u_belt)
    eps = 1e-6
    for n in range(len(t)):
        J = np.empty((F, 3, 6))
        for k in range(6):
            d = np.zeros(6)
            d[k] = eps
            plus = _points_in_surface(poses.rvec[n] + d[:3], poses.t_camera_surface[n] + d[3:], x_cam[n])
            minus = _points_in_surface(poses.rvec[n] - d[:3], poses.t_camera_surface[n] - d[3:], x_cam[n])
            J[:, :, k] = (plus - minus) / (2 * eps)
        M = hat(surf.w[n]) @ surf.R[n]
        cov_v = np.einsum("ij,fjk,kl,fml,nm->fin", M, J, poses.cov[n], J, M)
        std[n] = np.sqrt(np.maximum(np.einsum("fii->fi", cov_v), 0.0) + so ** 2)
    return CameraFootVelocity(FootVelocityStream(t, v), std, r, poses, report or PoseReport())
