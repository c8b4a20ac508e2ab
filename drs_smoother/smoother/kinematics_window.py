"""Leg kinematics between keyframes, referred to the keyframe time and averaged.

The filter uses every kinematics sample (500 Hz); a graph with 50 Hz keyframes that
used the keyframe's own sample only would drop 9 readings in 10 and be a weaker
filter than the InEKF. Each reading s_j = R_j^T (d_j - p_j) of the window
(t_{k-1}, t_k] (causal: nothing after t_k) is moved to the keyframe with the IMU's
relative motion from t_k to t_j = t_k + tau_j (gyro and accelerometer, bias-corrected,
the same midpoint rule as the preintegration) and the contact-point velocity v_d:

    R_k^T (d_k - p_k - v_k tau_j) = dR_kj s_j + dp_kj + R_k^T (g tau_j^2 / 2 - v_d tau_j)

(dR_kj, dp_kj: rotation and position preintegrated from t_k to t_j in the base frame
at t_k). The mean over the window is one leg-kinematics measurement of
R_k^T (d_k - p_k - v_k tau_mean) with covariance sum(dR C_j dR^T) / N^2; v_k stays a
variable of the factor, R_k in the small g and v_d terms (below a millimetre) comes
from the front end. The sole normals dR_kj n_j are averaged likewise against the mean
of the surface normals at the same times (both move with the surface rotation).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..inekf.histories import SurfaceHistory, surface_normals_at
from ..inekf.kernel import small_matmul, small_matmul_t, small_matvec, so3_exp
from ..numba_cache import njit


@dataclass(frozen=True)
class ImuTrack:
    """The IMU dead-reckoned from its first sample (no gravity, zero initial velocity) at query times."""

    R: np.ndarray   # (n, 3, 3)
    v: np.ndarray   # (n, 3)
    p: np.ndarray   # (n, 3)


def imu_track(t_imu: np.ndarray, gyro: np.ndarray, accel: np.ndarray, t_query: np.ndarray) -> ImuTrack:
    """Strapdown integration (bias-corrected readings given) evaluated at t_query.

    Between samples i and i+1 the mean of the two readings is held (the preintegration's
    midpoint rule); before the first sample and after the last the end reading is held."""
    return ImuTrack(*_imu_track(np.ascontiguousarray(t_imu, dtype=float), np.ascontiguousarray(gyro, dtype=float),
                                np.ascontiguousarray(accel, dtype=float), np.ascontiguousarray(t_query, dtype=float)))


@njit(cache=True, opt=3)
def _imu_track(t_imu, gyro, accel, t_query):
    N = len(t_imu)
    R, v, p = np.empty((N, 3, 3)), np.zeros((N, 3)), np.zeros((N, 3))
    w, a = np.empty((N, 3)), np.empty((N, 3))
    for i in range(N):
        j = min(i + 1, N - 1)
        w[i] = 0.5 * (gyro[i] + gyro[j])
        a[i] = 0.5 * (accel[i] + accel[j])
    R[0] = np.eye(3)
    for i in range(N - 1):
        dt = t_imu[i + 1] - t_imu[i]
        dv = small_matvec(R[i], a[i]) * dt
        v[i + 1] = v[i] + dv
        p[i + 1] = p[i] + v[i] * dt + 0.5 * dv * dt
        R[i + 1] = small_matmul(R[i], so3_exp(w[i] * dt))
    Q = len(t_query)
    Rq, vq, pq = np.empty((Q, 3, 3)), np.empty((Q, 3)), np.empty((Q, 3))
    for q in range(Q):
        i = min(max(np.searchsorted(t_imu, t_query[q], side="right") - 1, 0), N - 1)
        h = t_query[q] - t_imu[i]
        acc = small_matvec(R[i], a[i])
        Rq[q] = small_matmul(R[i], so3_exp(w[i] * h))
        vq[q] = v[i] + acc * h
        pq[q] = p[i] + v[i] * h + 0.5 * acc * h * h
    return Rq, vq, pq


@dataclass(frozen=True)
class WindowMeasurement:
    """One keyframe's averaged kinematics of one foot (base frame at the keyframe)."""

    p_base_sole: np.ndarray   # (3,) mean of the referred readings
    cov: np.ndarray           # (3, 3) its covariance
    tau_s: float              # mean time offset of the readings (<= 0)
    n_base_sole: np.ndarray | None   # (3,) mean referred sole normal (unit), None without orientations
    n_world_surface: np.ndarray | None  # (3,) mean surface normal at the readings' times (unit)
    rot_var: float            # variance of the mean normal per tangent axis (kinematics part)
    n: int                    # readings averaged


