"""What the filter reads from a log, prepared once per log (shared by all trials).

- kinematics at each joints.csv / feet.csv sample: sole positions, normals and
  rotations in the base frame, their encoder-noise covariances (J S_q J^T) and J_pos;
- the surface at any time, interpolated from surface.csv (the camera path and the
  tools; the estimators read the causal histories of histories.py instead).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DrsError
from ..lie import quat_wxyz_to_rotation, so3_exp, so3_log

if TYPE_CHECKING:                       # the estimation core reads a log only through its attributes
    from ..streams import WalkingLog


@dataclass(frozen=True)
class Kinematics:
    """Per kinematics sample j and foot f (base frame)."""

    t: np.ndarray            # (J,)
    p_base_sole: np.ndarray  # (J, F, 3)
    n_base_sole: np.ndarray | None  # (J, F, 3) sole normal bR_f e3, None without orientations
    cov_pos: np.ndarray      # (J, F, 3, 3) J_p S_q J_p^T (+ contact noise added by the filter)
    cov_rot: np.ndarray | None  # (J, F, 3, 3) J_r S_q J_r^T
    J_pos: np.ndarray | None  # (J, F, 3, nq) for the jump's h_d covariance (None for feet.csv)
    R_base_sole: np.ndarray | None = None   # (J, F, 3, 3) sole rotations bR_f (the flat foot), None without

    @property
    def has_orientation(self) -> bool:
        return self.n_base_sole is not None

    @property
    def has_rotation(self) -> bool:
        return self.R_base_sole is not None

    @property
    def n_feet(self) -> int:
        return self.p_base_sole.shape[1]

    def rows(self, j0: int, j1: int) -> "Kinematics":
        """Samples j0 .. j1 - 1 (views)."""
        def cut(a):
            return None if a is None else a[j0:j1]
        return Kinematics(self.t[j0:j1], self.p_base_sole[j0:j1], cut(self.n_base_sole), self.cov_pos[j0:j1],
                          cut(self.cov_rot), cut(self.J_pos), cut(self.R_base_sole))

    @property
    def finite(self) -> np.ndarray | None:
        """(J, F) where a foot's kinematics are present, or None when they are everywhere
        (feet.csv may leave a foot out of contact empty, docs/formats.md)."""
        ok = np.isfinite(self.p_base_sole).all(axis=-1)
        return None if ok.all() else ok


def kinematics_from_log(log: WalkingLog, encoder_std_rad: float, feet_pos_std_m: float | None = None,
                        feet_rot_std_rad: float = 0.01) -> Kinematics:
    """Kinematics from joints.csv through the URDF, else from feet.csv with stated noise
    (feet_pos_std_m default: metadata noise 'foot_position', else 5 mm per axis)."""
    if feet_pos_std_m is None:
        feet_pos_std_m = float(log.metadata.noise.get("foot_position", 0.005))
    if log.joints is not None:
        # joints.csv columns are in URDF order already (the reader checks the names)
        return Kinematics(log.joints.t, *joint_kinematics_batch(log.robot_model(), log.joints.q, encoder_std_rad))
    feet = log.feet
    J, F = feet.p_base_sole.shape[:2]
    cov_pos = np.broadcast_to(np.eye(3) * feet_pos_std_m**2, (J, F, 3, 3)).copy()
    if feet.quat_base_sole_wxyz is None:
        return Kinematics(feet.t, feet.p_base_sole, None, cov_pos, None, None)
    R = quat_wxyz_to_rotation(feet.quat_base_sole_wxyz)
    cov_rot = np.broadcast_to(np.eye(3) * feet_rot_std_rad**2, (J, F, 3, 3)).copy()
    return Kinematics(feet.t, feet.p_base_sole, np.ascontiguousarray(R[..., 2]), cov_pos, cov_rot, None, R)


class JointsKinematics:
    """A joints.csv log's Kinematics computed on demand, a range of samples at a time (the filter's log
    runner takes a long log's kinematics slice by slice instead of holding them whole)."""

    def __init__(self, log: WalkingLog, encoder_std_rad: float):
        self.robot, self.q, self.t = log.robot_model(), log.joints.q, log.joints.t
        self.encoder_std_rad = encoder_std_rad
        self.has_orientation, self.has_rotation, self.n_feet = True, True, len(log.foot_names)

    def rows(self, j0: int, j1: int) -> Kinematics:
        return Kinematics(self.t[j0:j1], *joint_kinematics_batch(self.robot, self.q[j0:j1], self.encoder_std_rad))


def joint_kinematics_batch(robot, Q: np.ndarray, encoder_std_rad: float):
    """Joints readings Q (N, nq) through the URDF (base = IMU frame), per sample and foot: sole positions
    (N, F, 3), sole normals bR_f e3 (N, F, 3), their encoder-noise covariances J S_q J^T (N, F, 3, 3), J_pos
    (N, F, 3, nq) and the sole rotations bR_f (N, F, 3, 3) (compiled: robot.sole_measurements_batch)."""
    return robot.sole_measurements_batch(Q, encoder_std_rad)


