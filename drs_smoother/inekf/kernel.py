"""The compiled InEKF core (numba): propagation, the stacked contact update, the jump, contact add/remove.

Every function works in place on the batched state arrays of state.FilterState (M trials in
lockstep): R (M, 3, 3), v (M, 3), p (M, 3), d (M, K, 3), bias (M, 6) (or (M, 0) without biases),
P (M, n, n) with the tangent layout [xi_R, xi_v, xi_p, xi_d_0 .. xi_d_K-1, (bg, ba)]. With the flat foot
(FilterConfig.flat_feet) the last column is the support sole's rotation Rf (M, 1, 3, 3): its d column stays at
the origin and its 3 states are the rotation's right-invariant error, Rf^ = Exp(xi_f) Rf (state.py).
The formulas are those of process.py, measurements.py and state.py (module docstrings there);
compiled once per machine (`cache=True`), so a second run pays no compile.
Small matrices are handled with explicit loops: at these sizes they beat BLAS calls.
"""
from __future__ import annotations

import math

import numpy as np

from ..lie import SERIES, SMALL_ANGLE
from ..numba_cache import interpreted, njit

_SERIES4 = np.ascontiguousarray(SERIES[:4])
_SMALL = float(SMALL_ANGLE)


@njit(cache=True, internal=True)
def coefficients(theta):
    """(a, b, c, q2) of lie._coefficients for one angle: sin t / t, (1 - cos t)/t^2, (t - sin t)/t^3,
    (t^2 + 2 cos t - 2)/(2 t^4); Taylor series below SMALL_ANGLE."""
    if theta < _SMALL:
        t2 = theta * theta
        c0 = c1 = c2 = c3 = 0.0
        for j in range(4, -1, -1):
            c0 = c0 * t2 + _SERIES4[0, j]
            c1 = c1 * t2 + _SERIES4[1, j]
            c2 = c2 * t2 + _SERIES4[2, j]
            c3 = c3 * t2 + _SERIES4[3, j]
        return c0, c1, c2, c3
    sn, cs = math.sin(theta), math.cos(theta)
    t2 = theta * theta
    return sn / theta, (1.0 - cs) / t2, (theta - sn) / (t2 * theta), (t2 + 2.0 * cs - 2.0) / (2.0 * t2 * t2)


@njit(cache=True, internal=True)
def _hat(w, out):
    out[0, 0], out[0, 1], out[0, 2] = 0.0, -w[2], w[1]
    out[1, 0], out[1, 1], out[1, 2] = w[2], 0.0, -w[0]
    out[2, 0], out[2, 1], out[2, 2] = -w[1], w[0], 0.0


@njit(cache=True, internal=True, inline="always")
def _hat_squared(x, y, z):
    """W = (x, y, z)^ and W W as nested tuples (no arrays: these run several times per IMU sample); W W's
    entries are small_matmul's products summed in its order."""
    W = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    W2 = ((W[0][1] * W[1][0] + W[0][2] * W[2][0], W[0][2] * W[2][1], W[0][1] * W[1][2]),
          (W[1][2] * W[2][0], W[1][0] * W[0][1] + W[1][2] * W[2][1], W[1][0] * W[0][2]),
          (W[2][1] * W[1][0], W[2][0] * W[0][1], W[2][0] * W[0][2] + W[2][1] * W[1][2]))
    return W, W2


@njit(cache=True, internal=True)
def _so3_series(phi):
    """(I + a W + b W^2, I + b W + c W^2, 1/2 I + c W + q2 W^2) of phi: Exp, J_l and the G2 term."""
    return _so3_series_of(phi[0], phi[1], phi[2])


@njit(cache=True, internal=True)
def _so3_series_of(x, y, z):
    """_so3_series of phi = (x, y, z)."""
    a, b, c, q2 = coefficients(math.sqrt(x * x + y * y + z * z))
    W, W2 = _hat_squared(x, y, z)
    G = np.empty((3, 3, 3))             # (one allocation)
    G0, G1, G2 = G[0], G[1], G[2]
    for i in range(3):
        for j in range(3):
            e = 1.0 if i == j else 0.0
            G0[i, j] = e + a * W[i][j] + b * W2[i][j]
            G1[i, j] = e + b * W[i][j] + c * W2[i][j]
            G2[i, j] = 0.5 * e + c * W[i][j] + q2 * W2[i][j]
    return G0, G1, G2


@njit(cache=True, internal=True)
def so3_exp_tuple(x, y, z):
    """Exp((x, y, z)) as nested tuples (rows; _so3_series' first term, no array)."""
    a, b, _, _ = coefficients(math.sqrt(x * x + y * y + z * z))
    W, W2 = _hat_squared(x, y, z)
    return ((1.0 + a * W[0][0] + b * W2[0][0], 0.0 + a * W[0][1] + b * W2[0][1], 0.0 + a * W[0][2] + b * W2[0][2]),
            (0.0 + a * W[1][0] + b * W2[1][0], 1.0 + a * W[1][1] + b * W2[1][1], 0.0 + a * W[1][2] + b * W2[1][2]),
            (0.0 + a * W[2][0] + b * W2[2][0], 0.0 + a * W[2][1] + b * W2[2][1], 1.0 + a * W[2][2] + b * W2[2][2]))


@njit(cache=True, internal=True)
def so3_exp(phi):
    """Exp(phi) (3, 3) of one rotation vector."""
    E = so3_exp_tuple(phi[0], phi[1], phi[2])
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R[i, j] = E[i][j]
    return R


@njit(cache=True, internal=True, inline="always")
def small_matmul_into(A, B, out):
    """out <- A B by explicit loops, skipping the zeros of A (at these sizes faster than a BLAS call; the
    transition and the Jacobians are mostly zeros)."""
    out[:] = 0.0
    for i in range(A.shape[0]):
        for k in range(A.shape[1]):
            a = A[i, k]
            if a != 0.0:
                for j in range(B.shape[1]):
                    out[i, j] += a * B[k, j]


@njit(cache=True, internal=True)
def small_matmul(A, B):
    """A B (small_matmul_into, into a new array)."""
    out = np.empty((A.shape[0], B.shape[1]))
    small_matmul_into(A, B, out)
    return out


@njit(cache=True, internal=True)
def small_matmul_t_into(A, B, out):
    """out <- A B^T by explicit loops, skipping the zeros of B."""
    out[:] = 0.0
    for j in range(B.shape[0]):
        for k in range(B.shape[1]):
            b = B[j, k]
            if b != 0.0:
                for i in range(A.shape[0]):
                    out[i, j] += A[i, k] * b


@njit(cache=True, internal=True)
def small_matmul_t(A, B):
    """A B^T (small_matmul_t_into, into a new array)."""
    out = np.empty((A.shape[0], B.shape[0]))
    small_matmul_t_into(A, B, out)
    return out


