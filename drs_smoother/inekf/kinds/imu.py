"""The IMU: gyro and accelerometer samples in the IMU (base) frame, held until the next one.

Each sample is held for the propagation to the next event (engine._propagate: the process model);
applying it records the state after it in the outputs (row n_imu, the reported covariance and its
world-frame std where asked) and counts gaps over 5x the nominal period (the median of the first 50
intervals); through such a hole the covariance grows by the motion the held sample did not measure
(kernel.inflate_for_hole)."""
from __future__ import annotations

import math

import numpy as np

from ...numba_cache import njit
from .. import kernel
from ..borrowed import borrowed_field
from ..front import admitted, release
from ..histories import Growing
from ..registers import I_BASE_IMU, F_NOMINAL_DT, F_T_IMU_LAST, I_HAS_SUPPORT, I_HELD, I_HELD_ROW, I_N_IMU, I_N_INTERVALS, \
    I_SUP_CUR, C_MULTI, C_HOLE_ACCEL, C_HOLE_GYRO
from ..state import reported_covariance, world_std
from .counting import skip_nothing
from .validation import FLOAT64, vector

LABEL = "imu"
CODE = 3
PRIORITY = 1
PROPAGATES = True
COUNTERS = ("imu_gaps",)
FLOAT_COUNTERS = ("max_imu_gap_s",)
INNOVATIONS = ()
N_GAPS, X_MAX_GAP = 0, 0
skip = skip_nothing


def payload(f, gyro_base, accel_base):
    """(gyro rad/s, accel m/s^2), IMU frame."""
    g_dtype, a_dtype = getattr(gyro_base, "dtype", None), getattr(accel_base, "dtype", None)
    if type(gyro_base) is np.ndarray and type(accel_base) is np.ndarray and (g_dtype is FLOAT64 or g_dtype == FLOAT64) \
            and (a_dtype is FLOAT64 or a_dtype == FLOAT64) and gyro_base.shape == (3,) and accel_base.shape == (3,):
        g, a = gyro_base.tolist(), accel_base.tolist()      # (the usual arguments: checked in one pass)
        if math.isfinite(g[0] + g[1] + g[2] + a[0] + a[1] + a[2]):
            return gyro_base, accel_base
    return vector(gyro_base, (3,), "add_imu: gyro"), vector(accel_base, (3,), "add_imu: accel")


def at_once(f, front, t, gyro_base, accel_base) -> bool:
    """add_imu's at-once path (front.py): float64 arrays (3,) appended and released in one compiled call; False:
    not taken (the general path checks, appends and reports)."""
    if type(gyro_base) is not np.ndarray or type(accel_base) is not np.ndarray or gyro_base.shape != (3,) or \
            accel_base.shape != (3,):
        return False
    g_dtype, a_dtype = gyro_base.dtype, accel_base.dtype
    if not ((g_dtype is FLOAT64 or g_dtype == FLOAT64) and (a_dtype is FLOAT64 or a_dtype == FLOAT64)):
        return False
    h = f.histories[CODE]
    gyro, accel = h.gyro, h.accel
    n = gyro.n
    call, kept, key = front.call(_at_once_kept, (gyro, accel), n)
    g, a = gyro_base.tolist(), accel_base.tolist()
    if not call(key, (kept, n, float(t), g[0], g[1], g[2], a[0], a[1], a[2])):
        return False
    gyro.n = accel.n = n + 1
    return True


@njit(cache=True)
def _at_once_kept(kept, n, t, g0, g1, g2, a0, a1, a2) -> bool:
    """Row n of the history's buffers (kept.arrays: the front's shared arrays, gyro, accel) <- one finite sample
    at t, released (front.release); False, nothing written: not finite, or not released at once."""
    a = borrowed_field(kept, "arrays")
    if not (math.isfinite(g0 + g1 + g2 + a0 + a1 + a2) and admitted(a[:5], t, PRIORITY)):
        return False
    gyro, accel = a[5], a[6]
    gyro[n, 0], gyro[n, 1], gyro[n, 2] = g0, g1, g2
    accel[n, 0], accel[n, 1], accel[n, 2] = a0, a1, a2
    release(a[:5], t, PRIORITY, CODE, n)
    return True


