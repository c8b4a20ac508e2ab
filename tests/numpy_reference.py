"""The filter's NumPy implementation before the compiled core (inekf/kernel.py), kept as the tests'
oracle: the package's kernels must equal it (tests/test_kernel.py). Not used by the package."""
from __future__ import annotations

import math

import numpy as np

from numpy_process import IsotropicNoise
from drs_smoother.inekf.state import SL_P, SL_R, SL_V, FilterState, sl_d
from numpy_measurements import plane_basis
from drs_smoother.lie import I3, SERIES, SMALL_ANGLE, hat


def _coefficients(t):
    """lie's batched coefficients (a, b, c, q2, q3), series below SMALL_ANGLE."""
    t = np.asarray(t, dtype=float)
    powers = (t * t)[..., None] ** np.arange(5)
    ser = tuple((powers @ SERIES.T)[..., k] for k in range(5))
    ts = np.where(t < SMALL_ANGLE, SMALL_ANGLE, t)
    sn, cs = np.sin(ts), np.cos(ts)
    t2 = ts * ts
    ex = (sn / ts, (1 - cs) / t2, (ts - sn) / (t2 * ts), (t2 + 2 * cs - 2) / (2 * t2 * t2),
          (2 * ts - 3 * sn + ts * cs) / (2 * t2 * t2 * ts))
    return tuple(np.where(t < SMALL_ANGLE, s_, e_) for s_, e_ in zip(ser, ex))


def _eye(n):
    return np.eye(n)


def adjoint(state: FilterState) -> np.ndarray:
    """(M, n, n): Ad_X^ on the group part, identity on the biases."""
    M, K = state.n_trials, state.n_contacts
    Ad = np.zeros((M, state.dim, state.dim))
    R = state.R
    cols = np.concatenate([state.v[:, None], state.p[:, None], state.d], axis=1)   # (M, 2+K, 3)
    tR = hat(cols) @ R[:, None]
    Ad[:, SL_R, SL_R] = R
    for c in range(2 + K):
        s = slice(3 + 3 * c, 6 + 3 * c)
        Ad[:, s, s] = R
        Ad[:, s, SL_R] = tR[:, c]
    if state.bias is not None:
        Ad[:, state.sl_bias, state.sl_bias] = np.eye(6)
    return Ad


def propagate_mean(state: FilterState, gyro_base: np.ndarray, accel_base: np.ndarray,
                   v_d_world: np.ndarray, dt: float, g: np.ndarray) -> None:
    """Exact ZOH integration of the mean over dt, in place; v_d_world is (M, K, 3)."""
    w, a = gyro_base, accel_base
    if state.bias is not None:
        w, a = w - state.bias[:, :3], a - state.bias[:, 3:]
    phi = np.atleast_2d(w) * dt                      # (M or 1, 3)
    a = np.atleast_2d(a)[..., None]                  # (M or 1, 3, 1)
    ca, cb, cc, cq2, _ = (x[:, None, None] for x in _coefficients(np.sqrt(np.sum(phi * phi, axis=-1))))
    W = hat(phi)
    W2 = W @ W
    G0 = I3 + ca * W + cb * W2          # Exp(phi)
    G1 = I3 + cb * W + cc * W2          # J_l(phi)
    G2 = 0.5 * I3 + cc * W + cq2 * W2   # sum phi^n / (n+2)!
    R = state.R
    Ra1 = (R @ (G1 @ a))[..., 0]
    Ra2 = (R @ (G2 @ a))[..., 0]
    state.p = state.p + state.v * dt + Ra2 * dt * dt + 0.5 * g * dt * dt
    state.v = state.v + Ra1 * dt + g * dt
    state.R = R @ G0
    state.d = state.d + v_d_world * dt