@njit(cache=True, internal=True)
def small_matvec(A, x):
    """A x (A (a, b), x (b,))."""
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        acc = 0.0
        for k in range(A.shape[1]):
            acc += A[i, k] * x[k]
        out[i] = acc
    return out


if interpreted():       # the interpreted core (numba_cache.interpret_uncompiled): NumPy's products, not loops
    def small_matmul_into(A, B, out):       # noqa: F811
        out[...] = A @ B

    def small_matmul_t_into(A, B, out):     # noqa: F811
        out[...] = A @ B.T

    def small_matmul(A, B):         # noqa: F811
        return A @ B

    def small_matmul_t(A, B):       # noqa: F811
        return A @ B.T

    def small_matvec(A, x):         # noqa: F811
        return A @ x


@njit(cache=True, internal=True)
def _sandwich(A, X):
    """A X A^T."""
    return small_matmul_t(small_matmul(A, X), A)


@njit(cache=True, internal=True)
def _sandwich_into(A, X, tmp, out):
    """out <- A X A^T (_sandwich's products; tmp: A X's room)."""
    small_matmul_into(A, X, tmp)
    small_matmul_t_into(tmp, A, out)


@njit(cache=True, internal=True)
def _mean_step(R, v, p, d, m, G0, U1, U2, vd, dt, g):
    """ZOH mean of trial m with the increments U1 = G1 a dt, U2 = G2 a dt^2 (base frame)."""
    Rm = R[m]
    for i in range(3):
        ru1 = Rm[i, 0] * U1[0] + Rm[i, 1] * U1[1] + Rm[i, 2] * U1[2]
        ru2 = Rm[i, 0] * U2[0] + Rm[i, 1] * U2[1] + Rm[i, 2] * U2[2]
        p[m, i] = p[m, i] + v[m, i] * dt + ru2 + 0.5 * g[i] * dt * dt
        v[m, i] = v[m, i] + ru1 + g[i] * dt
    for i in range(3):                  # R <- R G0, row by row
        r0, r1, r2 = Rm[i, 0], Rm[i, 1], Rm[i, 2]
        for j in range(3):
            Rm[i, j] = r0 * G0[0, j] + r1 * G0[1, j] + r2 * G0[2, j]
    for k in range(d.shape[1]):
        for i in range(3):
            d[m, k, i] = d[m, k, i] + vd[m, k, i] * dt


@njit(cache=True, internal=True)
def propagate_isotropic(R, v, p, d, P, gyro, accel, vd, vl, wl, dt, g, s_gyro, s_accel, s_contact):
    """One prediction step without biases, in place: P = Phi (P + Q dt) Phi^T, then the mean.

    Q = Ad Qc Ad^T = s_g^2 C C^T + blockdiag(0, s_a^2 I, 0, s_d^2 I ...), C = [I; v^; p^; d^] (every
    noise block is isotropic); Phi = I + dt A + dt^2/2 A^2 (error_dynamics' A; exact when wl = 0,
    where A^3 = 0): g^ dt in (v, R), I dt in (p, v), g^ dt^2/2 in (p, R), (I + dt/2 W) B dt in
    (d_k, R) with B = v~d_lin^ - W d^ and dt W + dt^2/2 W^2 in (d_k, d_k), W = wl_k^.
    vd: v~d of the mean, vl: v~d of Phi, wl: the surface's angular velocity where v~d is the surface
    twist at the estimated contact point (0 where it is measured), all (M, K, 3). Phi is applied by
    its blocks (rows, then columns), in place on each trial's P."""
    if dt <= 0.0:
        return
    M, K, n = R.shape[0], d.shape[1], P.shape[1]
    G0, G1, G2 = _so3_series_of(gyro[0] * dt, gyro[1] * dt, gyro[2] * dt)
    work = np.empty(6 + 9 * (2 + K))    # U, then A: the (v, R), (p, R), (d_k, R) blocks of Phi (one allocation)
    U = work[0:6].reshape((2, 3))
    U1, U2 = U[0], U[1]
    for i in range(3):                  # small_matvec(G1, accel) * dt, small_matvec(G2, accel) * dt^2
        a1 = a2 = 0.0
        for k in range(3):
            a1 += G1[i, k] * accel[k]
            a2 += G2[i, k] * accel[k]
        U1[i], U2[i] = a1 * dt, a2 * (dt * dt)
    A = work[6:].reshape((2 + K, 3, 3))
    for m in range(M):
        X = P[m]                        # (in place)
        _group_noise_and_blocks(X, v, p, d, vl, wl, m, dt, g, s_gyro, s_accel, s_contact, n, A)
        _transition_rows(X, A, dt, K)
        _transition_columns(X, A, dt, K)
        _mean_step(R, v, p, d, m, G0, U1, U2, vd, dt, g)


@njit(cache=True, internal=True)
def propagate_biased(R, v, p, d, bias, P, gyro, accel, vd, vl, wl, dt, g, s_gyro, s_accel, s_contact,
                     s_gyro_bias, s_accel_bias):
    """propagate_isotropic with the gyro and accelerometer biases [bg, ba] as the last 6 states, in
    place: P = Phi (P + Q dt) Phi^T with Phi = [[Phi_g, Phi_gb], [0, I]] (Phi_g: propagate_isotropic's,
    by its blocks, to A^2: exact while no contact point moves with a rotating surface, O(dt^3) from
    propagate_general's A^3 series in the d rows when one does) and Phi_gb = -(dt I + dt^2/2 A_g +
    dt^3/6 A_g^2) Ad_X^[:, (R, v)], the coupling of the group error to the biases (error_dynamics' bias
    columns); Q adds s_bg^2, s_ba^2 on the biases. The mean with each trial's bias-corrected inputs."""
    if dt <= 0.0:
        return
    M, K, n = R.shape[0], d.shape[1], P.shape[1]
    ng = n - 6
    A = np.empty((2 + K, 3, 3))
    X = np.empty((n, n))
    Pgb = np.empty((ng, 6))
    T = np.empty((ng, n))
    for m in range(M):
        X[:] = P[m]
        for i in range(3):
            X[ng + i, ng + i] += s_gyro_bias * s_gyro_bias * dt
            X[ng + 3 + i, ng + 3 + i] += s_accel_bias * s_accel_bias * dt
        _group_noise_and_blocks(X, v, p, d, vl, wl, m, dt, g, s_gyro, s_accel, s_contact, ng, A)
        _bias_coupling(R, v, p, d, vl, wl, m, dt, g, ng, Pgb)
        for i in range(ng):                       # rows: Phi_g X_g. (blocks) + Phi_gb X_b.
            for j in range(n):
                acc = 0.0
                for c in range(6):
                    acc += Pgb[i, c] * X[ng + c, j]
                T[i, j] = acc
        _transition_rows(X, A, dt, K)
        X[:ng, :] += T
        for i in range(ng):                       # columns: X_.g Phi_g^T (blocks) + X_.b Phi_gb^T
            for j in range(n):
                acc = 0.0
                for c in range(6):
                    acc += X[j, ng + c] * Pgb[i, c]
                T[i, j] = acc
        _transition_columns(X, A, dt, K)
        X[:, :ng] += T.T
        P[m] = X
        _mean_trial(R, v, p, d, bias, m, gyro, accel, vd, dt, g)


