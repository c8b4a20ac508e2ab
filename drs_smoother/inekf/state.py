"""The filter's state on SE_{2+K}(3) x R^6 (optional biases), batched over trials.

Tangent layout (Hartley's order): [xi_R 0:3, xi_v 3:6, xi_p 6:9, xi_d_k 9+3k:12+3k,
then bg, ba when biases are estimated]. The error is right-invariant,
X^ = Exp(xi) X, and for biases e_b = b^ - b (estimate minus truth).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..lie import I3, _coefficients, hat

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

    @property
    def n_trials(self) -> int:
        return self.R.shape[0]

    @property
    def n_contacts(self) -> int:
        return self.d.shape[1]

    @property
    def dim(self) -> int:
        return self.P.shape[-1]

    @property
    def sl_bias(self) -> slice:
        n = 9 + 3 * self.n_contacts
        return slice(n, n + 6)

    def copy(self) -> "FilterState":
        return FilterState(self.R.copy(), self.v.copy(), self.p.copy(), self.d.copy(),
                           None if self.bias is None else self.bias.copy(), self.P.copy())

    def adjoint(self) -> np.ndarray:
        """(M, n, n): Ad_X^ on the group part, identity on the biases."""
        M, K = self.n_trials, self.n_contacts
        Ad = np.zeros((M, self.dim, self.dim))
        R = self.R
        cols = np.concatenate([self.v[:, None], self.p[:, None], self.d], axis=1)   # (M, 2+K, 3)
        tR = hat(cols) @ R[:, None]
        Ad[:, SL_R, SL_R] = R
        for c in range(2 + K):
            s = slice(3 + 3 * c, 6 + 3 * c)
            Ad[:, s, s] = R
            Ad[:, s, SL_R] = tR[:, c]
        if self.bias is not None:
            Ad[:, self.sl_bias, self.sl_bias] = np.eye(6)
        return Ad

    def retract(self, delta: np.ndarray) -> None:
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