def error_dynamics(state: FilterState, v_d_world: np.ndarray, g: np.ndarray) -> np.ndarray:
    """A (M, n, n) of the right-invariant error (evaluated at the current estimate)."""
    M, n, K = state.n_trials, state.dim, state.n_contacts
    A = np.zeros((M, n, n))
    A[:, SL_V, SL_R] = hat(g)
    A[:, SL_P, SL_V] = np.eye(3)
    for k in range(K):
        A[:, sl_d(k), SL_R] = hat(v_d_world[:, k])
    if state.bias is not None:
        Ad = adjoint(state)
        sb = state.sl_bias
        A[:, : 9 + 3 * K, sb.start:sb.start + 3] = -Ad[:, : 9 + 3 * K, SL_R]
        A[:, : 9 + 3 * K, sb.start + 3:sb.stop] = -Ad[:, : 9 + 3 * K, SL_V]
    return A


def transition(A: np.ndarray, dt: float, with_bias: bool) -> np.ndarray:
    """Phi = expm(A dt) by the series (exact without biases: A^3 = 0)."""
    Adt = A * dt
    A2 = Adt @ Adt
    Phi = np.eye(A.shape[-1]) + Adt + 0.5 * A2
    if with_bias:
        Phi = Phi + A2 @ Adt / 6.0
    return Phi


def propagate(state: FilterState, gyro_base, accel_base, v_d_world: np.ndarray, dt: float,
              g: np.ndarray, Qc: np.ndarray, v_d_linearize: np.ndarray | None = None) -> None:
    """One prediction step: covariance (at the pre-step estimate) then mean, in place."""
    if dt <= 0:
        return
    A = error_dynamics(state, v_d_world if v_d_linearize is None else v_d_linearize, g)
    Phi = transition(A, dt, state.bias is not None)
    Ad = adjoint(state)
    G = Phi @ Ad
    Qd = G @ Qc @ np.swapaxes(G, -1, -2) * dt
    state.P = Phi @ state.P @ np.swapaxes(Phi, -1, -2) + Qd
    propagate_mean(state, gyro_base, accel_base, v_d_world, dt, g)


def imu_increment(gyro_base: np.ndarray, accel_base: np.ndarray, dt: float):
    """(G0, G1 a dt, G2 a dt^2) of one step with held inputs (no bias estimation): the state-independent
    part of propagate(), in plain floats where it counts (the streaming filter's hot path)."""
    phi = gyro_base * dt
    ca, cb, cc, cq2 = (float(c) for c in _coefficients(math.sqrt(float(phi @ phi)))[:4])
    W = hat(phi)
    W2 = W @ W
    G0 = I3 + ca * W + cb * W2
    U1 = (I3 + cb * W + cc * W2) @ accel_base * dt
    U2 = (0.5 * I3 + cc * W + cq2 * W2) @ accel_base * (dt * dt)
    return G0, U1, U2


def _phi_terms(n: int, g: np.ndarray):
    """Phi = P0 + dt P1 + dt^2 P2 (+ the v~d rows): the dt-independent parts, cached per (n, g)."""
    key = (n, tuple(np.round(g, 12)))
    if key not in _PHI_CACHE:
        P1 = np.zeros((n, n))
        P2 = np.zeros((n, n))
        gx = hat(g)
        P1[SL_V, SL_R] = gx
        P1[SL_P, SL_V] = I3
        P2[SL_P, SL_R] = 0.5 * gx
        _PHI_CACHE[key] = (np.eye(n), P1, P2)
    return _PHI_CACHE[key]


_PHI_CACHE: dict = {}


