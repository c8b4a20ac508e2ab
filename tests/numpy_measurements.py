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
The filter's NumPy form of these models, on a FilterState: the oracle the tests hold the compiled
kernel (kernel.py, kinds/kinematics.py) to.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


from drs_smoother.inekf import kernel
from drs_smoother.inekf.kinds.kinematics import plane_basis_of
from drs_smoother.inekf.state import FilterState


@dataclass
class Update:
    """What one update did, per trial (kept for inspection, NIS and tests)."""

    nis: np.ndarray    # (M,) normalised innovation squared z^T S^-1 z
    dim: int           # size of the innovation


def update(state: FilterState, z: np.ndarray, H: np.ndarray, N: np.ndarray) -> Update:
    """Right-invariant EKF update in place; z (M, m), H (M, m, n) or (m, n), N (M, m, m)."""
    M = state.n_trials
    z = np.ascontiguousarray(z, dtype=float)
    H = np.ascontiguousarray(np.broadcast_to(H, (M,) + np.shape(H)[-2:]), dtype=float)
    N = np.ascontiguousarray(np.broadcast_to(N, (M,) + np.shape(N)[-2:]), dtype=float)
    nis = kernel.update(state.R, state.v, state.p, state.d, state.bias_array, state.P, z, H, N)
    return Update(nis, z.shape[1])


def position_model(state: FilterState, k: int, p_base_sole: np.ndarray, cov_base: np.ndarray):
    """(z, H, N) of the leg-kinematics measurement of column k; cov_base (3, 3) in the base frame."""
    z, H, N = _models(state, [k], p_base_sole[None], np.asarray(cov_base, float)[None])
    return z, H[0], N


def plane_basis(n: np.ndarray) -> np.ndarray:
    """(..., 3, 2) orthonormal bases of the planes normal to unit vectors n (..., 3)."""
    n = np.asarray(n, dtype=float)
    flat = n.reshape(-1, 3)
    return np.stack([plane_basis_of(np.ascontiguousarray(x)) for x in flat]).reshape(n.shape[:-1] + (3, 2))


def orientation_model(state: FilterState, n_base_sole: np.ndarray, cov_rot_base: np.ndarray,
                      n_world_surface: np.ndarray, surface_std_rad: float, B: np.ndarray | None = None,
                      n_linearize: np.ndarray | None = None):
    """(z, H, N) of the sole-normal / surface-normal alignment, projected to 2-D.

    n_base_sole: sole normal bR_f e3 (3,); cov_rot_base: (3, 3) covariance of the
    sole rotation in the base frame (J_r S_q J_r^T); n_world_surface: measured R_s e3
    (used in z); n_linearize: the normal H and B are built from (default: the measured
    one); B: plane_basis(n_linearize), passed in when precomputed."""
    n_lin = n_world_surface if n_linearize is None else n_linearize
    B = plane_basis(n_lin) if B is None else B
    zero = np.zeros((1, 3))
    z, H, N = _models(state, [0], zero, np.zeros((1, 3, 3)), (np.asarray(n_base_sole, float)[None],
                      np.asarray(cov_rot_base, float)[None], n_world_surface, n_lin, B, surface_std_rad ** 2, 0.0))
    return z[:, 3:], H[0, 3:], N[:, 3:, 3:]


def contact_update(state: FilterState, columns, p_base_sole: np.ndarray, cov_base: np.ndarray,
                   orientation: tuple | None = None) -> Update:
    """Update with the stacked measurements of the given contact columns: per column its leg-kinematics
    position (p_base_sole (L, 3), cov_base (L, 3, 3)) and, with `orientation` = (n_base_sole (L, 3),
    cov_rot_base (L, 3, 3), n_world_surface, n_linearize, B, surface variance, extra variance), its
    sole/surface-normal rows."""
    use, args = _orientation_args(orientation, len(columns))
    w2, _ = kernel.contact_update(state.R, state.v, state.p, state.d, state.bias_array, state.P,
                                  np.asarray(columns, np.int64), np.ascontiguousarray(p_base_sole, dtype=float),
                                  np.ascontiguousarray(cov_base, dtype=float), use, *args)
    return Update(w2.sum(axis=1), w2.shape[1])


def _orientation_args(orientation, L: int):
    if orientation is None:
        zero3 = np.zeros((L, 3))
        return False, (zero3, np.zeros((L, 3, 3)), np.zeros(3), np.array([0.0, 0.0, 1.0]), np.zeros((3, 2)),
                       0.0, 0.0)
    n_b, cov_r, n_s, n_lin, B, s2, extra = orientation
    return True, (np.ascontiguousarray(n_b, dtype=float), np.ascontiguousarray(cov_r, dtype=float),
                  np.asarray(n_s, float), np.asarray(n_lin, float), np.ascontiguousarray(B, dtype=float),
                  float(s2), float(extra))


def _models(state: FilterState, columns, p_base_sole, cov_base, orientation=None):
    use, args = _orientation_args(orientation, len(columns))
    return kernel.contact_models(state.R, state.v, state.p, state.d, state.dim, np.asarray(columns, np.int64),
                                 np.ascontiguousarray(p_base_sole, dtype=float),
                                 np.ascontiguousarray(cov_base, dtype=float), use, *args)
