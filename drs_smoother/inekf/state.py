"""The filter's state on SE_{2+K}(3) x R^6 (optional biases), batched over trials.

Tangent layout (Hartley's order): [xi_R 0:3, xi_v 3:6, xi_p 6:9, xi_d_k 9+3k:12+3k,
then bg, ba when biases are estimated]. The error is right-invariant,
X^ = Exp(xi) X, and for biases e_b = b^ - b (estimate minus truth).

With the flat foot (FilterConfig.flat_feet) the state also holds the support sole's world rotation Rf, right-
invariant, Rf^ = Exp(xi_f) Rf: its error is the last contact column's (xi_f at 9 + 3 (K - 1)), whose d stays at
the origin. dRf/dt = w_s^ Rf (the foot turns with the surface; w_s its world angular velocity, known) is group
affine, xi_f' = w_s^ xi_f: the linearised dynamics of a contact column at the origin with no velocity and
v~d's rotation w_s (kernel's propagation, unchanged), plus its own random walk (the foot turning on the surface).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


from ..lie import hat
from . import kernel
from ..numba_cache import njit

SL_R, SL_V, SL_P = slice(0, 3), slice(3, 6), slice(6, 9)


def sl_d(k: int) -> slice:
    """Tangent slice of contact column k."""
    return slice(9 + 3 * k, 12 + 3 * k)


@dataclass
class FilterState:
    """Batched state: M trials, K contact columns; arrays are modified in place by the filter."""

    R: np.ndarray          # (M, 3, 3) R_world_base
    v: np.ndarray          # (M, 3) v_world (m/s)
    p: np.ndarray          # (M, 3) p_world (m)
    d: np.ndarray          # (M, K, 3) contact points in world (m)
    bias: np.ndarray | None  # (M, 6) [bg (rad/s), ba (m/s^2)] or None
    P: np.ndarray          # (M, n, n) covariance of [xi, e_b]
    Rf: np.ndarray | None = None    # (M, nf, 3, 3) the flat foot's R_world_sole (nf = 1), the last nf columns of d

    def __post_init__(self):
        if self.Rf is None:
            self.Rf = np.empty((self.R.shape[0], 0, 3, 3))
        # the kernels update these arrays in place: C-contiguous float64
        for name in ("R", "v", "p", "d", "bias", "P", "Rf"):
            a = getattr(self, name)
            if a is not None:
                setattr(self, name, np.ascontiguousarray(a, dtype=float))

    @property
    def n_trials(self) -> int:
        return self.R.shape[0]

    @property
    def n_contacts(self) -> int:
        """The contact points (the columns of d less the flat foot's)."""
        return self.d.shape[1] - self.Rf.shape[1]

    @property
    def n_rotations(self) -> int:
        return self.Rf.shape[1]

    @property
    def dim(self) -> int:
        return self.P.shape[-1]

    @property
    def sl_bias(self) -> slice:
        n = 9 + 3 * self.d.shape[1]
        return slice(n, n + 6)

    def copy(self) -> "FilterState":
        return FilterState(self.R.copy(), self.v.copy(), self.p.copy(), self.d.copy(),
                           None if self.bias is None else self.bias.copy(), self.P.copy(), self.Rf.copy())

    @property
    def bias_array(self) -> np.ndarray:
        """The biases as the kernels take them: (M, 6), or (M, 0) when they are not estimated."""
        return self.bias if self.bias is not None else np.empty((self.n_trials, 0))

    def retract(self, delta: np.ndarray) -> None:
        """X^ <- Exp(delta_group) X^, b^ <- b^ + delta_bias (the right-invariant correction), in place."""
        delta = np.ascontiguousarray(delta, dtype=float)
        for m in range(self.n_trials):
            kernel.retract(self.R, self.v, self.p, self.d, self.bias_array, m, delta[m], self.Rf)

    def world_error_jacobian(self) -> np.ndarray:
        """(M, n, n) T with [dtheta, dv, dp, dd, db] = T [xi, e_b] to first order (estimate minus truth)."""
        return world_error_jacobian(self.v, self.p, self.d, self.dim)


def world_error_jacobian(v: np.ndarray, p: np.ndarray, d: np.ndarray, dim: int) -> np.ndarray:
    """(..., n, n) T mapping [xi, e_b] to world-frame errors [dtheta, dv, dp, dd_k, db]:
    dv = xi_v - v^ x xi_R, dp = xi_p - p^ x xi_R, dd = xi_d - d^ x xi_R (batched over leading axes)."""
    T = np.broadcast_to(np.eye(dim), v.shape[:-1] + (dim, dim)).copy()
    cols = np.concatenate([v[..., None, :], p[..., None, :], d], axis=-2)
    H = -hat(cols)
    for c in range(cols.shape[-2]):
        T[..., 3 + 3 * c:6 + 3 * c, SL_R] = H[..., c, :, :]
    return T


def with_flat_foot(state: FilterState) -> FilterState:
    """The state with the flat foot's rotation as its last column (before the biases): Rf = R, xi_f = xi_R (a
    placeholder: the first support takes it from the kinematics, kernel.reset_rotation)."""
    K, n = state.d.shape[1], state.dim
    ng = 9 + 3 * K
    idx = np.r_[np.arange(ng), np.arange(3), np.arange(ng, n)]      # each new state's source
    d = np.concatenate([state.d, np.zeros((state.n_trials, 1, 3))], axis=1)
    P = state.P[:, idx][:, :, idx]
    return FilterState(state.R, state.v, state.p, d, state.bias, P, state.R.copy()[:, None])


def add_contact(state: FilterState, p_base_sole: np.ndarray, cov_base: np.ndarray) -> None:
    """Append a contact column d = p + R h (touchdown), in place, for every trial.

    Its right-invariant error is xi_p plus the kinematics noise R h~ (Hartley et al.):
    P+ = T P T^T + blockdiag(0, R cov_base R^T), T copying the xi_p rows into the new
    column; the biases stay last."""
    state.d, state.P = kernel.add_contact(state.R, state.p, state.d, state.P, np.asarray(p_base_sole, float),
                                          np.ascontiguousarray(cov_base, dtype=float))


def remove_contact(state: FilterState, k: int) -> None:
    """Delete contact column k (lift-off): marginalise it out of the covariance, in place."""
    state.d, state.P = kernel.remove_contact(state.d, state.P, k)


@njit(cache=True)
def reported_covariance(P, K, n_std):
    """(M, n_std, n_std) covariance of [R, v, p, d of column 0 (zero without columns), biases]."""
    M, n = P.shape[0], P.shape[1]
    idx = np.empty(n_std, np.int64)
    pos = np.empty(n_std, np.int64)
    c = 0
    for i in range(9):
        idx[c], pos[c] = i, i
        c += 1
    if K > 0:
        for i in range(3):
            idx[c], pos[c] = 9 + i, 9 + i
            c += 1
    for i in range(9 + 3 * K, n):
        idx[c], pos[c] = i, 12 + (i - 9 - 3 * K)
        c += 1
    out = np.zeros((M, n_std, n_std))
    for m in range(M):
        for a in range(c):
            for b in range(c):
                out[m, pos[a], pos[b]] = P[m, idx[a], idx[b]]
    return out


@njit(cache=True)
def world_std(P_reported, v, p, d, out):
    """out (M, n_std) = std of the world-frame errors [dtheta, dv, dp, dd (, bg, ba)] of the reported
    covariance (M, n_std, n_std): the diagonal of T P T^T (world_error_jacobian: dc = xi_c - c^ x xi_R for
    c = v, p, d); the d entries NaN where d is NaN (no reported contact)."""
    M, n = P_reported.shape[0], P_reported.shape[1]
    for m in range(M):
        P = P_reported[m]
        for i in range(3):
            out[m, i] = np.sqrt(max(P[i, i], 0.0))
        for c in range(3):
            col = v[m] if c == 0 else (p[m] if c == 1 else d[m])
            missing = c == 2 and np.isnan(col[0])
            s = 3 + 3 * c
            for i in range(3):
                if missing:
                    out[m, s + i] = np.nan
                    continue
                # row i of T: e_(s+i) - (col^)_i in the R columns; (col^)_i . xi_R = (col x xi_R)_i
                h = np.zeros(3)
                h[(i + 1) % 3] = -col[(i + 2) % 3]
                h[(i + 2) % 3] = col[(i + 1) % 3]
                var = P[s + i, s + i]
                for a in range(3):
                    var -= 2.0 * h[a] * P[a, s + i]
                    for b in range(3):
                        var += h[a] * h[b] * P[a, b]
                out[m, s + i] = np.sqrt(max(var, 0.0))
        for i in range(12, n):
            out[m, i] = np.sqrt(max(P[i, i], 0.0))
