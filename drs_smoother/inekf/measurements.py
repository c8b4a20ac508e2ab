"""Right-invariant measurements and the update (Hartley's sign convention).

Innovation z = X^ Y - b (top rows), H defined by z = -H xi to first order,
K = P H^T S^-1, X^+ = Exp(K z) X^, P+ = (I - K H) P (I - K H)^T + K N K^T.

Position (leg kinematics), contact column k with h_p(q) the sole position in
the base frame:   z = R^ h_p + p^ - d^_k,  H = [0, 0, -I, I_k],
                  N = R^ (J_p S_q J_p^T + S_c) R^T.
Orientation (the seed's): n_b = bR_f(q) e3 (sole normal, base frame),
n_s = R_s e3 (surface normal, world):
                  z = R^ n_b - n_s,  H = [n_s^, 0, 0, 0],
                  N = R^ n_b^ J_r S_q J_r^T n_b^T R^T + s_s^2 n_s^ n_s^T.
H and N have rank 2 (rotation about n_s is not seen), so the update uses
z, H, N projected on an orthonormal basis B of the plane normal to n_s.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..lie import cross, hat
from .state import SL_P, SL_R, FilterState, sl_d


@dataclass
class Update:
    """What one update did, per trial (kept for inspection, NIS and tests)."""

    z: np.ndarray      # (M, m) innovation
    S: np.ndarray      # (M, m, m)

    @property
    def nis(self) -> np.ndarray:
        """(M,) normalised innovation squared z^T S^-1 z."""
        return np.sum(self.z * np.linalg.solve(self.S, self.z[..., None])[..., 0], axis=-1)


_EYES: dict[int, np.ndarray] = {}


def _eye(n: int) -> np.ndarray:
    if n not in _EYES:
        _EYES[n] = np.eye(n)
    return _EYES[n]


def update(state: FilterState, z: np.ndarray, H: np.ndarray, N: np.ndarray) -> Update:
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
    state.retract(delta)
    return Update(z, S)


def position_model(state: FilterState, k: int, p_base_sole: np.ndarray, cov_base: np.ndarray):
    """(z, H, N) of the leg-kinematics measurement of column k; cov_base (3, 3) in the base frame."""
    R = state.R
    z = R @ p_base_sole + state.p - state.d[:, k]
    H = np.zeros((3, state.dim))
    H[:, SL_P] = -_eye(3)
    H[:, sl_d(k)] = _eye(3)
    N = R @ cov_base @ np.swapaxes(R, -1, -2)
    return z, H, N


def plane_basis(n: np.ndarray) -> np.ndarray:
    """(..., 3, 2) orthonormal bases of the planes normal to unit vectors n (..., 3)."""
    n = np.asarray(n, dtype=float)
    helper = np.where(np.abs(n[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    b1 = cross(n, helper)
    b1 /= np.linalg.norm(b1, axis=-1, keepdims=True)
    return np.stack([b1, cross(n, b1)], axis=-1)


def orientation_model(state: FilterState, n_base_sole: np.ndarray, cov_rot_base: np.ndarray,
                      n_world_surface: np.ndarray, surface_std_rad: float, B: np.ndarray | None = None,
                      n_linearize: np.ndarray | None = None):
    """(z, H, N) of the sole-normal / surface-normal alignment, projected to 2-D.

    n_base_sole: sole normal bR_f e3 (3,); cov_rot_base: (3, 3) covariance of the
    sole rotation in the base frame (J_r S_q J_r^T); n_world_surface: measured R_s e3
    (used in z); n_linearize: the normal H and B are built from (default: the measured
    one); B: plane_basis(n_linearize), passed in when precomputed."""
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
