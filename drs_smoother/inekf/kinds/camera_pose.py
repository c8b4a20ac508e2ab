"""The base's world pose measured by the camera (vision.base_pose): a right-invariant-filter update
with its 6x6 covariance over [rotation error (world, R_meas = Exp(n) R), position] (kernel.pose_update)."""
from __future__ import annotations

import numpy as np

from ...errors import DrsError
from ...numba_cache import njit
from .. import kernel
from ..histories import CameraPoseHistory
from .counting import count_innovations
from .validation import vector

LABEL = "camera_pose"
CODE = 5
PRIORITY = 2
PROPAGATES = True
COUNTERS = ("updates_camera", "camera_before_imu")
FLOAT_COUNTERS = ()
INNOVATIONS = ("camera pose",)
N_UPDATES, N_BEFORE = 0, 1


def payload(f, R_world_base, p_world_base, cov):
    R = vector(R_world_base, (3, 3), "add_camera_pose: R_world_base")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise DrsError("add_camera_pose: R_world_base is not a rotation")
    C = vector(cov, (6, 6), "add_camera_pose: cov")
    if np.abs(C - C.T).max() > 1e-9 * max(1.0, np.abs(C).max()) or np.linalg.eigvalsh(C).min() <= 0:
        raise DrsError("add_camera_pose: cov is not symmetric positive definite")
    return R, vector(p_world_base, (3,), "add_camera_pose: p_world_base"), C


class History(CameraPoseHistory):
    """Every camera base pose so far."""

    per_batch = False

    def __init__(self, f):
        super().__init__()

    def append(self, t: float, payload) -> int:
        super().append(t, *payload)
        return len(self) - 1

    def begin_log(self, log, kin) -> None:
        if log.camera_pose is not None:
            self.extend(log.camera_pose)

    def arrays(self):
        return self.R.buffer, self.p.buffer, self.cov.buffer


def log_times(log, kin_t):
    return None if log.camera_pose is None else log.camera_pose.t


def send(f, log, t, r, kin) -> None:
    c = log.camera_pose
    f.add_camera_pose(t, c.R_world_base[r], c.p_world_base[r], c.cov[r])


@njit(cache=True, internal=True, inline="always")
def apply(t, r, d, P, x, reg, streams, out):
    R_meas, p_meas, cov = streams[CODE][0][r], streams[CODE][1][r], streams[CODE][2][r]
    w2, logd = kernel.pose_update(x.R, x.v, x.p, d, x.bias, P, R_meas, p_meas, cov, x.Rf)
    count_innovations(reg, CODE, w2, logd, 6, 6)
    reg.counts[CODE, N_UPDATES] += 1
    return d, P


@njit(cache=True, internal=True)
def skip(t, r, reg, streams, out):
    reg.counts[CODE, N_BEFORE] += 1