def window_measurement(track: ImuTrack, t_kin: np.ndarray, k: int, idx: np.ndarray, p_base_sole: np.ndarray,
                       cov_pos: np.ndarray, R_world_base_k: np.ndarray, gravity_world: np.ndarray,
                       v_contact_world: np.ndarray, n_base_sole: np.ndarray | None = None,
                       n_world_surface: np.ndarray | None = None,
                       rot_var: np.ndarray | None = None) -> WindowMeasurement:
    """Average the readings idx (kinematics samples of one foot, per-sample covariances cov_pos
    including contact noise) referred to the keyframe at kinematics sample k."""
    has_n = n_base_sole is not None
    F3 = np.zeros((1, 3))
    y, cov, tau_mean, nb, ns, var = _window(track.R, track.p, track.v, np.ascontiguousarray(t_kin, dtype=float), k,
                                            np.ascontiguousarray(idx, dtype=np.int64),
                                            np.ascontiguousarray(p_base_sole, dtype=float),
                                            np.ascontiguousarray(cov_pos, dtype=float),
                                            np.ascontiguousarray(R_world_base_k, dtype=float),
                                            np.asarray(gravity_world, dtype=float),
                                            np.asarray(v_contact_world, dtype=float),
                                            np.ascontiguousarray(n_base_sole, dtype=float) if has_n else F3,
                                            np.ascontiguousarray(n_world_surface, dtype=float) if has_n else F3,
                                            float(np.sum(rot_var)) if has_n else 0.0, has_n)
    return WindowMeasurement(y, cov, tau_mean, nb if has_n else None, ns if has_n else None, var, len(idx))


@njit(cache=True, opt=3)
def _window(track_R, track_p, track_v, t_kin, k, idx, p_base_sole, cov_pos, R_world_base_k, g, v_contact,
            n_base_sole, n_world_surface, rot_var_sum, has_n):
    """window_measurement's arithmetic (module docstring), compiled."""
    n = len(idx)
    Rk_T = track_R[k].T.copy()
    y = np.zeros(3)
    cov = np.zeros((3, 3))
    nb = np.zeros(3)
    tau_sum = 0.0
    for m in range(n):
        j = idx[m]
        tau = t_kin[j] - t_kin[k]
        tau_sum += tau
        dR = small_matmul(Rk_T, track_R[j])
        dp = small_matvec(Rk_T, track_p[j] - track_p[k] - track_v[k] * tau)
        world = 0.5 * tau * tau * g - tau * v_contact
        y += small_matvec(dR, p_base_sole[m]) + dp + small_matvec(R_world_base_k.T.copy(), world)
        cov += small_matmul_t(small_matmul(dR, cov_pos[m]), dR)
        if has_n:
            nb += small_matvec(dR, n_base_sole[m])
    ns = np.zeros(3)
    var = 0.0
    if has_n:
        nb /= np.sqrt(nb @ nb)
        for m in range(n):
            ns += n_world_surface[m]
        ns /= np.sqrt(ns @ ns)
        var = rot_var_sum / (n * n)
    return y / n, cov / (n * n), tau_sum / n, nb, ns, var


