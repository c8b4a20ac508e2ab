"""Leg kinematics from a URDF (parsed by Pinocchio, computed by chain.py): sole poses in the IMU frame.

The model is loaded fixed-base (the root link is Pinocchio's universe), so
every pose it computes is relative to the root; poses are then re-expressed
in the IMU frame, which may sit anywhere on the robot (offset and rotated,
even behind a joint). For sole F and joint angles q:

    p_imu_sole = R_root_imu^T (p_root_sole - p_root_imu)
    R_imu_sole = R_root_imu^T R_root_sole

Jacobians w.r.t. q (from LOCAL_WORLD_ALIGNED frame Jacobians,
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

from .chain import ChainModel, sole_kinematics_batch, sole_measurements_batch
from .errors import DrsError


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
        names = list(feet)
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                if feet[a] == feet[b]:
                    raise DrsError(f"metadata.json: feet {a} and {b} both name the frame '{feet[a]}': each foot "
                                   "needs its own sole frame")
            if feet[a] == imu_frame:
                raise DrsError(f"metadata.json: imu_frame '{imu_frame}' is the sole frame of foot {a}: imu_frame is "
                               "the frame the IMU is mounted in")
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
        self.chain = ChainModel.from_pinocchio(self.model)
        self._imu_frame = self.chain.frame(self.model, self._imu_id)
        soles = [self.chain.frame(self.model, fid) for fid in self._sole_ids]
        self._sole_frames = (np.array([s[0] for s in soles], np.int64), np.array([s[1] for s in soles]),
                             np.array([s[2] for s in soles]))

    def chain_joint_names(self) -> list[str]:
        """The joints between the IMU frame and the soles (URDF order): the ones the kinematics depend on
        (a joint above both the IMU and a sole moves them together)."""
        def ancestors(frame_id: int) -> set[int]:
            out, j = set(), self.model.frames[frame_id].parentJoint
            while j > 0:
                out.add(int(j))
                j = self.model.parents[j]
            return out
        imu = ancestors(self._imu_id)
        chain = set()
        for fid in self._sole_ids:
            chain |= imu ^ ancestors(fid)
        return [n for i, n in enumerate(self.model.names[1:], start=1) if i in chain]

    # ------------------------------------------------------------------ forward kinematics

    def frame_pose_in_imu(self, frame: str, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R_imu_frame, p_imu_frame) of any URDF frame, e.g. the camera (through Pinocchio)."""
        if not self.model.existFrame(frame):
            raise DrsError(f"{self.urdf_path}: frame '{frame}' not found in the URDF")
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        Mi, Mf = self.data.oMf[self._imu_id], self.data.oMf[self.model.getFrameId(frame)]
        return Mi.rotation.T @ Mf.rotation, Mi.rotation.T @ (Mf.translation - Mi.translation)

    def sole_poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """p_imu_sole (F, 3) and R_imu_sole (F, 3, 3) for one joint vector q (nq,)."""
        p, R = self.sole_poses_batch(np.asarray(q, dtype=float)[None])
        return p[0], R[0]

    def sole_poses_batch(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """sole_poses over samples: Q (N, nq) -> p (N, F, 3), R (N, F, 3, 3)."""
        p, R, _, _ = self.sole_kinematics_batch(Q)
        return p, R

    def sole_kinematics(self, q: np.ndarray) -> SoleKinematics:
        """Sole poses and their Jacobians w.r.t. q, all in the IMU frame."""
        p, R, Jp, Jr = self.sole_kinematics_batch(np.asarray(q, dtype=float)[None])
        return SoleKinematics(p[0], R[0], Jp[0], Jr[0])

    def sole_kinematics_batch(self, Q: np.ndarray):
        """(p_imu_sole (N, F, 3), R_imu_sole (N, F, 3, 3), J_pos, J_rot (N, F, 3, nq)) for Q (N, nq),
        compiled (chain.py)."""
        return sole_kinematics_batch(*self._chain_args(Q))

    def sole_measurements_batch(self, Q: np.ndarray, encoder_std_rad: float):
        """(p_imu_sole, sole normals R_imu_sole e3 (N, F, 3), encoder-noise covariances s^2 J_pos J_pos^T and
        s^2 J_rot J_rot^T (N, F, 3, 3), J_pos (N, F, 3, nq), R_imu_sole (N, F, 3, 3)) for Q (N, nq): what the
        estimators take."""
        return sole_measurements_batch(*self._chain_args(Q), float(encoder_std_rad) ** 2)

    def chain_arrays(self) -> tuple:
        """The chain's arrays as chain.py's compiled functions take them after the joint vectors Q (their other
        arguments: chain.sole_measurements_into writes a batch into given buffers)."""
        c = self.chain
        return (c.parent, c.R_parent_joint, c.p_parent_joint, c.S_joint, c.q_index, *self._imu_frame,
                *self._sole_frames)

    def _chain_args(self, Q: np.ndarray) -> tuple:
        Q = np.ascontiguousarray(Q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != self.nq:
            raise DrsError(f"{self.urdf_path}: expected joint vectors of {self.nq} angles, got shape {Q.shape}")
        return (Q, *self.chain_arrays())

    # ------------------------------------------------------------------ inverse kinematics

    def inverse_kinematics(self, p_imu_sole: np.ndarray, R_imu_sole: np.ndarray, q0: np.ndarray,
                           tol_m: float = 1e-10, max_iter: int = 50, damping: float = 1e-12) -> np.ndarray:
        """Joint angles that put every sole at the given IMU-frame pose (damped Newton from q0).

        Raises DrsError when the targets are out of reach (no convergence)."""
        # (the compiled kinematics called directly, its arguments checked once: a simulated log runs this at every
        # sample, and sole_kinematics' wrapping tripled its cost)
        Q, *chain = self._chain_args(np.array(q0, dtype=float)[None])
        q = Q[0]
        F = len(self.sole_frames)
        err = np.full(6 * F, np.inf)
        regularised = damping * np.eye(6 * F)
        for _ in range(max_iter):
            p, R, J_pos, J_rot = sole_kinematics_batch(q[None], *chain)
            for k in range(F):
                err[6 * k:6 * k + 3] = p_imu_sole[k] - p[0, k]
                err[6 * k + 3:6 * k + 6] = pin.log3(R_imu_sole[k] @ R[0, k].T)
            if np.abs(err).max() < tol_m:
                return q
            J = np.concatenate([J_pos[0], J_rot[0]], axis=1).reshape(6 * F, self.nq)
            q = q + J.T @ np.linalg.solve(J @ J.T + regularised, err)
        raise DrsError(f"{self.urdf_path}: inverse kinematics did not converge "
                       f"(residual {np.max(np.abs(err)):.2e} after {max_iter} iterations): sole target out of reach?")