def propagate_increments(state: FilterState, G0: np.ndarray, U1: np.ndarray, U2: np.ndarray,
                         v_d_world: np.ndarray, dt: float, g: np.ndarray, noise: IsotropicNoise,
                         v_d_linearize: np.ndarray | None = None) -> None:
    """propagate() for a step whose IMU increments were precomputed (no biases): same result, fewer operations.

    Uses Ad Qc Ad^T = s_g^2 C C^T + blockdiag(0, s_a^2 I, 0, s_d^2 I...), C = [I; v^; p^; d^],
    which holds because every noise block of Qc is isotropic (R s^2 I R^T = s^2 I), and
    Phi P Phi^T + Phi Q Phi^T dt = Phi (P + Q dt) Phi^T."""
    M, K, n = state.n_trials, state.n_contacts, state.dim
    cols = np.concatenate([state.v[:, None], state.p[:, None], state.d], axis=1)
    C = hat(cols).reshape(M, 3 * (2 + K), 3)
    Q = np.empty((M, n, n))
    Q[:, :3, :3] = I3
    Q[:, :3, 3:] = np.swapaxes(C, -1, -2)
    Q[:, 3:, :3] = C
    Q[:, 3:, 3:] = C @ np.swapaxes(C, -1, -2)
    Q *= noise.gyro**2
    Q[:, _DIAG_V, _DIAG_V] += noise.accel**2
    idx_d = np.arange(9, n)
    Q[:, idx_d, idx_d] += noise.contact_velocity**2
    P0, P1, P2 = _phi_terms(n, g)
    vl = v_d_world if v_d_linearize is None else v_d_linearize
    Phi = np.repeat((P0 + dt * P1 + (dt * dt) * P2)[None], M, axis=0)
    Phi[:, 9:, SL_R] = (hat(vl) * dt).reshape(M, 3 * K, 3)
    state.P = Phi @ (state.P + Q * dt) @ np.swapaxes(Phi, -1, -2)
    R = state.R
    state.p = state.p + state.v * dt + (R @ U2[:, None])[..., 0] + 0.5 * g * dt * dt
    state.v = state.v + (R @ U1[:, None])[..., 0] + g * dt
    state.R = R @ G0
    state.d = state.d + v_d_world * dt


_PHI_CACHE: dict = {}
_DIAG_V = np.arange(3, 6)


def update(state: FilterState, z: np.ndarray, H: np.ndarray, N: np.ndarray):
    """Right-invariant EKF update in place; z (M, m), H (M, m, n) or (m, n), N (M, m, m)."""
    P = state.P
    H = np.broadcast_to(H, (state.n_trials,) + H.shape[-2:])
    Ht = np.swapaxes(H, -1, -2)
    PHt = P @ Ht
    S = H @ PHt + N
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    # K = P H^T S^-1  (solve, no explicit inverse)
    K = np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, -1, -2)), -1, -2)
    delta = (K @ z[..., None])[..., 0]
    IKH = _eye(state.dim) - K @ H
    state.P = IKH @ P @ np.swapaxes(IKH, -1, -2) + K @ N @ np.swapaxes(K, -1, -2)
    retract(state, delta)
    return z, S


def position_model(state: FilterState, k: int, p_base_sole: np.ndarray, cov_base: np.ndarray):
    """(z, H, N) of the leg-kinematics measurement of column k; cov_base (3, 3) in the base frame."""
    R = state.R
    z = R @ p_base_sole + state.p - state.d[:, k]
    H = np.zeros((3, state.dim))
    H[:, SL_P] = -_eye(3)
    H[:, sl_d(k)] = _eye(3)
    N = R @ cov_base @ np.swapaxes(R, -1, -2)
    return z, H, N


def orientation_model(state: FilterState, n_base_sole: np.ndarray, cov_rot_base: np.ndarray,
                      n_world_surface: np.ndarray, surface_std_rad: float, B: np.ndarray | None = None,
                      n_linearize: np.ndarray | None = None):
    """(z, H, N) of the sole/surface-normal alignment, projected to 2-D (as measurements.orientation_model)."""
    R = state.R
    n_lin = n_world_surface if n_linearize is None else n_linearize
    B = plane_basis(n_lin) if B is None else B
    z3 = R @ n_base_sole - n_world_surface
    Ns = hat(n_lin)
    H = np.zeros((2, state.dim))
    H[:, SL_R] = B.T @ Ns
    nb = hat(n_base_sole)
    BR = B.T @ R                                   # (M, 2, 3)
    N = (BR @ (nb @ cov_rot_base @ nb.T) @ np.swapaxes(BR, -1, -2)
         + surface_std_rad**2 * (B.T @ Ns @ Ns.T @ B))
    return z3 @ B, H, N