@njit(cache=True, internal=True)
def _bias_coupling(R, v, p, d, vl, wl, m, dt, g, ng, out):
    """out (ng, 6) = -(dt I + dt^2/2 A_g + dt^3/6 A_g^2) [Ad_X^[:, R], Ad_X^[:, v]] on the group rows, by
    blocks (A_g: g^ in (v, R), I in (p, v), B_k = v~d_lin^ - W d_k^ in (d_k, R), W = wl_k^ in (d_k, d_k);
    A_g^3 terms vanish on these columns but the d_k rows'). Gyro-bias columns, rows R, v, p, d_k:
    -dt R; -dt v^R - dt^2/2 g^R; -dt p^R - dt^2/2 v^R - dt^3/6 g^R;
    -dt d^R - dt^2/2 (B R + W d^R) - dt^3/6 W (B R + W d^R). Accelerometer-bias columns: 0; -dt R;
    -dt^2/2 R; 0."""
    K = d.shape[1]
    Rm = R[m]
    H = np.empty((3, 3))
    _hat(v[m], H)
    vR = small_matmul(H, Rm)
    _hat(p[m], H)
    pR = small_matmul(H, Rm)
    _hat(g, H)
    gR = small_matmul(H, Rm)
    out[:] = 0.0
    h2, h3 = 0.5 * dt * dt, dt * dt * dt / 6.0
    for i in range(3):
        for j in range(3):
            out[i, j] = -dt * Rm[i, j]
            out[3 + i, j] = -dt * vR[i, j] - h2 * gR[i, j]
            out[6 + i, j] = -dt * pR[i, j] - h2 * vR[i, j] - h3 * gR[i, j]
            out[3 + i, 3 + j] = -dt * Rm[i, j]
            out[6 + i, 3 + j] = -h2 * Rm[i, j]
    Wv, Ww, Wd = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    for k in range(K):
        o = 9 + 3 * k
        _hat(d[m, k], Wd)
        dR = small_matmul(Wd, Rm)
        _hat(vl[m, k], Wv)
        _hat(wl[m, k], Ww)
        BR = small_matmul(Wv - small_matmul(Ww, Wd), Rm) + small_matmul(Ww, dR)       # B R + W d^R
        WBR = small_matmul(Ww, BR)
        for i in range(3):
            for j in range(3):
                out[o + i, j] = -dt * dR[i, j] - h2 * BR[i, j] - h3 * WBR[i, j]


@njit(cache=True, internal=True)
def _group_noise_and_blocks(X, v, p, d, vl, wl, m, dt, g, s_gyro, s_accel, s_contact, ng, A):
    """Trial m's step on the group block (the first ng states) of X in place: X += Q dt there
    (propagate_isotropic's Q), then the (d_k, d_k) blocks of Phi when a contact point moves with a
    rotating surface (_contact_blocks, on every column); fills A with the (v, R), (p, R), (d_k, R)
    blocks of Phi."""
    K = d.shape[1]
    buf = np.empty(63 + 9 * K + 9 * (2 + K))    # one allocation (this runs at every step):
    work = buf[0:63].reshape((7, 3, 3))         # the 3x3 temporaries,
    gx, W, Wd, Ww, Bk, WB, WW = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
    _hat(g, gx)
    for i in range(3):
        for j in range(3):
            A[0, i, j] = dt * gx[i, j]
            A[1, i, j] = 0.5 * dt * dt * gx[i, j]
    Dd = buf[63:63 + 9 * K].reshape((K, 3, 3))      # the (d_k, d_k) blocks of Phi - I,
    Dd[:] = 0.0
    C = buf[63 + 9 * K:].reshape((3 * (2 + K), 3))  # C
    moving = False
    sg2, sa2, sd2 = s_gyro * s_gyro, s_accel * s_accel, s_contact * s_contact
    _hat(v[m], W)
    C[0:3] = W
    _hat(p[m], W)
    C[3:6] = W
    for k in range(K):
        _hat(d[m, k], Wd)
        C[6 + 3 * k:9 + 3 * k] = Wd
        _hat(vl[m, k], W)
        if wl[m, k, 0] != 0.0 or wl[m, k, 1] != 0.0 or wl[m, k, 2] != 0.0:
            moving = True
            _hat(wl[m, k], Ww)
            small_matmul_into(Ww, Wd, WB)
            for i in range(3):
                for j in range(3):
                    Bk[i, j] = W[i, j] - WB[i, j]
            small_matmul_into(Ww, Bk, WB)
            small_matmul_into(Ww, Ww, WW)
            for i in range(3):
                for j in range(3):
                    A[2 + k, i, j] = dt * Bk[i, j] + 0.5 * dt * dt * WB[i, j]
                    Dd[k, i, j] = dt * Ww[i, j] + 0.5 * dt * dt * WW[i, j]
        else:
            for i in range(3):
                for j in range(3):
                    A[2 + k, i, j] = dt * W[i, j]
    for i in range(3):
        X[i, i] += sg2 * dt
    for i in range(ng - 3):
        for j in range(3):
            q = sg2 * dt * C[i, j]
            X[3 + i, j] += q
            X[j, 3 + i] += q
        for j in range(ng - 3):
            X[3 + i, 3 + j] += sg2 * dt * (C[i, 0] * C[j, 0] + C[i, 1] * C[j, 1] + C[i, 2] * C[j, 2])
    for i in range(3, 6):
        X[i, i] += sa2 * dt
    for i in range(9, ng):
        X[i, i] += sd2 * dt
    if moving:
        _contact_blocks(X, Dd, K)


@njit(cache=True, internal=True)
def _contact_blocks(X, Dd, K):
    """X <- D X D^T for D = I + blockdiag(0, 0, 0, Dd_k ...): the (d_k, d_k) blocks of Phi, applied before
    the other blocks (Phi = Phi_0 D exactly: only the d_k rows of Phi_0 have entries in the d_k columns,
    the identity)."""
    n = X.shape[0]
    for k in range(K):
        o = 9 + 3 * k
        for j in range(n):                        # rows
            r0, r1, r2 = X[o, j], X[o + 1, j], X[o + 2, j]
            for i in range(3):
                X[o + i, j] += Dd[k, i, 0] * r0 + Dd[k, i, 1] * r1 + Dd[k, i, 2] * r2
        for j in range(n):                        # columns
            r0, r1, r2 = X[j, o], X[j, o + 1], X[j, o + 2]
            for i in range(3):
                X[j, o + i] += Dd[k, i, 0] * r0 + Dd[k, i, 1] * r1 + Dd[k, i, 2] * r2


