"""The DRS process model: mean propagation and right-invariant error dynamics.

Continuous model (estimation-model.md): dR/dt = R (w~ - bg - n_g)^,
dv/dt = R (a~ - ba - n_a) + g, dp/dt = v, dd/dt = v~d + R n_d.

Mean: inputs held constant over dt (zero-order hold), integrated exactly:
    R+ = R G0,  v+ = v + R G1 a dt + g dt,  p+ = p + v dt + R G2 a dt^2 + g dt^2 / 2,  d+ = d + v~d dt
with phi = w dt, G0 = Exp(phi), G1 = J_l(phi), G2 = sum_n phi^n / (n+2)!.

Error: xi' = A xi - Ad_X^ n, A = [[0,0,0,0],[g^,0,0,0],[0,I,0,0],[(v~d)^,0,0,0]]
(one (v~d)^ row per contact column), with bias columns -Ad_X^[:, gyro/accel]
when biases are estimated. Phi = expm(A dt) by its series (it terminates at
A^2 without biases; to A^3, error O(dt^4), with them);
Qd = Phi Ad Qc Ad^T Phi^T dt.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..lie import I3, _coefficients, coefficients1, hat, hat1
from .state import SL_P, SL_R, SL_V, FilterState, sl_d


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
        Ad = state.adjoint()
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
    """One prediction step: covariance (at the pre-step estimate) then mean, in place.

    v_d_linearize: the v~d used in A (default: v_d_world)."""
    if dt <= 0:
        return
    A = error_dynamics(state, v_d_world if v_d_linearize is None else v_d_linearize, g)
    Phi = transition(A, dt, state.bias is not None)
    Ad = state.adjoint()
    G = Phi @ Ad
    Qd = G @ Qc @ np.swapaxes(G, -1, -2) * dt
    state.P = Phi @ state.P @ np.swapaxes(Phi, -1, -2) + Qd
    propagate_mean(state, gyro_base, accel_base, v_d_world, dt, g)


@dataclass(frozen=True)
class IsotropicNoise:
    """Continuous noise densities (per sqrt(Hz)) of isotropic sensors: Qc = diag(s^2 I) per block."""

    gyro: float
    accel: float
    contact_velocity: float
    gyro_bias: float | None = None
    accel_bias: float | None = None

    def qc(self, n_contacts: int) -> np.ndarray:
        return process_noise(n_contacts, self.gyro, self.accel, self.contact_velocity, self.gyro_bias, self.accel_bias)


def imu_increment(gyro_base: np.ndarray, accel_base: np.ndarray, dt: float):
    """(G0, G1 a dt, G2 a dt^2) of one step with held inputs (no bias estimation): the state-independent
    part of propagate(), in plain floats where it counts (the streaming filter's hot path)."""
    phi = gyro_base * dt
    ca, cb, cc, cq2 = coefficients1(math.sqrt(float(phi @ phi)))
    W = hat1(phi)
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


_DIAG_V = np.arange(3, 6)


def process_noise(n_contacts: int, gyro: float, accel: float, contact_velocity: float,
                  gyro_bias: float | None = None, accel_bias: float | None = None) -> np.ndarray:
    """Qc: continuous noise densities squared, in the body frame (mapped to the error by Ad_X^)."""
    diag = [gyro**2] * 3 + [accel**2] * 3 + [0.0] * 3 + [contact_velocity**2] * (3 * n_contacts)
    if gyro_bias is not None:
        diag += [gyro_bias**2] * 3 + [accel_bias**2] * 3
    return np.diag(diag)