def retract(self: FilterState, delta: np.ndarray) -> None:
    """X^ <- Exp(delta_group) X^, b^ <- b^ + delta_bias (the right-invariant correction), in place."""
    phi = delta[:, SL_R]
    a, b, c, _, _ = (x[:, None, None] for x in _coefficients(np.sqrt(np.sum(phi * phi, axis=-1))))
    W = hat(phi)
    W2 = W @ W
    dR, J = I3 + a * W + b * W2, I3 + b * W + c * W2      # Exp(phi), J_l(phi)

    K = self.n_contacts
    cols = np.concatenate([self.v[:, None], self.p[:, None], self.d], axis=1)        # (M, 2+K, 3)
    rho = delta[:, 3:9 + 3 * K].reshape(-1, 2 + K, 3)
    cols = cols @ np.swapaxes(dR, -1, -2) + rho @ np.swapaxes(J, -1, -2)            # dR c + J rho
    self.R = dR @ self.R
    self.v, self.p, self.d = cols[:, 0], cols[:, 1], cols[:, 2:]
    if self.bias is not None:
        self.bias = self.bias + delta[:, self.sl_bias]


def add_contact(state: FilterState, p_base_sole: np.ndarray, cov_base: np.ndarray) -> None:
    """Append a contact column d = p + R h (touchdown), in place, for every trial.

    Its right-invariant error is xi_p plus the kinematics noise R h~ (Hartley et al.):
    P+ = T P T^T + blockdiag(0, R cov_base R^T), T copying the xi_p rows into the new
    column; the biases stay last."""
    K, n = state.n_contacts, state.dim
    n_group = 9 + 3 * K
    T = np.zeros((n + 3, n))
    T[:n_group, :n_group] = np.eye(n_group)
    T[n_group:n_group + 3, SL_P] = np.eye(3)
    T[n_group + 3:, n_group:] = np.eye(n - n_group)
    P = T @ state.P @ T.T
    P[:, n_group:n_group + 3, n_group:n_group + 3] += state.R @ cov_base @ np.swapaxes(state.R, -1, -2)
    d_new = state.p + np.einsum("mij,j->mi", state.R, p_base_sole)
    state.d = np.concatenate([state.d, d_new[:, None]], axis=1)
    state.P = P


def remove_contact(state: FilterState, k: int) -> None:
    """Delete contact column k (lift-off): marginalise it out of the covariance, in place."""
    keep = np.delete(np.arange(state.dim), np.arange(9 + 3 * k, 12 + 3 * k))
    state.P = state.P[:, keep][:, :, keep]
    state.d = np.delete(state.d, k, axis=1)


def _stack(models: list, M: int):
    """One (z, H, N) from several measurement models (block-diagonal N)."""
    if len(models) == 1:
        return models[0]
    z = np.concatenate([m[0] for m in models], axis=1)
    H = np.concatenate([np.broadcast_to(m[1], (M,) + m[1].shape[-2:]) for m in models], axis=1)
    sizes = [m[0].shape[1] for m in models]
    Nb = np.zeros((M, sum(sizes), sum(sizes)))
    o = 0
    for m, s in zip(models, sizes):
        Nb[:, o:o + s, o:o + s] = m[2]
        o += s
    return z, H, Nb


def _reinit_contact(state: FilterState, p_base_sole: np.ndarray, cov_base: np.ndarray) -> None:
    """d = p + R h with xi_d = xi_p (+ R cov R^T): cross-covariances copied from the position block."""
    state.d[:, 0] = state.p + np.einsum("mij,j->mi", state.R, p_base_sole)
    sd = sl_d(0)
    P = state.P
    P[:, sd, :] = P[:, SL_P, :]
    P[:, :, sd] = P[:, :, SL_P]
    P[:, sd, sd] = P[:, SL_P, SL_P] + state.R @ cov_base @ np.swapaxes(state.R, -1, -2)