@njit(cache=True, internal=True)
def _transition_rows(X, A, dt, K):
    """X <- Phi X for Phi = I + [A_0 in (v, R), A_1 in (p, R), dt I in (p, v), A_2+k in (d_k, R)]
    (rows p before v: p reads the old v)."""
    for j in range(X.shape[1]):
        r0, r1, r2 = X[0, j], X[1, j], X[2, j]
        for i in range(3):
            X[6 + i, j] += A[1, i, 0] * r0 + A[1, i, 1] * r1 + A[1, i, 2] * r2 + dt * X[3 + i, j]
        for i in range(3):
            X[3 + i, j] += A[0, i, 0] * r0 + A[0, i, 1] * r1 + A[0, i, 2] * r2
        for k in range(K):
            for i in range(3):
                X[9 + 3 * k + i, j] += A[2 + k, i, 0] * r0 + A[2 + k, i, 1] * r1 + A[2 + k, i, 2] * r2


@njit(cache=True, internal=True)
def _transition_columns(X, A, dt, K):
    """X <- X Phi^T (the transpose of _transition_rows)."""
    for j in range(X.shape[0]):
        r0, r1, r2 = X[j, 0], X[j, 1], X[j, 2]
        for i in range(3):
            X[j, 6 + i] += A[1, i, 0] * r0 + A[1, i, 1] * r1 + A[1, i, 2] * r2 + dt * X[j, 3 + i]
        for i in range(3):
            X[j, 3 + i] += A[0, i, 0] * r0 + A[0, i, 1] * r1 + A[0, i, 2] * r2
        for k in range(K):
            for i in range(3):
                X[j, 9 + 3 * k + i] += A[2 + k, i, 0] * r0 + A[2 + k, i, 1] * r1 + A[2 + k, i, 2] * r2


@njit(cache=True, internal=True)
def inflate_for_hole(R, v, p, d, P, accel_held, T, s_w, s_a):
    """P += the covariance of an IMU hole of T s: the angular velocity and acceleration, unmeasured, differ
    from the held sample by constant w ~ N(0, s_w^2 I) and a ~ N(0, s_a^2 I) (world axes), so that
    dtheta = T w, dv = T a - T^2/2 [f]x w, dp = T^2/2 a - T^3/6 [f]x w (f = R accel_held, the world
    specific force: a tilt error turns it), mapped to the right-invariant errors (xi_v = dv + [v]x dtheta,
    xi_p = dp + [p]x dtheta, xi_d = [d]x dtheta: the contact points do not move)."""
    M, K = R.shape[0], d.shape[1]
    n = P.shape[1]
    F = np.empty((3, 3))
    W = np.empty((3, 3))
    for m in range(M):
        _hat(small_matvec(R[m], accel_held), F)
        A = np.zeros((9, 6))
        for i in range(3):
            A[i, i] = T
            A[3 + i, 3 + i] = T
            A[6 + i, 3 + i] = 0.5 * T * T
            for j in range(3):
                A[3 + i, j] = -0.5 * T * T * F[i, j]
                A[6 + i, j] = -T * T * T / 6.0 * F[i, j]
        J = np.zeros((n, 9))
        for i in range(9):
            J[i, i] = 1.0
        for c in range(2 + K):
            _hat(v[m] if c == 0 else (p[m] if c == 1 else d[m, c - 2]), W)
            s = 3 + 3 * c
            J[s:s + 3, 0:3] = W
        G = J @ A                                       # (n, 6)
        for i in range(n):
            for j in range(n):
                acc = 0.0
                for k in range(3):
                    acc += s_w * s_w * G[i, k] * G[j, k] + s_a * s_a * G[i, 3 + k] * G[j, 3 + k]
                P[m, i, j] += acc


@njit(cache=True, internal=True)
def adjoint(R, v, p, d, m, n, with_bias):
    """(n, n) Ad_X^ of trial m on the group part, identity on the biases."""
    K = d.shape[1]
    Ad = np.zeros((n, n))
    W = np.empty((3, 3))
    Rm = R[m]
    Ad[0:3, 0:3] = Rm
    for c in range(2 + K):
        col = v[m] if c == 0 else (p[m] if c == 1 else d[m, c - 2])
        _hat(col, W)
        s = 3 + 3 * c
        Ad[s:s + 3, s:s + 3] = Rm
        Ad[s:s + 3, 0:3] = small_matmul(W, Rm)
    if with_bias:
        for i in range(n - 6, n):
            Ad[i, i] = 1.0
    return Ad


@njit(cache=True, internal=True)
def error_dynamics(R, v, p, d, m, n, with_bias, vl, wl, g):
    """A (n, n) of trial m's right-invariant error: [[0],[g^,0],[0,I,0],[(v~d_lin)^ - W d^,0,0,W]],
    W = wl^ the surface's angular velocity where v~d is the surface twist at the estimated contact
    point (v_s + w_s x (d - p_s): xi_d' gains W dd, dd = xi_d - d^ xi_R; 0 where v~d is measured),
    and, with biases, the columns -Ad_X^[:, R] (gyro bias) and -Ad_X^[:, v] (accel bias)."""
    K = d.shape[1]
    A = np.zeros((n, n))
    W = np.empty((3, 3))
    _hat(g, W)
    A[3:6, 0:3] = W
    for i in range(3):
        A[6 + i, 3 + i] = 1.0
    Ww = np.empty((3, 3))
    Wd = np.empty((3, 3))
    for k in range(K):
        o = 9 + 3 * k
        _hat(vl[m, k], W)
        _hat(wl[m, k], Ww)
        _hat(d[m, k], Wd)
        A[o:o + 3, 0:3] = W - small_matmul(Ww, Wd)
        A[o:o + 3, o:o + 3] = Ww
    if with_bias:
        Ad = adjoint(R, v, p, d, m, n, with_bias)
        ng = 9 + 3 * K
        for i in range(ng):
            for j in range(3):
                A[i, ng + j] = -Ad[i, j]
                A[i, ng + 3 + j] = -Ad[i, 3 + j]
    return A


@njit(cache=True, internal=True)
def transition(A, dt, with_bias):
    """Phi = expm(A dt) by its series: to A^2 without biases (exact while no contact point moves with
    a rotating surface: A^3 = 0), to A^3 with them."""
    Adt = A * dt
    A2 = small_matmul(Adt, Adt)
    Phi = np.eye(A.shape[0]) + Adt + 0.5 * A2
    if with_bias:
        Phi += small_matmul(A2, Adt) / 6.0
    return Phi


