"""The DRS process model: mean propagation and right-invariant error dynamics.

Continuous model (docs/model.md): dR/dt = R (w~ - bg - n_g)^,
dv/dt = R (a~ - ba - n_a) + g, dp/dt = v, dd/dt = v~d + R n_d.

Mean: inputs held constant over dt (zero-order hold), integrated exactly:
    R+ = R G0,  v+ = v + R G1 a dt + g dt,  p+ = p + v dt + R G2 a dt^2 + g dt^2 / 2,  d+ = d + v~d dt
with phi = w dt, G0 = Exp(phi), G1 = J_l(phi), G2 = sum_n phi^n / (n+2)!.

Error: xi' = A xi - Ad_X^ n, A = [[0,0,0,0],[g^,0,0,0],[0,I,0,0],[(v~d)^,0,0,0]]
(one (v~d)^ row per contact column), with bias columns -Ad_X^[:, gyro/accel]
when biases are estimated. Where v~d is the surface twist at the estimated contact point,
v~d = v_s + w_s x (d - p_s) + R_s u_belt depends on d: that row becomes
[(v~d)^ - w_s^ d^, 0, 0, w_s^] (docs/model.md). Phi = expm(A dt) by its series (to A^2
without biases, where it terminates unless a contact point moves with a rotating surface,
the remainder O((|w_s| dt)^3); to A^3, error O(dt^4), with biases);
Qd = Phi Ad Qc Ad^T Phi^T dt. Without biases every noise block is isotropic and
Ad Qc Ad^T = s_g^2 C C^T + blockdiag(0, s_a^2 I, 0, s_d^2 I...), C = [I; v^; p^; d^], so
Phi P Phi^T + Qd = Phi (P + Q dt) Phi^T is used (fewer operations, the same result).

The arithmetic is compiled (kernel.py); these are the entry points on a FilterState.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drs_smoother.inekf import kernel
from drs_smoother.inekf.state import FilterState


def _vd(state: FilterState, v_d_world) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(v_d_world, float), state.d.shape))


def propagate_mean(state: FilterState, gyro_base: np.ndarray, accel_base: np.ndarray,
                   v_d_world: np.ndarray, dt: float, g: np.ndarray) -> None:
    """Exact ZOH integration of the mean over dt, in place; inputs (3,) or per trial (M, 3), v_d_world (M, K, 3)."""
    M = state.n_trials
    w = np.ascontiguousarray(np.broadcast_to(np.asarray(gyro_base, float), (M, 3)))
    a = np.ascontiguousarray(np.broadcast_to(np.asarray(accel_base, float), (M, 3)))
    kernel.propagate_mean(state.R, state.v, state.p, state.d, state.bias_array, w, a, _vd(state, v_d_world), dt,
                          np.asarray(g, float))


def error_dynamics(state: FilterState, v_d_world: np.ndarray, g: np.ndarray,
                   w_surface: np.ndarray | None = None) -> np.ndarray:
    """A (M, n, n) of the right-invariant error (evaluated at the current estimate). w_surface: the
    surface's world angular velocity where v~d is its twist at the estimated contact point
    (v~d = v_s + w_s x (d - p_s) depends on d; (3,) or (M, K, 3); None: v~d is measured)."""
    vd, g = _vd(state, v_d_world), np.asarray(g, float)
    wl = _vd(state, np.zeros(3) if w_surface is None else w_surface)
    return np.stack([kernel.error_dynamics(state.R, state.v, state.p, state.d, m, state.dim, state.bias is not None,
                                           vd, wl, g) for m in range(state.n_trials)])


def transition(A: np.ndarray, dt: float, with_bias: bool) -> np.ndarray:
    """Phi = expm(A dt) by the series (exact without biases: A^3 = 0), for A (..., n, n)."""
    A = np.asarray(A, float)
    flat = A.reshape((-1,) + A.shape[-2:])
    return np.stack([kernel.transition(np.ascontiguousarray(a), dt, with_bias) for a in flat]).reshape(A.shape)


def propagate(state: FilterState, gyro_base, accel_base, v_d_world: np.ndarray, dt: float,
              g: np.ndarray, Qc: np.ndarray, v_d_linearize: np.ndarray | None = None,
              w_surface: np.ndarray | None = None) -> None:
    """One prediction step with a diagonal Qc (n, n): covariance (at the pre-step estimate) then mean,
    in place. v_d_linearize: the v~d used in A (default: v_d_world); w_surface: as for error_dynamics."""
    vd = _vd(state, v_d_world)
    vl = vd if v_d_linearize is None else _vd(state, v_d_linearize)
    wl = _vd(state, np.zeros(3) if w_surface is None else w_surface)
    kernel.propagate_general(state.R, state.v, state.p, state.d, state.bias_array, state.P,
                             np.asarray(gyro_base, float), np.asarray(accel_base, float), vd, vl, wl, dt,
                             np.asarray(g, float), np.ascontiguousarray(np.diag(Qc)))


def propagate_isotropic(state: FilterState, gyro_base, accel_base, v_d_world: np.ndarray, dt: float,
                        g: np.ndarray, noise: "IsotropicNoise", v_d_linearize: np.ndarray | None = None,
                        w_surface: np.ndarray | None = None) -> None:
    """propagate() without biases for isotropic sensor noise (the module docstring's form), in place."""
    vd = _vd(state, v_d_world)
    vl = vd if v_d_linearize is None else _vd(state, v_d_linearize)
    wl = _vd(state, np.zeros(3) if w_surface is None else w_surface)
    kernel.propagate_isotropic(state.R, state.v, state.p, state.d, state.P, np.asarray(gyro_base, float),
                               np.asarray(accel_base, float), vd, vl, wl, dt, np.asarray(g, float),
                               noise.gyro, noise.accel, noise.contact_velocity)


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


def process_noise(n_contacts: int, gyro: float, accel: float, contact_velocity: float,
                  gyro_bias: float | None = None, accel_bias: float | None = None) -> np.ndarray:
    """Qc: continuous noise densities squared, in the body frame (mapped to the error by Ad_X^)."""
    diag = [gyro**2] * 3 + [accel**2] * 3 + [0.0] * 3 + [contact_velocity**2] * (3 * n_contacts)
    if gyro_bias is not None:
        diag += [gyro_bias**2] * 3 + [accel_bias**2] * 3
    return np.diag(diag)
