"""The surface's pose and twist in the world (surface.csv): the process model's v~d where no foot
velocity is measured, the surface normal of the sole-orientation measurement (histories.SurfaceHistory)."""
from __future__ import annotations

import math

import numpy as np

from ...errors import DrsError
from ...numba_cache import njit
from ..borrowed import borrowed_field
from ..front import admitted, release
from ..histories import SurfaceHistory, surface_append
from ..registers import I_N_SURF
from .counting import skip_nothing
from .validation import FLOAT64, floats, plain_values

LABEL = "surface"
CODE = 1
PRIORITY = 0
PROPAGATES = False
COUNTERS = ()
FLOAT_COUNTERS = ()
INNOVATIONS = ()
skip = skip_nothing


def payload(f, p, q_wxyz, v, w) -> list:
    """Position (m), orientation (unit quaternion w, x, y, z), velocity (m/s), angular velocity (rad/s), world:
    their 13 values (History.append_values)."""
    values = plain_values((p, q_wxyz, v, w), (3, 4, 3, 3))
    q = floats(q_wxyz, 4, "add_surface: q_wxyz") if values is None else values[3:7]
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if abs(norm - 1.0) > 1e-3:
        raise DrsError(f"add_surface: quaternion norm {norm:.6f} is not 1")
    if values is None:                  # (the checks in the order of their messages: q first)
        values = floats(p, 3, "add_surface: p") + q + floats(v, 3, "add_surface: v") + floats(w, 3, "add_surface: w")
    return values


def at_once(f, front, t, p, q_wxyz, v, w) -> bool:
    """add_surface's at-once path (front.py): float64 arrays appended and released in one compiled call; False: not
    taken (the general path checks, appends and reports)."""
    if not (type(p) is np.ndarray and type(q_wxyz) is np.ndarray and type(v) is np.ndarray and
            type(w) is np.ndarray and p.shape == (3,) and q_wxyz.shape == (4,) and v.shape == (3,) and w.shape == (3,)):
        return False
    for x in (p, q_wxyz, v, w):
        if not (x.dtype is FLOAT64 or x.dtype == FLOAT64):
            return False
    h = f.histories[CODE]
    n = h.t.n
    call, kept, key = front.call(_at_once_kept, h.growings, n)
    if not call(key, (kept, n, float(t), *p.tolist(), *q_wxyz.tolist(), *v.tolist(), *w.tolist())):
        return False
    for g in h.growings:
        g.n = n + 1
    return True


@njit(cache=True)
def _at_once_kept(kept, n, t, px, py, pz, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz) -> bool:
    """Row n of the history's buffers (kept.arrays: the front's shared arrays, then surface_append's) <- one sample
    at t (finite, a unit quaternion within payload's 1e-3), released (front.release); False, nothing written: a
    value not finite, the quaternion's norm off, or the sample not released at once."""
    a = borrowed_field(kept, "arrays")
    norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    finite = math.isfinite(px + py + pz + qw + qx + qy + qz + vx + vy + vz + wx + wy + wz)
    if not (finite and abs(norm - 1.0) <= 1e-3 and admitted(a[:5], t, PRIORITY)):
        return False
    b = a[5:]
    surface_append(b[0], b[1], b[2], b[3], b[4], b[5], n, t, px, py, pz, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz)
    release(a[:5], t, PRIORITY, CODE, n)
    return True


class History(SurfaceHistory):
    """Every surface sample so far."""

    per_batch = False

    def __init__(self, f):
        super().__init__(f.g)

    def append(self, t: float, payload) -> int:
        self.append_values(t, payload)
        return len(self) - 1

    def begin_log(self, log, kin) -> None:
        s = log.surface
        self.extend(s.t, s.p_world_surface, s.quat_world_surface_wxyz, s.v_world_surface, s.w_world_surface)

    def arrays(self):
        """(t, R, p, v, w, cumulative normal sums): the layout engine._point_velocities and kinematics read."""
        return self.t.buffer, self.R.buffer, self.p.buffer, self.v.buffer, self.w.buffer, self.n_sum.buffer


def log_times(log, kin_t):
    return log.surface.t


def send(f, log, t, r, kin) -> None:
    s = log.surface
    f.add_surface(t, s.p_world_surface[r], s.quat_world_surface_wxyz[r], s.v_world_surface[r], s.w_world_surface[r])


@njit(cache=True, internal=True, inline="always")
def apply(t, r, d, P, x, reg, streams, out):
    reg.si[I_N_SURF] += 1
    return d, P