@njit(cache=True, internal=True)
def _mean_trial(R, v, p, d, bias, m, gyro, accel, vd, dt, g):
    """The ZOH mean of trial m with its bias-corrected inputs gyro, accel (3,)."""
    w, a = gyro.copy(), accel.copy()
    if bias.shape[1] == 6:
        for i in range(3):
            w[i] -= bias[m, i]
            a[i] -= bias[m, 3 + i]
    G0, G1, G2 = _so3_series(w * dt)
    _mean_step(R, v, p, d, m, G0, small_matvec(G1, a) * dt, small_matvec(G2, a) * (dt * dt), vd, dt, g)


@njit(cache=True, internal=True)
def propagate_mean(R, v, p, d, bias, gyro, accel, vd, dt, g):
    """Exact ZOH integration of the mean over dt, in place, with per-trial inputs gyro, accel (M, 3)
    corrected by the biases (bias (M, 6) or (M, 0)): R+ = R G0, v+ = v + R G1 a dt + g dt,
    p+ = p + v dt + R G2 a dt^2 + g dt^2/2, d+ = d + v~d dt."""
    for m in range(R.shape[0]):
        _mean_trial(R, v, p, d, bias, m, gyro[m], accel[m], vd, dt, g)


@njit(cache=True, internal=True)
def propagate_general(R, v, p, d, bias, P, gyro, accel, vd, vl, wl, dt, g, qc_diag):
    """One prediction step with biases (or any diagonal Qc), in place: A at the pre-step estimate,
    Qd = Phi Ad Qc Ad^T Phi^T dt, P = Phi P Phi^T + Qd; then the mean (bias (M, 6), or (M, 0) for none)."""
    if dt <= 0.0:
        return
    n = P.shape[1]
    with_bias = bias.shape[1] == 6
    for m in range(R.shape[0]):
        Phi = transition(error_dynamics(R, v, p, d, m, n, with_bias, vl, wl, g), dt, with_bias)
        G = small_matmul(Phi, adjoint(R, v, p, d, m, n, with_bias))
        P[m] = _sandwich(Phi, P[m]) + small_matmul_t(G * qc_diag, G) * dt
        _mean_trial(R, v, p, d, bias, m, gyro, accel, vd, dt, g)


@njit(cache=True)
def retract(R, v, p, d, bias, m, delta, Rf):
    """Trial m: X^ <- Exp(delta) X^ (columns c <- dR c + J_l rho), b^ <- b^ + delta_bias. With Rf (M, nf, 3, 3)
    the last nf columns of d are rotations: Rf <- Exp(delta_c) Rf, their d column left at the origin."""
    K, n_rot = d.shape[1], Rf.shape[1]
    dR, J, _ = _so3_series(delta[0:3])
    for c in range(2 + K):
        o = 3 + 3 * c
        if c - 2 >= K - n_rot:
            Rr = Rf[m, c - 2 - (K - n_rot)]
            E = so3_exp(delta[o:o + 3])
            for j in range(3):
                r0, r1, r2 = Rr[0, j], Rr[1, j], Rr[2, j]
                for i in range(3):
                    Rr[i, j] = E[i, 0] * r0 + E[i, 1] * r1 + E[i, 2] * r2
            continue
        col = v[m] if c == 0 else (p[m] if c == 1 else d[m, c - 2])     # a view: updated in place
        x0, x1, x2 = col[0], col[1], col[2]
        for i in range(3):
            col[i] = (dR[i, 0] * x0 + dR[i, 1] * x1 + dR[i, 2] * x2
                      + J[i, 0] * delta[o] + J[i, 1] * delta[o + 1] + J[i, 2] * delta[o + 2])
    Rm = R[m]
    for j in range(3):                  # R <- dR R, column by column
        r0, r1, r2 = Rm[0, j], Rm[1, j], Rm[2, j]
        for i in range(3):
            Rm[i, j] = dR[i, 0] * r0 + dR[i, 1] * r1 + dR[i, 2] * r2
    if bias.shape[1] == 6:
        ng = 9 + 3 * K
        for i in range(6):
            bias[m, i] += delta[ng + i]


@njit(cache=True, internal=True)
def _cholesky(S, L):
    """Lower Cholesky factor of the symmetric S into L; False when S is not positive definite."""
    k = S.shape[0]
    for j in range(k):
        acc = S[j, j]
        for c in range(j):
            acc -= L[j, c] * L[j, c]
        if not acc > 0.0:
            return False
        L[j, j] = math.sqrt(acc)
        for i in range(j + 1, k):
            acc = S[i, j]
            for c in range(j):
                acc -= L[i, c] * L[j, c]
            L[i, j] = acc / L[j, j]
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True, internal=True)
def _forward(L, B):
    """B <- L^-1 B in place (B (k, r))."""
    k, r = B.shape
    for i in range(k):
        for c in range(r):
            acc = B[i, c]
            for j in range(i):
                acc -= L[i, j] * B[j, c]
            B[i, c] = acc / L[i, i]


@njit(cache=True, internal=True)
def _times_h_transpose(X, H, nz, n_nz, out):
    """out = X H^T over the nonzero columns nz[c, :n_nz[c]] of each row c of H."""
    for i in range(X.shape[0]):
        for c in range(H.shape[0]):
            acc = 0.0
            for q in range(n_nz[c]):
                j = nz[c, q]
                acc += X[i, j] * H[c, j]
            out[i, c] = acc


@njit(cache=True, internal=True)
def update(R, v, p, d, bias, P, z, H, N, Rf=None):
    """update_rows; returns the NIS z^T S^-1 z per trial."""
    w2, _ = update_rows(R, v, p, d, bias, P, z, H, N, Rf)
    return w2.sum(axis=1)


@njit(cache=True, internal=True)
def update_rows(R, v, p, d, bias, P, z, H, N, Rf=None):
    """_update_rows; Rf: the flat foot's rotations (retract; a kind's update passes its state's, x.Rf), None:
    none."""
    if Rf is None:
        return _update_rows(R, v, p, d, bias, P, z, H, N, np.empty((R.shape[0], 0, 3, 3)))
    return _update_rows(R, v, p, d, bias, P, z, H, N, Rf)


