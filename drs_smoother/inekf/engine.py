"""The compiled event loop of the InEKF (numba): measurements applied in time order, in one call.

`apply_events` runs the filter over a sequence of already ordered events (events.py): the
contact debouncer, the contact model (the seed's support foot with its jump, or one column
per foot on the ground), the causal surface and v~d histories (histories.py), propagation
between events with the held IMU sample, and the stacked contact update (kernel.py). Both
the log runner (every event of a log in one call) and the streaming filter (the events it
releases, usually one) use it, so there is one implementation. The rules are those of
online.py, support.py, contacts.py and histories.py (their docstrings).

Its state lives in arrays owned by the caller: the filter state (R, v, p, d, bias, P) and the
registers (registers.py: integer and float registers, per-foot arrays, the configuration, the
outputs). The contact columns change the sizes of d and P: the function returns both.
"""
from __future__ import annotations

import numpy as np

from . import kernel
from ..numba_cache import njit
from .contacts import columns_step
from .registers import (C_ACCEL, C_ACCEL_BIAS, C_CONTACT_VAR, C_DEBOUNCE, C_ENCODER, C_FV_GAP, C_FV_NOISE,
                        C_GYRO, C_GYRO_BIAS, C_HAS_J, C_HAS_N, C_LIN_MEASURED, C_MULTI, C_SMOOTHING,
                        C_SURF_STD, C_TILT_VAR, C_USE_ORIENT, C_USE_VD, C_VD_FLOOR, C_VD_STATE, EV_CAMERA_POSE, EV_CONTACTS,
                        EV_FOOT_VELOCITY, EV_IMU, EV_KINEMATICS, EV_SURFACE, F_DENSITY, F_MAX_GAP, F_NIS_SUM,
                        F_NOMINAL_DT, F_T_CUR, F_T_IMU0, F_T_IMU_LAST, I_CAMERA_BEFORE, I_DEB_STARTED, I_DENSITY_N,
                        I_FALLBACK, I_FLICKERS, I_HAS_SUPPORT, I_HELD, I_HELD_ROW, I_IMU_GAPS,
                        I_KIN_BEFORE, I_KIN_MISSING, I_MAX_COLS, I_NIS_DOF, I_N_FV, I_N_IMU, I_N_INTERVALS,
                        I_N_KIN, I_N_LIFT, I_N_REINIT, I_N_SURF, I_N_SWITCH, I_N_TOUCH, I_ORI_BEFORE, I_UPD_CAMERA,
                        I_SUP_CUR, I_SUP_FIRST, I_SUP_INITIAL, I_UPD_ORI, I_UPD_POS, F_NIS_KIND, F_LOGDET_KIND,
                        I_DOF_KIND, KIND_CAMERA, KIND_ORIENTATION, KIND_POSITION)
from .config import density_of
from .histories import foot_velocity_at, median_rate_hz, smoothed_normal, surface_at, surface_motion_at
from .measurements import plane_basis_of
from .state import reported_covariance, world_std
from .support import REINIT, SWITCH, debounce_update, support_step


@njit(cache=True)
def _count_innovations(sf, si, w2, logd, rows_per_column, kind):
    """Add an update's per-row NIS and log det S terms (kernel.update_rows, the trials' mean) to the
    registers of their kind: camera rows all KIND_CAMERA, a contact column's first 3 rows position, the
    rest orientation."""
    M, k = w2.shape
    for a in range(k):
        row_kind = kind if kind == KIND_CAMERA else (KIND_POSITION if a % rows_per_column < 3 else KIND_ORIENTATION)
        nis, ld = 0.0, 0.0
        for m in range(M):
            nis += w2[m, a]
            ld += logd[m, a]
        sf[F_NIS_SUM] += nis / M
        sf[F_NIS_KIND + row_kind] += nis / M
        sf[F_LOGDET_KIND + row_kind] += ld / M
        si[I_NIS_DOF] += 1
        si[I_DOF_KIND + row_kind] += 1