def joint_kinematics(robot, q: np.ndarray, encoder_std_rad: float):
    """One joints reading q (nq,): joint_kinematics_batch's arrays without the sample axis."""
    p, n, cov_pos, cov_rot, Jp, R = joint_kinematics_batch(robot, np.asarray(q, dtype=float)[None], encoder_std_rad)
    return p[0], n[0], cov_pos[0], cov_rot[0], Jp[0], R[0]


@dataclass(frozen=True)
class SurfaceAt:
    """Surface state interpolated at given times (world frame)."""

    R: np.ndarray   # (T, 3, 3)
    p: np.ndarray   # (T, 3)
    v: np.ndarray   # (T, 3)
    w: np.ndarray   # (T, 3)

    @property
    def normal(self) -> np.ndarray:
        return self.R[:, :, 2]

    def point_velocity(self, x_world: np.ndarray, u_belt_surface: np.ndarray) -> np.ndarray:
        """(T, 3) world velocity of the surface material point at x_world: v_s + w_s x (x - p_s) + R_s u_belt."""
        return self.v + np.cross(self.w, x_world - self.p) + self.R @ u_belt_surface


def interp_columns(t, tp, fp):
    """np.interp of every column of fp (N, C) at t."""
    return np.stack([np.interp(t, tp, fp[:, i]) for i in range(fp.shape[1])], axis=1)


def surface_at(log: WalkingLog, t: np.ndarray) -> SurfaceAt:
    """Surface pose (slerp) and twist (linear) at times t; held constant outside surface.csv's span."""
    s = log.surface
    ts = s.t
    R_samples = quat_wxyz_to_rotation(s.quat_world_surface_wxyz)
    if len(ts) == 1:
        n = len(t)
        return SurfaceAt(np.repeat(R_samples, n, 0), np.repeat(s.p_world_surface, n, 0),
                         np.repeat(s.v_world_surface, n, 0), np.repeat(s.w_world_surface, n, 0))
    i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)
    a = np.clip((t - ts[i]) / (ts[i + 1] - ts[i]), 0.0, 1.0)
    rel = so3_log(np.swapaxes(R_samples[i], -1, -2) @ R_samples[i + 1])
    R = R_samples[i] @ so3_exp(rel * a[:, None])
    return SurfaceAt(R, interp_columns(t, ts, s.p_world_surface), interp_columns(t, ts, s.v_world_surface),
                     interp_columns(t, ts, s.w_world_surface))


def require_contact_velocity_source(log: WalkingLog) -> None:
    """A log with aruco.csv must have had its camera base poses resolved
    (sources.resolve_camera): the estimators do not guess them; and it has surface.csv."""
    if log.surface is None:
        raise DrsError("surface.csv: missing: the estimators need the surface's motion (for a log with foot IMUs "
                       "and no surface data: --variant relative, drs_smoother.relative.relative_case)")
    if log.aruco is not None and log.camera_pose is None:
        raise DrsError("aruco.csv: the camera's base poses have not been resolved; pass the log through "
                       "drs_smoother.sources.resolve_camera first")


def belt_velocity_surface(log: WalkingLog) -> np.ndarray:
    """Belt velocity in the surface frame from metadata 'belt_velocity_surface' (default none)."""
    return log.metadata.setup().belt_velocity_surface


def initial_attitude(log: WalkingLog, window_s: float) -> np.ndarray:
    """R_world_base with roll and pitch from the mean specific force over the first window_s, yaw 0."""
    imu = log.imu
    sel = imu.t <= imu.t[0] + window_s
    return attitude_from_specific_force(imu.accel_base[sel].mean(axis=0), log.metadata.gravity)


def attitude_from_specific_force(f_base: np.ndarray, gravity_world: np.ndarray) -> np.ndarray:
    """R_world_base with roll and pitch that align a mean specific force (base frame) with 'up', yaw 0."""
    g = np.asarray(gravity_world, float)
    up_base = f_base / np.linalg.norm(f_base)    # specific force points up at rest: R^T (-g) / |g|
    up_world = -g / np.linalg.norm(g)
    roll = np.arctan2(up_base[1], up_base[2])
    pitch = np.arctan2(-up_base[0], np.hypot(up_base[1], up_base[2]))
    Rx = so3_exp(np.array([roll, 0, 0]))
    Ry = so3_exp(np.array([0, pitch, 0]))
    R = Ry @ Rx
    # align exactly with the world's up direction (gravity may not be along -z)
    axis = np.cross(R @ up_base, up_world)
    if np.linalg.norm(axis) > 1e-12:
        ang = np.arcsin(np.clip(np.linalg.norm(axis), -1, 1))
        R = so3_exp(axis / np.linalg.norm(axis) * ang) @ R
    return R