@njit(cache=True, internal=True)
def _update_rows(R, v, p, d, bias, P, z, H, N, Rf):
    """Right-invariant EKF update of every trial in place, z (M, k), H (M, k, n), N (M, k, k):
    S = H P H^T + N, K = P H^T S^-1, X^ <- Exp(K z) X^, P <- P - K S K^T (symmetric by construction:
    P H^T L^-T (P H^T L^-T)^T with S = L L^T). Returns per trial and innovation row a the squared
    whitened innovation (L^-1 z)_a^2 and log L_aa^2: row a's term of the NIS and of log det S, the
    innovation taken row after row (a's given the rows before it; their sums are the NIS and log det S)."""
    M, n, k = P.shape[0], P.shape[1], z.shape[1]
    buf = np.empty(2 * M * k + n * k + 2 * k * k + k * (n + 1) + n)     # (one allocation of each type)
    w2 = buf[0:M * k].reshape((M, k))
    logd = buf[M * k:2 * M * k].reshape((M, k))
    o = 2 * M * k
    PHt = buf[o:o + n * k].reshape((n, k))
    S = buf[o + n * k:o + n * k + k * k].reshape((k, k))
    L = buf[o + n * k + k * k:o + n * k + 2 * k * k].reshape((k, k))
    o += n * k + 2 * k * k
    B = buf[o:o + k * (n + 1)].reshape((k, n + 1))        # [ (P H^T)^T | z ], then L^-1 of it
    delta = buf[o + k * (n + 1):]
    ibuf = np.empty(k * n + k, np.int64)
    nz = ibuf[0:k * n].reshape((k, n))          # the nonzero columns of each row of H
    n_nz = ibuf[k * n:]
    for m in range(M):
        Hm, Pm = H[m], P[m]
        for c in range(k):
            n_nz[c] = 0
            for j in range(n):
                if Hm[c, j] != 0.0:
                    nz[c, n_nz[c]] = j
                    n_nz[c] += 1
        _times_h_transpose(Pm, Hm, nz, n_nz, PHt)      # P H^T
        _times_h_transpose(PHt.T, Hm, nz, n_nz, S)     # (H P H^T)^T, symmetrised below
        for a in range(k):                      # symmetrised, plus the noise
            for b in range(a):
                sym = 0.5 * (S[a, b] + S[b, a]) + 0.5 * (N[m, a, b] + N[m, b, a])
                S[a, b] = sym
                S[b, a] = sym
            S[a, a] += N[m, a, a]
        if not _cholesky(S, L):
            raise ValueError("InEKF update: innovation covariance not positive definite")
        for a in range(k):
            for i in range(n):
                B[a, i] = PHt[i, a]
            B[a, n] = z[m, a]
        _forward(L, B)                          # B = L^-1 [(P H^T)^T | z]
        for a in range(k):
            w2[m, a] = B[a, n] * B[a, n]
            logd[m, a] = 2.0 * np.log(L[a, a])
        for i in range(n):                      # delta = P H^T S^-1 z = (L^-1 PHt^T)^T (L^-1 z)
            acc = 0.0
            for a in range(k):
                acc += B[a, i] * B[a, n]
            delta[i] = acc
        for i in range(n):                      # P -= (L^-1 PHt^T)^T (L^-1 PHt^T)
            for j in range(i + 1):
                acc = 0.0
                for a in range(k):
                    acc += B[a, i] * B[a, j]
                x = 0.5 * (Pm[i, j] + Pm[j, i]) - acc
                Pm[i, j] = x
                Pm[j, i] = x
        retract(R, v, p, d, bias, m, delta, Rf)
    return w2, logd


@njit(cache=True, internal=True)
def contact_models(R, v, p, d, n, columns, h, cov_h, use_orientation, n_base_sole, cov_rot, n_world_surface,
                   n_linearize, B, surface_var, tilt_var):
    """Stacked (z, H, N) of the measured contact columns, per column the position rows (3) then, with
    use_orientation, the sole/surface-normal rows (2, projected on the plane basis B of n_linearize):
    position z = R^ h + p^ - d^_k, H = [0, 0, -I, I_k], N = R^ cov_h R^T;
    orientation z = B^T (R^ n_b - n_s), H = [B^T n_lin^, 0...], N = B^T R^ n_b^ cov_rot n_b^T R^T B
    + s_s^2 B^T n_lin^ n_lin^T B + tilt_var I."""
    M, L = R.shape[0], columns.shape[0]
    rows = 3 + (2 if use_orientation else 0)
    k_tot = L * rows
    zs = np.zeros(M * k_tot * (1 + n + k_tot))      # z, H, N in one allocation
    z = zs[0:M * k_tot].reshape((M, k_tot))
    H = zs[M * k_tot:M * k_tot * (1 + n)].reshape((M, k_tot, n))
    N = zs[M * k_tot * (1 + n):].reshape((M, k_tot, k_tot))
    sc = np.empty((10, 3, 3))           # the 3x3 (and 2x3, 2x2) temporaries
    Ns, nb, Np, tmp, nbc = sc[0], sc[1], sc[2], sc[3], sc[4]
    BtNs, Nsurf, BR, tmp2, No = sc[5, 0:2], sc[6, 0:2, 0:2], sc[7, 0:2], sc[8, 0:2], sc[9, 0:2, 0:2]
    _hat(n_linearize, Ns)
    small_matmul_into(B.T, Ns, BtNs)
    small_matmul_t_into(BtNs, BtNs, Nsurf)
    for i in range(2):
        for j in range(2):
            Nsurf[i, j] = surface_var * Nsurf[i, j]
    zp, z3 = np.empty(3), np.empty(3)
    for m in range(M):
        Rm = R[m]
        for l in range(L):
            k, o = columns[l], l * rows
            for i in range(3):          # small_matvec(Rm, h[l]) + p[m] - d[m, k]
                acc = 0.0
                for c in range(3):
                    acc += Rm[i, c] * h[l, c]
                zp[i] = acc + p[m, i] - d[m, k, i]
            _sandwich_into(Rm, cov_h[l], tmp, Np)
            for i in range(3):
                z[m, o + i] = zp[i]
                H[m, o + i, 6 + i] = -1.0
                H[m, o + i, 9 + 3 * k + i] = 1.0
                for j in range(3):
                    N[m, o + i, o + j] = Np[i, j]
            if use_orientation:
                for i in range(3):      # small_matvec(Rm, n_base_sole[l]) - n_world_surface
                    acc = 0.0
                    for c in range(3):
                        acc += Rm[i, c] * n_base_sole[l, c]
                    z3[i] = acc - n_world_surface[i]
                _hat(n_base_sole[l], nb)
                small_matmul_into(B.T, Rm, BR)
                _sandwich_into(nb, cov_rot[l], tmp, nbc)
                _sandwich_into(BR, nbc, tmp2, No)
                for i in range(2):
                    for j in range(2):
                        No[i, j] += Nsurf[i, j]
                for i in range(2):
                    z[m, o + 3 + i] = B[0, i] * z3[0] + B[1, i] * z3[1] + B[2, i] * z3[2]
                    for j in range(3):
                        H[m, o + 3 + i, j] = BtNs[i, j]
                    for j in range(2):
                        N[m, o + 3 + i, o + 3 + j] = No[i, j] + (tilt_var if i == j else 0.0)
    return z, H, N