@njit(cache=True)
def _density(si, sf, cfg, fv_t):
    """Process-noise density of a contact point (config.contact_velocity_density), recomputed when the
    number of applied v~d samples changes: the rate is 1 / the median of the latest 50 intervals."""
    n = si[I_N_FV]
    if si[I_DENSITY_N] != n:
        sf[F_DENSITY] = density_of(cfg[C_VD_FLOOR], cfg[C_FV_NOISE], median_rate_hz(fv_t, n, 50), cfg[C_USE_VD] == 0.0)
        si[I_DENSITY_N] = n
    return sf[F_DENSITY]


@njit(cache=True)
def _point_velocities(surf_t, surf_R, surf_p, surf_v, surf_w, n, t, d, u_belt, out, first_order):
    """out (M, K, 3) <- the world velocity v_s + w_s x (d - p_s) + R_s u_belt of the surface's material
    points at the contact point estimates d at t (histories.surface_motion_at, or with first_order
    False surface_at: the twist held); returns w_s."""
    if first_order:
        R_s, p_s, v_s, w_s = surface_motion_at(surf_t, surf_R, surf_p, surf_v, surf_w, n, t)
    else:
        R_s, p_s, v_s, w_s = surface_at(surf_t, surf_R, surf_p, surf_v, surf_w, n, t)
    belt = kernel.small_matvec(R_s, u_belt)
    for m in range(d.shape[0]):
        for k in range(d.shape[1]):
            r0, r1, r2 = d[m, k, 0] - p_s[0], d[m, k, 1] - p_s[1], d[m, k, 2] - p_s[2]
            out[m, k, 0] = v_s[0] + w_s[1] * r2 - w_s[2] * r1 + belt[0]
            out[m, k, 1] = v_s[1] + w_s[2] * r0 - w_s[0] * r2 + belt[1]
            out[m, k, 2] = v_s[2] + w_s[0] * r1 - w_s[1] * r0 + belt[2]
    return w_s


@njit(cache=True)
def _propagate(R, v, p, d, bias, P, si, sf, cfg, g, u_belt, gyro, accel, dt, count, multi, columns,
               surf_t, surf_R, surf_p, surf_v, surf_w, fv_t, fv_v):
    """One step of dt from t_cur with the held IMU sample, v~d and the surface known at t_cur."""
    M, K = R.shape[0], d.shape[1]
    if multi:
        feet = columns[:K]
    elif si[I_HAS_SUPPORT] and si[I_SUP_CUR] >= 0:
        feet = np.full(1, si[I_SUP_CUR], np.int64)
    else:
        feet = np.empty(0, np.int64)
    vd = np.zeros((M, K, 3))
    vl = np.zeros((M, K, 3))
    wl = np.zeros((M, K, 3))        # where v~d is the surface twist at the estimate: its angular velocity
    t_cur = sf[F_T_CUR]
    state = cfg[C_VD_STATE] != 0.0
    if cfg[C_USE_VD] and len(feet) > 0 and si[I_N_SURF] > 0:
        # the surface twist at each contact point estimate, at the step's midpoint (the seed's: its start)
        w_s = _point_velocities(surf_t, surf_R, surf_p, surf_v, surf_w, si[I_N_SURF],
                                t_cur + 0.5 * dt if state else t_cur, d, u_belt, vl, state)
        vd[:] = vl
        i, valid = foot_velocity_at(fv_t, si[I_N_FV], t_cur, cfg[C_FV_GAP])
        if valid and state:
            # the measured v~d, carried to the step's time with the surface's motion since its sample
            held = np.empty((M, K, 3))
            w_i = _point_velocities(surf_t, surf_R, surf_p, surf_v, surf_w, si[I_N_SURF], fv_t[i], d, u_belt, held,
                                    True)
        for k in range(len(feet)):
            if valid:
                for m in range(M):
                    for c in range(3):
                        if state:
                            vd[m, k, c] = fv_v[i, feet[k], c] + vl[m, k, c] - held[m, k, c]
                            wl[m, k, c] = w_s[c] - w_i[c]
                        else:
                            vd[m, k, c] = fv_v[i, feet[k], c]
            else:
                if state:
                    for m in range(M):
                        wl[m, k] = w_s
                if count:
                    si[I_FALLBACK] += 1
        if cfg[C_LIN_MEASURED]:
            vl[:] = vd
    density = _density(si, sf, cfg, fv_t)
    if bias.shape[1] == 6:
        kernel.propagate_biased(R, v, p, d, bias, P, gyro, accel, vd, vl, wl, dt, g, cfg[C_GYRO], cfg[C_ACCEL],
                                density, cfg[C_GYRO_BIAS], cfg[C_ACCEL_BIAS])
    else:
        kernel.propagate_isotropic(R, v, p, d, P, gyro, accel, vd, vl, wl, dt, g, cfg[C_GYRO], cfg[C_ACCEL], density)


