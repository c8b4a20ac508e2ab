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

from ..lie import so3_exp


@dataclass(frozen=True)
class ImuTrack:
    """The IMU dead-reckoned from its first sample (no gravity, zero initial velocity) at query times."""

    R: np.ndarray   # (n, 3, 3)
    v: np.ndarray   # (n, 3)
    p: np.ndarray   # (n, 3)


def _prefix_products(M: np.ndarray) -> np.ndarray:
    """M_0, M_0 M_1, M_0 M_1 M_2, ... by doubling (log2 n batched products)."""
    out = M.copy()
    s = 1
    while s < len(out):
        out[s:] = out[:-s] @ out[s:]
        s *= 2
    return out


def imu_track(t_imu: np.ndarray, gyro: np.ndarray, accel: np.ndarray, t_query: np.ndarray) -> ImuTrack:
    """Strapdown integration (bias-corrected readings given) evaluated at t_query.

    Between samples i and i+1 the mean of the two readings is held (the preintegration's
    midpoint rule); before the first sample and after the last the end reading is held."""
    t_imu = np.asarray(t_imu, float)
    dt = np.diff(t_imu)
    w = np.vstack([0.5 * (gyro[:-1] + gyro[1:]), gyro[-1:]])
    a = np.vstack([0.5 * (accel[:-1] + accel[1:]), accel[-1:]])
    R = np.empty((len(t_imu), 3, 3))
    R[0] = np.eye(3)
    if len(dt):
        R[1:] = _prefix_products(so3_exp(w[:-1] * dt[:, None]))
    dv = np.einsum("nij,nj->ni", R[:-1], a[:-1]) * dt[:, None]
    v = np.vstack([np.zeros((1, 3)), np.cumsum(dv, axis=0)])
    dp = v[:-1] * dt[:, None] + 0.5 * dv * dt[:, None]
    p = np.vstack([np.zeros((1, 3)), np.cumsum(dp, axis=0)])
    i = np.clip(np.searchsorted(t_imu, t_query, side="right") - 1, 0, len(t_imu) - 1)
    h = (np.asarray(t_query, float) - t_imu[i])[:, None]
    acc = np.einsum("nij,nj->ni", R[i], a[i])
    return ImuTrack(R[i] @ so3_exp(w[i] * h), v[i] + acc * h, p[i] + v[i] * h + 0.5 * acc * h * h)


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
    tau = t_kin[idx] - t_kin[k]
    Rk_T = track.R[k].T
    dR = Rk_T @ track.R[idx]
    dp = np.einsum("ij,nj->ni", Rk_T, track.p[idx] - track.p[k] - track.v[k] * tau[:, None])
    world = np.outer(0.5 * tau * tau, gravity_world) - np.outer(tau, v_contact_world)
    y = np.einsum("nij,nj->ni", dR, p_base_sole) + dp + world @ R_world_base_k
    n = len(idx)
    cov = np.einsum("nij,njk,nlk->il", dR, cov_pos, dR) / n**2
    nb = ns = None
    var = 0.0
    if n_base_sole is not None:
        nb = np.einsum("nij,nj->i", dR, n_base_sole)
        nb /= np.linalg.norm(nb)
        ns = np.sum(n_world_surface, axis=0)
        ns /= np.linalg.norm(ns)
        var = float(np.sum(rot_var)) / n**2
    return WindowMeasurement(y.mean(axis=0), cov, float(tau.mean()), nb, ns, var, n)