@njit(cache=True, internal=True)
def contact_update(R, v, p, d, bias, P, columns, h, cov_h, use_orientation, n_base_sole, cov_rot,
                   n_world_surface, n_linearize, B, surface_var, tilt_var, Rf=None, R_base_sole=None):
    """contact_models, then update_rows (per column 3 position rows, then 2 orientation rows with use_orientation).
    With the flat foot (Rf (M, 1, 3, 3), one measured column: the support sole's, R_base_sole (L, 3, 3)) the
    position rows, then flat_foot_models' rows (the normal alignment on the sole's rotation)."""
    if Rf is None:
        return _contact_update(R, v, p, d, bias, P, columns, h, cov_h, use_orientation, n_base_sole, cov_rot,
                               n_world_surface, n_linearize, B, surface_var, tilt_var, np.empty((R.shape[0], 0, 3, 3)),
                               np.empty((0, 3, 3)))
    return _contact_update(R, v, p, d, bias, P, columns, h, cov_h, use_orientation, n_base_sole, cov_rot,
                           n_world_surface, n_linearize, B, surface_var, tilt_var, Rf, R_base_sole)


@njit(cache=True, internal=True)
def _contact_update(R, v, p, d, bias, P, columns, h, cov_h, use_orientation, n_base_sole, cov_rot,
                    n_world_surface, n_linearize, B, surface_var, tilt_var, Rf, R_base_sole):
    flat = Rf.shape[1] > 0
    z, H, N = contact_models(R, v, p, d, P.shape[1], columns, h, cov_h, use_orientation and not flat, n_base_sole,
                             cov_rot, n_world_surface, n_linearize, B, surface_var, tilt_var)
    if flat:
        z2, H2, N2 = flat_foot_models(R, Rf, P, d.shape[1] - 1, R_base_sole[0], cov_rot[0], tilt_var,
                                      use_orientation, n_world_surface, n_linearize, B, surface_var)
        z, H, N = stacked(z, H, N, z2, H2, N2)
    return _update_rows(R, v, p, d, bias, P, z, H, N, Rf)


@njit(cache=True, internal=True)
def flat_foot_models(R, Rf, P, k, R_base_sole, cov_rot, tilt_var, use_normal, n_world_surface, n_linearize, B,
                     surface_var):
    """(z, H, N) of the flat foot (Hartley's convention z = -H xi; k: the rotation's column; P (M, n, n)):
    the sole's rotation from the kinematics, z = Log(R^ bR_f Rf^^T) = xi_R - xi_f to first order, so
    H = [-I at R, I at f] for every state (the invariant form), N = R^ cov_rot R^T + tilt_var I (cov_rot: the
    kinematics' rotation noise, base frame, left); with use_normal the normal alignment on the sole's rotation,
    z = B^T (Rf^ e3 - n_s), H = [B^T n_lin^ at f], N = s_s^2 B^T n_lin^ n_lin^T B + tilt_var I.
    Each z less its second-order mean under P given the estimate (a second-order EKF's prediction; the truth
    Exp(-xi) X^): Log(Exp(a) Exp(-b)) = a - b - 1/2 a x b + ..., E[a x b] = eps : P_Rf; the true normal
    Exp(-x) n^ = n^ - x x n^ + 1/2 x x (x x n^), so E[z] = -1/2 B^T (P_ff n^ - tr(P_ff) n^).
    They matter where the heading is unknown (tenths of a radian) and the surface turns: the two nearly equal
    heading errors' difference is the heading's information, of their second order's size."""
    M, n = R.shape[0], P.shape[1]
    rows = 5 if use_normal else 3
    z, H, N = np.zeros((M, rows)), np.zeros((M, rows, n)), np.zeros((M, rows, rows))
    o = 9 + 3 * k
    Ns = np.empty((3, 3))
    _hat(n_linearize, Ns)
    BtNs = small_matmul(B.T, Ns)
    Nsurf = surface_var * small_matmul_t(BtNs, BtNs)
    for m in range(M):
        Rm, Rr = R[m], Rf[m, 0]
        zr = so3_log(small_matmul_t(small_matmul(Rm, R_base_sole), Rr))
        Pm = P[m]
        zr[0] += 0.5 * (Pm[1, o + 2] - Pm[2, o + 1])      # + 1/2 eps : P_Rf (the mean of -1/2 a x b removed)
        zr[1] += 0.5 * (Pm[2, o + 0] - Pm[0, o + 2])
        zr[2] += 0.5 * (Pm[0, o + 1] - Pm[1, o + 0])
        Nr = _sandwich(Rm, cov_rot)
        for i in range(3):
            z[m, i] = zr[i]
            H[m, i, i] = -1.0
            H[m, i, o + i] = 1.0
            for j in range(3):
                N[m, i, j] = Nr[i, j]
            N[m, i, i] += tilt_var
        if use_normal:
            nf = Rr[:, 2].copy()
            tr = Pm[o, o] + Pm[o + 1, o + 1] + Pm[o + 2, o + 2]
            z3 = nf - n_world_surface
            for i in range(3):                  # less its mean, -1/2 (P_ff n - tr(P_ff) n)
                z3[i] += 0.5 * (Pm[o + i, o] * nf[0] + Pm[o + i, o + 1] * nf[1] + Pm[o + i, o + 2] * nf[2] - tr * nf[i])
            for i in range(2):
                z[m, 3 + i] = B[0, i] * z3[0] + B[1, i] * z3[1] + B[2, i] * z3[2]
                for j in range(3):
                    H[m, 3 + i, o + j] = BtNs[i, j]
                for j in range(2):
                    N[m, 3 + i, 3 + j] = Nsurf[i, j] + (tilt_var if i == j else 0.0)
    return z, H, N


@njit(cache=True, internal=True)
def stacked(z1, H1, N1, z2, H2, N2):
    """Two independent measurements' (z, H, N) as one, rows of the first then the second."""
    M, k1, k2, n = z1.shape[0], z1.shape[1], z2.shape[1], H1.shape[2]
    z, H, N = np.zeros((M, k1 + k2)), np.empty((M, k1 + k2, n)), np.zeros((M, k1 + k2, k1 + k2))
    z[:, :k1], z[:, k1:] = z1, z2
    H[:, :k1], H[:, k1:] = H1, H2
    N[:, :k1, :k1], N[:, k1:, k1:] = N1, N2
    return z, H, N


@njit(cache=True, internal=True)
def reset_rotation(R, Rf, P, k, R_base_sole, cov_rot, tilt_var):
    """The flat foot's rotation (column k) taken from the base at a new support: Rf = R^ bR_f, xi_f = xi_R plus the
    kinematics noise (R^ cov_rot R^T + tilt_var I): its rows and columns copy the base rotation's."""
    s = 9 + 3 * k
    for m in range(R.shape[0]):
        Rm = R[m]
        Rf[m, 0] = small_matmul(Rm, R_base_sole)
        P[m, s:s + 3, :] = P[m, 0:3, :]
        P[m, :, s:s + 3] = P[m, :, 0:3]
        P[m, s:s + 3, s:s + 3] = P[m, 0:3, 0:3] + _sandwich(Rm, cov_rot)
        for i in range(3):
            P[m, s + i, s + i] += tilt_var