@njit(cache=True)
def predict(R, v, p, d, bias, P, si, sf, cfg, g, u_belt, gyro, accel, dt, columns,
            surf_t, surf_R, surf_p, surf_v, surf_w, fv_t, fv_v):
    """The state predicted by dt with the held IMU sample and no measurement, in place (counts nothing)."""
    _propagate(R, v, p, d, bias, P, si, sf, cfg, g, u_belt, gyro, accel, dt, False, cfg[C_MULTI] != 0.0, columns,
               surf_t, surf_R, surf_p, surf_v, surf_w, fv_t, fv_v)


@njit(cache=True)
def apply_events(n_events, times, kinds, rows, R, v, p, d, bias, P, si, sf, cfg, g, u_belt, up,
                 deb_stable, deb_raw, deb_since, was_down, has_col, columns, intervals,
                 imu_gyro, imu_accel, contact_flags, surf_t, surf_R, surf_p, surf_v, surf_w, surf_nsum, fv_t, fv_v,
                 cam_R, cam_p, cam_cov, kin_p, kin_n, kin_cp, kin_cr, kin_J,
                 base_imu, base_kin, cov_slot, out_R, out_v, out_p, out_d, out_support, out_b, out_P, std_slot, out_std,
                 kin_R, kin_v, kin_pp, st_foot, st_action, st_prev, st_measure, st_has, st_meas):
    """Apply the first n_events events (times, kinds, rows into the stream arrays) in order; returns (d, P), whose
    sizes change with the contact columns. The state after every IMU sample is written to row
    n_imu - base_imu of out_* (the reported covariance where cov_slot >= 0, its world std where std_slot >= 0), the state and the contact
    model's step after every kinematics sample to row n_kin - base_kin of kin_*, st_* (st_foot -2: a
    sample skipped before the first IMU sample)."""
    F = deb_stable.shape[0]
    M = R.shape[0]
    multi = cfg[C_MULTI] != 0.0
    with_bias = bias.shape[1] == 6
    n_std = 12 + (6 if with_bias else 0)
    S_c = cfg[C_CONTACT_VAR] * np.eye(3)
    for e in range(n_events):
        t, kind, r = times[e], kinds[e], rows[e]
        if kind == EV_CONTACTS:
            si[I_FLICKERS] += debounce_update(t, contact_flags[r], deb_stable, deb_raw, deb_since,
                                              si[I_DEB_STARTED] != 0, cfg[C_DEBOUNCE])
            si[I_DEB_STARTED] = 1
            continue
        if kind == EV_SURFACE:
            si[I_N_SURF] += 1
            continue
        if kind == EV_FOOT_VELOCITY:
            si[I_N_FV] += 1
            continue
        if t < sf[F_T_IMU0]:
            if kind == EV_CAMERA_POSE:
                si[I_CAMERA_BEFORE] += 1
            if kind == EV_KINEMATICS:
                si[I_KIN_BEFORE] += 1
                if si[I_N_KIN] - base_kin < st_foot.shape[0]:
                    st_foot[si[I_N_KIN] - base_kin] = -2          # skipped
                si[I_N_KIN] += 1
            continue
        if t > sf[F_T_CUR] and si[I_HELD]:
            h = si[I_HELD_ROW]
            _propagate(R, v, p, d, bias, P, si, sf, cfg, g, u_belt, imu_gyro[h], imu_accel[h], t - sf[F_T_CUR],
                       True, multi, columns, surf_t, surf_R, surf_p, surf_v, surf_w, fv_t, fv_v)
        sf[F_T_CUR] = max(sf[F_T_CUR], t)
        if kind == EV_CAMERA_POSE:
            w2, logd = kernel.pose_update(R, v, p, d, bias, P, cam_R[r], cam_p[r], cam_cov[r])
            _count_innovations(sf, si, w2, logd, 6, KIND_CAMERA)
            si[I_UPD_CAMERA] += 1
            continue
        if kind == EV_IMU:
            if not np.isnan(sf[F_T_IMU_LAST]):
                gap = t - sf[F_T_IMU_LAST]
                if si[I_N_INTERVALS] < 50:
                    intervals[si[I_N_INTERVALS]] = gap
                    si[I_N_INTERVALS] += 1
                    sf[F_NOMINAL_DT] = np.median(intervals[:si[I_N_INTERVALS]])
                if gap > 5 * sf[F_NOMINAL_DT]:
                    si[I_IMU_GAPS] += 1
                    sf[F_MAX_GAP] = max(sf[F_MAX_GAP], gap)
            sf[F_T_IMU_LAST] = t
            si[I_HELD], si[I_HELD_ROW] = 1, r
            i = si[I_N_IMU] - base_imu
            if i < out_R.shape[1]:
                out_R[:, i], out_v[:, i], out_p[:, i] = R, v, p
                K = d.shape[1]
                reported = (K > 0) if multi else si[I_HAS_SUPPORT] != 0
                for m in range(M):
                    if reported:
                        out_d[m, i] = d[m, 0]
                    else:
                        out_d[m, i] = np.nan
                out_support[i] = (columns[0] if multi else si[I_SUP_CUR]) if reported else -1
                if with_bias:
                    out_b[:, i] = bias
                if cov_slot[i] >= 0 or std_slot[i] >= 0:
                    P_rep = reported_covariance(P, K, n_std) if multi else P
                    if cov_slot[i] >= 0:
                        out_P[:, cov_slot[i]] = P_rep
                    if std_slot[i] >= 0:
                        world_std(P_rep, v, p, out_d[:, i], out_std[:, std_slot[i]])
            si[I_N_IMU] += 1
            continue
        # kinematics
        finite = np.ones(F, np.bool_)
        for f in range(F):
            for c in range(3):
                if not np.isfinite(kin_p[r, f, c]):
                    finite[f] = False
            if not finite[f]:
                si[I_KIN_MISSING] += 1
        started = si[I_DEB_STARTED] != 0
        use = np.zeros(F, np.bool_)
        if started:
            for f in range(F):
                use[f] = deb_raw[f] and finite[f]
        down = deb_stable.copy()
        meas_cols = np.empty(F, np.int64)
        meas_feet = np.empty(F, np.int64)
        L = 0
        if multi:
            K = d.shape[1]
            touchdowns, liftoffs = columns_step(down, started, use, has_col)
            si[I_N_TOUCH] += touchdowns
            si[I_N_LIFT] += liftoffs
            # lift-offs, then touchdowns (columns keep the order they were added in)
            k = 0
            while k < K:
                if not has_col[columns[k]]:
                    d, P = kernel.remove_contact(d, P, k)
                    for j in range(k, K - 1):
                        columns[j] = columns[j + 1]
                    K -= 1
                else:
                    k += 1
            for f in range(F):
                if has_col[f]:
                    present = False
                    for j in range(K):
                        if columns[j] == f:
                            present = True
                    if not present:
                        d, P = kernel.add_contact(R, p, d, P, kin_p[r, f].copy(), kin_cp[r, f] + S_c)
                        columns[K] = f
                        K += 1
            si[I_MAX_COLS] = max(si[I_MAX_COLS], K)
            for k in range(K):
                if has_col[columns[k]] and use[columns[k]]:
                    meas_cols[L], meas_feet[L] = k, columns[k]
                    L += 1
            j = si[I_N_KIN] - base_kin
            if j < st_has.shape[0]:
                st_foot[j] = -1
                for f in range(F):
                    st_has[j, f] = has_col[f]
                    st_meas[j, f] = has_col[f] and use[f]
        else:
            foot, action, previous, measure = support_step(si[I_SUP_CUR], si[I_SUP_FIRST] != 0, si[I_SUP_INITIAL],
                                                           down, started, use, was_down)
            si[I_SUP_CUR], si[I_SUP_FIRST] = foot, 0
            si[I_N_SWITCH] += action == SWITCH
            si[I_N_REINIT] += action == REINIT
            if action == SWITCH and si[I_HAS_SUPPORT]:
                hd = kin_p[r, foot] - kin_p[r, previous]
                if cfg[C_HAS_J]:
                    Jh = kin_J[r, foot] - kin_J[r, previous]
                    cov_h = cfg[C_ENCODER] ** 2 * kernel.small_matmul_t(Jh, Jh)
                else:
                    cov_h = kin_cp[r, foot] + kin_cp[r, previous]
                kernel.jump(R, d, P, hd, cov_h)
            elif action == REINIT or (action == SWITCH and not si[I_HAS_SUPPORT]):
                kernel.reinit_contact(R, p, d, P, kin_p[r, foot].copy(), kin_cp[r, foot] + S_c)
                si[I_HAS_SUPPORT] = 1
            si[I_HAS_SUPPORT] = 1 if (si[I_HAS_SUPPORT] and foot >= 0) else 0
            if measure and si[I_HAS_SUPPORT]:
                meas_cols[0], meas_feet[0] = 0, foot
                L = 1
            j = si[I_N_KIN] - base_kin
            if j < st_foot.shape[0]:
                st_foot[j], st_action[j], st_prev[j], st_measure[j] = foot, action, previous, measure
        if L > 0:
            use_orientation = cfg[C_USE_ORIENT] != 0.0 and cfg[C_HAS_N] != 0.0 and si[I_N_SURF] > 0
            if cfg[C_USE_ORIENT] != 0.0 and not use_orientation:
                si[I_ORI_BEFORE] += 1
            cols = meas_cols[:L].copy()
            hp = np.empty((L, 3))
            cp = np.empty((L, 3, 3))
            nb = np.zeros((L, 3))
            cr = np.zeros((L, 3, 3))
            for l in range(L):
                hp[l] = kin_p[r, meas_feet[l]]
                cp[l] = kin_cp[r, meas_feet[l]] + S_c
                if use_orientation:
                    nb[l] = kin_n[r, meas_feet[l]]
                    cr[l] = kin_cr[r, meas_feet[l]]
            n_s = np.zeros(3)
            n_lin = up.copy()
            B = np.zeros((3, 2))
            if use_orientation:
                R_s, _, _, _ = surface_at(surf_t, surf_R, surf_p, surf_v, surf_w, si[I_N_SURF], t)
                n_s = R_s[:, 2].copy()
                n_lin = smoothed_normal(surf_t, surf_nsum, si[I_N_SURF], t, cfg[C_SMOOTHING], cfg[C_SURF_STD], up)
                B = plane_basis_of(n_lin)
                si[I_UPD_ORI] += L
            w2, logd = kernel.contact_update(R, v, p, d, bias, P, cols, hp, cp, use_orientation, nb, cr, n_s, n_lin,
                                             B, cfg[C_SURF_STD] ** 2, cfg[C_TILT_VAR])
            si[I_UPD_POS] += L
            _count_innovations(sf, si, w2, logd, 5 if use_orientation else 3, KIND_POSITION)
        j = si[I_N_KIN] - base_kin
        if j < kin_R.shape[1]:                  # the states at the kinematics samples are kept
            kin_R[:, j], kin_v[:, j], kin_pp[:, j] = R, v, p
        si[I_N_KIN] += 1
    return d, P

