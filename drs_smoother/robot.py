"""Leg kinematics from a URDF with Pinocchio: sole poses in the IMU frame.

The model is loaded fixed-base (the root link is Pinocchio's universe), so
every pose it computes is relative to the root; poses are then re-expressed
in the IMU frame, which may sit anywhere on the robot (offset and rotated,
even behind a joint). For sole F and joint angles q:

    p_imu_sole = R_root_imu^T (p_root_sole - p_root_imu)
    R_imu_sole = R_root_imu^T R_root_sole

Jacobians w.r.t. q (from Pinocchio's LOCAL_WORLD_ALIGNED frame Jacobians,
i.e. root-aligned linear and angular velocity of each frame origin):

    d p_imu_sole / dq = R_root_imu^T (Jv_sole - Jv_imu + (p_sole - p_imu)^ Jw_imu)
    d R_imu_sole / dq : R_imu_sole(q + dq) ~ Exp(J_rot dq) R_imu_sole(q),
                        J_rot = R_root_imu^T (Jw_sole - Jw_imu)

so the encoder-noise covariance of the sole position is J_pos S_q J_pos^T.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .errors import DrsError
from .lie import hat

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class SoleKinematics:
    """Sole poses and Jacobians in the IMU frame, one row per foot (metres, radians)."""

    p_imu_sole: np.ndarray      # (F, 3)
    R_imu_sole: np.ndarray      # (F, 3, 3)
    J_pos: np.ndarray           # (F, 3, nq): d p_imu_sole / d q
    J_rot: np.ndarray           # (F, 3, nq): left (IMU-frame) rotation Jacobian


class RobotModel:
    """A URDF's kinematic tree with a named IMU frame and named sole frames."""

    def __init__(self, urdf_path: str | Path, imu_frame: str, feet: dict[str, str]):
        urdf_path = Path(urdf_path)
        if not urdf_path.is_file():
            raise DrsError(f"{urdf_path}: URDF file not found")
        try:
            self.model = pin.buildModelFromUrdf(str(urdf_path))
        except (RuntimeError, ValueError) as exc:
            raise DrsError(f"{urdf_path}: cannot parse URDF ({str(exc).splitlines()[0]})") from None
        self.data = self.model.createData()
        self.urdf_path = urdf_path
        for frame in [imu_frame, *feet.values()]:
            if not self.model.existFrame(frame):
                raise DrsError(f"{urdf_path}: frame '{frame}' not found in the URDF")
        bad = [n for j, n in zip(self.model.joints[1:], self.model.names[1:]) if j.nq != 1]
        if bad:
            raise DrsError(f"{urdf_path}: joint '{bad[0]}' has {self.model.joints[self.model.getJointId(bad[0])].nq} "
                           "configuration variables; only 1-DOF (revolute, prismatic) joints are supported")
        self.imu_frame = imu_frame
        self.foot_names = list(feet)
        self.sole_frames = [feet[f] for f in self.foot_names]
        self._imu_id = self.model.getFrameId(imu_frame)
        self._sole_ids = [self.model.getFrameId(f) for f in self.sole_frames]
        self.joint_names = list(self.model.names[1:])
        self.nq = self.model.nq

    # ------------------------------------------------------------------ forward kinematics

    def _frame(self, fid: int):
        M = self.data.oMf[fid]
        return M.rotation, M.translation

    def frame_pose_in_imu(self, frame: str, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R_imu_frame, p_imu_frame) of any URDF frame, e.g. the camera."""
        if not self.model.existFrame(frame):
            raise DrsError(f"{self.urdf_path}: frame '{frame}' not found in the URDF")
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        Ri, pi = self._frame(self._imu_id)
        Rf, pf = self._frame(self.model.getFrameId(frame))
        return Ri.T @ Rf, Ri.T @ (pf - pi)

    def sole_poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """p_imu_sole (F, 3) and R_imu_sole (F, 3, 3) for one joint vector q (nq,)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        Ri, pi = self._frame(self._imu_id)
        p = np.empty((len(self._sole_ids), 3))
        R = np.empty((len(self._sole_ids), 3, 3))
        for k, fid in enumerate(self._sole_ids):
            Rs, ps = self._frame(fid)
            p[k] = Ri.T @ (ps - pi)
            R[k] = Ri.T @ Rs
        return p, R

    def sole_poses_batch(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """sole_poses over samples: Q (N, nq) -> p (N, F, 3), R (N, F, 3, 3)."""
        Q = np.asarray(Q, dtype=float)
        p = np.empty((len(Q), len(self._sole_ids), 3))
        R = np.empty((len(Q), len(self._sole_ids), 3, 3))
        for n, q in enumerate(Q):
            p[n], R[n] = self.sole_poses(q)
        return p, R

    def sole_kinematics(self, q: np.ndarray) -> SoleKinematics:
        """Sole poses and their Jacobians w.r.t. q, all in the IMU frame."""
        q = np.asarray(q, dtype=float)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        Ri, pi = self._frame(self._imu_id)
        Ji = pin.getFrameJacobian(self.model, self.data, self._imu_id, _LWA)
        F = len(self._sole_ids)
        p, R = np.empty((F, 3)), np.empty((F, 3, 3))
        Jp, Jr = np.empty((F, 3, self.nq)), np.empty((F, 3, self.nq))
        for k, fid in enumerate(self._sole_ids):
            Rs, ps = self._frame(fid)
            Js = pin.getFrameJacobian(self.model, self.data, fid, _LWA)
            p[k] = Ri.T @ (ps - pi)
            R[k] = Ri.T @ Rs
            # d p_imu_sole / dq = R_i^T (Jv_s - Jv_i + (p_s - p_i)^ Jw_i)
            Jp[k] = Ri.T @ (Js[:3] - Ji[:3] + hat(ps - pi) @ Ji[3:])
            # d R_imu_sole / dq (left, IMU frame) = R_i^T (Jw_s - Jw_i)
            Jr[k] = Ri.T @ (Js[3:] - Ji[3:])
        return SoleKinematics(p, R, Jp, Jr)

    # ------------------------------------------------------------------ inverse kinematics

    def inverse_kinematics(self, p_imu_sole: np.ndarray, R_imu_sole: np.ndarray, q0: np.ndarray,
                           tol_m: float = 1e-10, max_iter: int = 50, damping: float = 1e-12) -> np.ndarray:
        """Joint angles that put every sole at the given IMU-frame pose (damped Newton from q0).

        Raises DrsError when the targets are out of reach (no convergence)."""
        q = np.array(q0, dtype=float)
        for _ in range(max_iter):
            kin = self.sole_kinematics(q)
            F = len(kin.p_imu_sole)
            err = np.empty(6 * F)
            for k in range(F):
                err[6 * k:6 * k + 3] = p_imu_sole[k] - kin.p_imu_sole[k]
                err[6 * k + 3:6 * k + 6] = pin.log3(R_imu_sole[k] @ kin.R_imu_sole[k].T)
            if np.max(np.abs(err)) < tol_m:
                return q
            J = np.concatenate([kin.J_pos, kin.J_rot], axis=1).reshape(6 * F, self.nq)
            q = q + J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6 * F), err)
        raise DrsError(f"{self.urdf_path}: inverse kinematics did not converge "
                       f"(residual {np.max(np.abs(err)):.2e} after {max_iter} iterations): sole target out of reach?")