def keyframe_window(imu_t: np.ndarray, gyro: np.ndarray, accel: np.ndarray, bias: np.ndarray, kin_t: np.ndarray,
                    idx: np.ndarray, j: int, foot: int, p_base_sole: np.ndarray, cov_pos: np.ndarray,
                    extra_cov: np.ndarray, R_world_base_k: np.ndarray, gravity_world: np.ndarray,
                    v_contact_world: np.ndarray, n_base_sole: np.ndarray | None = None,
                    cov_rot: np.ndarray | None = None, extra_rot_var: float = 0.0,
                    surface: SurfaceHistory | None = None) -> WindowMeasurement:
    """window_measurement of one foot's readings idx (rows of the kinematics arrays (J, F, ...); their
    covariances cov_pos + extra_cov, the normals' variances trace(cov_rot) / 3 + extra_rot_var, extra_rot_var
    alone without cov_rot) referred to
    kinematics sample j, with imu_track over the IMU samples around them (readings less bias [bg, ba]) and the
    surface's normals at the readings' times: one compiled call, the same arithmetic."""
    has_n = n_base_sole is not None
    F3, F4 = np.zeros((1, 1, 3)), np.zeros((1, 1, 3, 3))
    s = surface
    y, cov, tau_mean, nb, ns, var = _keyframe_window(
        imu_t, gyro, accel, np.ascontiguousarray(bias, dtype=float), kin_t, np.ascontiguousarray(idx, dtype=np.int64),
        int(j), int(foot), p_base_sole, cov_pos, np.ascontiguousarray(extra_cov, dtype=float),
        np.ascontiguousarray(R_world_base_k, dtype=float), np.asarray(gravity_world, dtype=float),
        np.asarray(v_contact_world, dtype=float), n_base_sole if has_n else F3,
        cov_rot if has_n and cov_rot is not None else F4, float(extra_rot_var), has_n, has_n and cov_rot is not None,
        *((s.t.buffer, s.R.buffer, s.p.buffer, s.v.buffer, s.w.buffer, s.t.n) if has_n else
          (np.zeros(1), np.zeros((1, 3, 3)), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), 0)))
    return WindowMeasurement(y, cov, tau_mean, nb if has_n else None, ns if has_n else None, var, len(idx))


@njit(cache=True, opt=3)
def _keyframe_window(imu_t, gyro, accel, bias, kin_t, idx, j, foot, p_base_sole, cov_pos, extra_cov, R_world_base_k,
                     g, v_contact, n_base_sole, cov_rot, extra_rot_var, has_n, has_rot, surf_t, surf_R, surf_p,
                     surf_v, surf_w, n_surf):
    """keyframe_window's gathering, track and window (graph's readings referred to the keyframe), compiled."""
    n = len(idx)
    t_q = np.empty(n + 1)
    for m in range(n):
        t_q[m] = kin_t[idx[m]]
    t_q[n] = kin_t[j]
    lo = max(np.searchsorted(imu_t, t_q.min(), side="right") - 1, 0)
    hi = min(np.searchsorted(imu_t, t_q.max(), side="right") + 1, len(imu_t))
    R, v, p = _imu_track(imu_t[lo:hi], gyro[lo:hi] - bias[:3], accel[lo:hi] - bias[3:], t_q)
    P, C = np.empty((n, 3)), np.empty((n, 3, 3))
    NB = np.zeros((n if has_n else 1, 3))
    rot_var_sum = 0.0
    for m in range(n):
        P[m] = p_base_sole[idx[m], foot]
        C[m] = cov_pos[idx[m], foot] + extra_cov
        if has_n:
            NB[m] = n_base_sole[idx[m], foot]
            if has_rot:
                c = cov_rot[idx[m], foot]
                rot_var_sum += (c[0, 0] + c[1, 1] + c[2, 2]) / 3 + extra_rot_var
            else:
                rot_var_sum += extra_rot_var
    NS = surface_normals_at(surf_t, surf_R, surf_p, surf_v, surf_w, n_surf, t_q[:n]) if has_n else NB
    return _window(R, p, v, t_q, n, np.arange(n), P, C, R_world_base_k, g, v_contact, NB, NS, rot_var_sum, has_n)