@njit(cache=True, internal=True)
def jump(R, d, P, h_base, cov_h_base):
    """The support switch d+ = d + R^ h_d on column 0; the right-invariant error is unchanged, the encoder
    noise of h_d adds R^ cov_h R^T to the d block."""
    for m in range(R.shape[0]):
        Rm = R[m]
        d[m, 0] += small_matvec(Rm, h_base)
        P[m, 9:12, 9:12] += _sandwich(Rm, cov_h_base)


@njit(cache=True, internal=True)
def reinit_contact(R, p, d, P, h_base, cov_base):
    """Column 0 re-initialised from the base: d = p + R^ h, xi_d = xi_p (+ R^ cov R^T): the d rows and
    columns copy the position's."""
    reinit_column(R, p, d, P, np.int64(0), h_base, cov_base)


@njit(cache=True, internal=True)
def reinit_column(R, p, d, P, k, h_base, cov_base):
    """Column k re-initialised from the base (reinit_contact's rule for any column)."""
    s = 9 + 3 * k
    for m in range(R.shape[0]):
        Rm = R[m]
        d[m, k] = p[m] + small_matvec(Rm, h_base)
        P[m, s:s + 3, :] = P[m, 6:9, :]
        P[m, :, s:s + 3] = P[m, :, 6:9]
        P[m, s:s + 3, s:s + 3] = P[m, 6:9, 6:9] + _sandwich(Rm, cov_base)


@njit(cache=True, internal=True)
def position_nis(R, p, d, P, k, h_base, cov_base):
    """The trials' mean NIS of column k's leg-kinematics position measurement before it is applied: the
    innovation R^ h + p^ - d^_k with S = P_pp + P_dd - P_pd - P_dp + R^ cov R^T (contact_models' rows)."""
    s = 9 + 3 * k
    total = 0.0
    for m in range(R.shape[0]):
        z = small_matvec(R[m], h_base) + p[m] - d[m, k]
        S = P[m, 6:9, 6:9] + P[m, s:s + 3, s:s + 3] - P[m, 6:9, s:s + 3] - P[m, s:s + 3, 6:9] + _sandwich(R[m], cov_base)
        total += z @ np.linalg.solve(S, z)
    return total / R.shape[0]


@njit(cache=True)
def add_contact(R, p, d, P, h_base, cov_base):
    """A new last column d = p + R^ h (touchdown): returns (d, P) grown by one column, its error xi_p plus
    the kinematics noise R^ h~ (P+ = T P T^T + blockdiag(0, R^ cov R^T), biases kept last)."""
    M, K, n = R.shape[0], d.shape[1], P.shape[1]
    ng = 9 + 3 * K
    d_new = np.empty((M, K + 1, 3))
    P_new = np.zeros((M, n + 3, n + 3))
    idx = np.empty(n + 3, np.int64)             # source row of each new row
    for i in range(ng):
        idx[i] = i
    for i in range(3):
        idx[ng + i] = 6 + i
    for i in range(ng, n):
        idx[i + 3] = i
    for m in range(M):
        d_new[m, :K] = d[m]
        d_new[m, K] = p[m] + small_matvec(R[m], h_base)
        for i in range(n + 3):
            for j in range(n + 3):
                P_new[m, i, j] = P[m, idx[i], idx[j]]
        P_new[m, ng:ng + 3, ng:ng + 3] += _sandwich(R[m], cov_base)
    return d_new, P_new


@njit(cache=True)
def remove_contact(d, P, k):
    """Column k deleted (lift-off): its rows and columns marginalised out; returns (d, P)."""
    M, K, n = d.shape[0], d.shape[1], P.shape[1]
    keep = np.empty(n - 3, np.int64)
    j = 0
    for i in range(n):
        if i < 9 + 3 * k or i >= 12 + 3 * k:
            keep[j] = i
            j += 1
    d_new = np.empty((M, K - 1, 3))
    P_new = np.empty((M, n - 3, n - 3))
    for m in range(M):
        c = 0
        for kk in range(K):
            if kk != k:
                d_new[m, c] = d[m, kk]
                c += 1
        for a in range(n - 3):
            for b in range(n - 3):
                P_new[m, a, b] = P[m, keep[a], keep[b]]
    return d_new, P_new


@njit(cache=True, internal=True)
def so3_log(R):
    """Log(R) (3,) of one rotation, through its quaternion (Shepperd's choice of the largest component:
    accurate near 0 and near pi)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    q = np.empty(4)
    if tr > max(R[0, 0], R[1, 1], R[2, 2]):
        s = 2.0 * math.sqrt(1.0 + tr)
        q[0], q[1], q[2], q[3] = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q[0], q[1], q[2], q[3] = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q[0], q[1], q[2], q[3] = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q[0], q[1], q[2], q[3] = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    if q[0] < 0.0:
        q = -q
    n = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    ratio = 2.0 / q[0] * (1.0 - n * n / (3.0 * q[0] * q[0])) if n < 1e-6 else 2.0 * math.atan2(n, q[0]) / n
    return q[1:] * ratio


@njit(cache=True, internal=True)
def pose_models(R, p, n, R_meas, p_meas):
    """(z (M, 6), H (M, 6, n)) of a world-frame base pose measurement (R_meas, p_meas) in Hartley's
    convention z = -H xi: z = [Log(R_meas R^T), p_meas - p^], H = [[I, 0, 0, 0], [-p^^, 0, I, 0]]
    (a world-frame position is not of the right-invariant form X^-1 b, so H depends on p^)."""
    M = R.shape[0]
    z = np.empty((M, 6))
    H = np.zeros((M, 6, n))
    W = np.empty((3, 3))
    for m in range(M):
        z[m, 0:3] = so3_log(small_matmul_t(R_meas, R[m]))
        for i in range(3):
            z[m, 3 + i] = p_meas[i] - p[m, i]
            H[m, i, i] = 1.0
            H[m, 3 + i, 6 + i] = 1.0
        _hat(p[m], W)
        for i in range(3):
            for j in range(3):
                H[m, 3 + i, j] = -W[i, j]
    return z, H


@njit(cache=True, internal=True)
def pose_update(R, v, p, d, bias, P, R_meas, p_meas, cov, Rf=None):
    """pose_models, then update with the measurement's covariance cov (6, 6) of [rotation (world, left:
    R_meas = Exp(n_R) R), position]; returns update_rows's per-row terms."""
    M = R.shape[0]
    z, H = pose_models(R, p, P.shape[1], R_meas, p_meas)
    N = np.empty((M, 6, 6))
    for m in range(M):
        N[m] = cov
    return update_rows(R, v, p, d, bias, P, z, H, N, Rf)
