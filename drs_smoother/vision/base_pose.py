"""The camera as a measurement of the base's pose: marker poses -> base in the surface frame ->
base in the world (docs/model.md, "Camera base pose").

Per frame with a camera pose (pose.py: X_camera = R_cs X_surface + t_cs) and the camera
extrinsics (the URDF's camera frame in the IMU frame, R_bc, p_bc: X_base = R_bc X_camera + p_bc):
    R_sb = R_cs^T R_bc^T,  p_sb = -R_cs^T (R_bc^T p_bc + t_cs)          (base in the surface frame)
    R_wb = R_ws R_sb,      p_wb = p_ws + R_ws p_sb                       (surface.csv at the frame time)
Covariance over [n_R (world rotation error, R_meas = Exp(n_R) R), position]: the PnP covariance of
[rvec, tvec] through a central-difference Jacobian, plus the surface orientation noise (metadata
'surface_orientation') through [I; -(R_ws p_sb)^]. A frame without a pose gives no sample.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import LogFormatError
from ..lie import hat, so3_log
from ..streams import BasePoseStream, WalkingLog
from .markers import camera_model, marker_map
from .pose import PoseReport, estimate_camera_poses


@dataclass(frozen=True)
class CameraBasePoses:
    stream: BasePoseStream
    p_surface_base: np.ndarray     # (N, 3) the base origin in the surface frame
    R_surface_base: np.ndarray     # (N, 3, 3)
    report: PoseReport

    def std_summary(self) -> tuple[float, float]:
        """(median rotation std (rad), median position std (m)) over the frames (RMS over the axes)."""
        if not len(self.stream.t):
            return float("nan"), float("nan")
        diag = np.einsum("nii->ni", self.stream.cov)
        return (float(np.median(np.sqrt(diag[:, :3].mean(axis=1)))),
                float(np.median(np.sqrt(diag[:, 3:].mean(axis=1)))))


def _base_in_surface(rvec, t_cs, R_bc, p_bc):
    """(R_sb, p_sb) of one camera pose [rvec, t_cs]."""
    import cv2
    R_cs = cv2.Rodrigues(np.asarray(rvec, float))[0]
    return R_cs.T @ R_bc.T, -R_cs.T @ (R_bc.T @ p_bc + t_cs)


def camera_base_poses(log: WalkingLog) -> CameraBasePoses:
    """The base's world pose at every frame of aruco.csv with a camera pose."""
    from ..inekf.inputs import surface_at
    if log.aruco is None:
        raise LogFormatError("aruco.csv: not found (run `drs-smoother detect LOG` on the camera frames)")
    if log.metadata.robot is None:
        raise LogFormatError("metadata.json: robot (URDF) is needed for the camera extrinsics")
    if log.surface is None:
        raise LogFormatError("surface.csv: missing: the camera's base pose in the world needs the surface's pose")
    camera = camera_model(log.metadata.camera)
    poses, report = estimate_camera_poses(log.aruco, camera, marker_map(log.metadata.markers))
    robot = log.robot_model()
    R_bc, p_bc = robot.frame_pose_in_imu(camera.frame, np.zeros(robot.nq))
    N = len(poses.t)
    surf = surface_at(log, poses.t)
    s_surf = float(log.metadata.noise.get("surface_orientation", 0.0))
    R_sb, p_sb = np.empty((N, 3, 3)), np.empty((N, 3))
    R_wb, p_wb, cov = np.empty((N, 3, 3)), np.empty((N, 3)), np.empty((N, 6, 6))
    for n in range(N):
        R_sb[n], p_sb[n] = _base_in_surface(poses.rvec[n], poses.t_camera_surface[n], R_bc, p_bc)
        R_wb[n], p_wb[n], cov[n] = base_pose_in_world(poses.rvec[n], poses.t_camera_surface[n], poses.cov[n],
                                                      surf.R[n], surf.p[n], R_bc, p_bc, s_surf)
    return CameraBasePoses(BasePoseStream(poses.t.copy(), R_wb, p_wb, cov), p_sb, R_sb, report)


def base_pose_in_world(rvec, t_cs, cov_pnp, R_ws, p_ws, R_bc, p_bc, surface_std_rad: float):
    """(R_wb, p_wb, cov) of one camera pose [rvec, t_cs] with its PnP covariance (6, 6), the surface's pose
    and its orientation noise std: cov over [n_R (world), position], the PnP part through a central-difference
    Jacobian, the surface's through [I; -(R_ws p_sb)^] (module docstring)."""
    R_sb, p_sb = _base_in_surface(rvec, t_cs, R_bc, p_bc)
    R_wb, p_wb = R_ws @ R_sb, p_ws + R_ws @ p_sb
    J = np.empty((6, 6))
    x0 = np.concatenate([rvec, t_cs])
    eps = 1e-6
    for k in range(6):
        out = []
        for sign in (1.0, -1.0):
            x = x0.copy()
            x[k] += sign * eps
            R, p = _base_in_surface(x[:3], x[3:], R_bc, p_bc)
            out.append(np.concatenate([so3_log(R_ws @ R @ R_wb.T), R_ws @ p]))
        J[:, k] = (out[0] - out[1]) / (2 * eps)
    G = np.vstack([np.eye(3), -hat(R_ws @ p_sb)])
    C = J @ np.asarray(cov_pnp, float) @ J.T + surface_std_rad ** 2 * G @ G.T
    return R_wb, p_wb, 0.5 * (C + C.T)