class History:
    """Every IMU sample so far (the streaming filter keeps only the held one once applied: compact)."""

    per_batch = False

    def __init__(self, f):
        self.gyro, self.accel = Growing((3,)), Growing((3,))

    def append(self, t: float, payload) -> int:
        self.gyro.append(payload[0])
        self.accel.append(payload[1])
        return self.gyro.n - 1

    def begin_log(self, log, kin) -> None:
        self.gyro.extend(log.imu.gyro_base)
        self.accel.extend(log.imu.accel_base)

    def arrays(self):
        return self.gyro.buffer, self.accel.buffer

    def sample(self, r: int):
        """(gyro, accel) of row r."""
        return self.gyro.a[r], self.accel.a[r]

    def compact(self, held_row: int) -> int:
        """Keep only row held_row; returns its new row (0)."""
        g, a = self.gyro.a[held_row].copy(), self.accel.a[held_row].copy()
        self.gyro, self.accel = Growing((3,)), Growing((3,))
        self.gyro.append(g)
        self.accel.append(a)
        return 0


def log_times(log, kin_t):
    return log.imu.t


def send(f, log, t, r, kin) -> None:
    f.add_imu(t, log.imu.gyro_base[r], log.imu.accel_base[r])


@njit(cache=True, internal=True, inline="always")
def apply(t, r, d, P, x, reg, streams, out):
    si, sf, counts, fcounts = reg.si, reg.sf, reg.counts, reg.fcounts
    if not np.isnan(sf[F_T_IMU_LAST]):
        gap = t - sf[F_T_IMU_LAST]
        if si[I_N_INTERVALS] < 50:
            reg.intervals[si[I_N_INTERVALS]] = gap
            si[I_N_INTERVALS] += 1
            sf[F_NOMINAL_DT] = np.median(reg.intervals[:si[I_N_INTERVALS]])
        if gap > 5 * sf[F_NOMINAL_DT]:
            counts[CODE, N_GAPS] += 1
            fcounts[CODE, X_MAX_GAP] = max(fcounts[CODE, X_MAX_GAP], gap)
            if si[I_HELD]:                      # the held sample stood for the robot's motion through the hole
                kernel.inflate_for_hole(x.R, x.v, x.p, d, P, streams[CODE][1][si[I_HELD_ROW]],
                                        gap - sf[F_NOMINAL_DT], reg.cfg[C_HOLE_GYRO], reg.cfg[C_HOLE_ACCEL])
    sf[F_T_IMU_LAST] = t
    si[I_HELD], si[I_HELD_ROW] = 1, r
    i = si[I_N_IMU] - si[I_BASE_IMU]
    if i < out.R.shape[1]:
        _record(i, d, P, x, reg, out)
    si[I_N_IMU] += 1
    return d, P


@njit(cache=True, internal=True, inline="always")
def _record(i, d, P, x, reg, out):
    """The state after IMU sample i into row i of the outputs."""
    M = x.R.shape[0]
    multi = reg.cfg[C_MULTI] != 0.0
    with_bias = x.bias.shape[1] == 6
    n_std = 12 + (6 if with_bias else 0)
    K = d.shape[1]
    reported = (K > 0) if multi else reg.si[I_HAS_SUPPORT] != 0
    for m in range(M):                  # (element by element: a slice assignment costs a view and a broadcast)
        for r in range(3):
            out.v[m, i, r], out.p[m, i, r] = x.v[m, r], x.p[m, r]
            out.d[m, i, r] = d[m, 0, r] if reported else np.nan
            for c in range(3):
                out.R[m, i, r, c] = x.R[m, r, c]
    out.support[i] = (reg.columns[0] if multi else reg.si[I_SUP_CUR]) if reported else -1
    if with_bias:
        out.b[:, i] = x.bias
    if out.cov_slot[i] >= 0 or out.std_slot[i] >= 0:
        P_rep = reported_covariance(P, K, n_std) if multi or K > 1 else P     # (K > 1: the flat foot's column)
        if out.cov_slot[i] >= 0:
            out.P[:, out.cov_slot[i]] = P_rep
        if out.std_slot[i] >= 0:
            world_std(P_rep, x.v, x.p, out.d[:, i], out.std[:, out.std_slot[i]])
