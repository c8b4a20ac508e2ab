"""The InEKF's estimate as a prior in its own chart: X_k, the support points D_c and the bias B against the
filter's right-invariant error, e = [Log(X X^-1), b - b^] with X = (R, v, p, d_1..d_K) in SE_K(3).

The filter's covariance P is that of xi in X^ = Exp(xi) X and of e_b = b^ - b (world-frame errors, the
estimate against the truth); this error is -[xi, e_b] for a candidate X, b, with the same covariance, so the
factor is the filter's Gaussian exactly, at any distance from the estimate. A NavState-chart prior (the
front end's covariance mapped at its estimate) is the same Gaussian only to first order, and the difference
matters where a direction is unobservable: turning the whole window about the vertical leaves every other
factor's error unchanged and moves e by the turn alone (e = [psi e_z, 0, ...] exactly), while the mapped
prior sees the turn as a straight line in its chart and charges the curvature (|p| psi^2 / 2 of position at
psi of yaw). With the command line's unknown heading (yaw std 0.6 rad) on a floor that does not tilt, that
charge let each window's yaw wander by degrees from the filter's and drag the gyro bias with it
(docs/model.md).

Jacobians: with eta = X X^-1 and e_X = Log(eta), a world-frame perturbation zeta of X (X' = Exp(zeta) X) gives
e_X' = e_X + J_l(e_X)^-1 zeta; NavState's retract is X Exp([dR, dv, dp, 0..]) to first order (the points do
not move with the base), so zeta = Ad_X [dR, dv, dp, 0..]; a point's retract d + dd is zeta_d = dd.
"""
from __future__ import annotations

import gtsam
import numpy as np

from ..lie import sek3_adjoint, sek3_inverse, sek3_left_jacobian_inverse, sek3_log, sek3_make


# the SE_K(3) body tangent [dR, dv, dp, d..]'s columns in NavState's tangent order [dR, dp, dv]
_NAV_IN_BODY = np.r_[0:3, 6:9, 3:6]


def invariant_prior_error(nav: gtsam.NavState, d_world: list, bias: gtsam.imuBias.ConstantBias | None,
                          est: tuple, jacobians: list | None = None) -> np.ndarray:
    """e (9 + 3 K (+ 6),): [xi_R, xi_v, xi_p, xi_d_1..xi_d_K (, b_g - b^_g, b_a - b^_a)] of (nav, d_world (K
    points), bias) against est = (R^, v^, p^, d^ (K, 3), b^ (6,) [bg, ba] or None); fills jacobians [dX (n x 9),
    dD_1 (n x 3), ..., (dB (n x 6))] when given."""
    R_hat, v_hat, p_hat, d_hat, b_hat = est
    K = len(d_world)
    R = nav.attitude().matrix()
    v, p = nav.velocity(), nav.position()
    columns = np.vstack([v, p] + [np.asarray(d, float) for d in d_world])
    X = sek3_make(R, columns)
    X_hat_inv = sek3_inverse(sek3_make(R_hat, np.vstack([v_hat, p_hat, d_hat[:K]])))
    e_x = sek3_log(X @ X_hat_inv)
    with_bias = bias is not None
    n = len(e_x) + (6 if with_bias else 0)
    if jacobians is not None:
        Ji = sek3_left_jacobian_inverse(e_x)                 # (9 + 3K, 9 + 3K)
        jx = np.zeros((n, 9))
        # NavState's retract is X Exp(body) with the points' body part 0 (they stay put): zeta = Ad_X body
        jx[:len(e_x)] = Ji @ sek3_adjoint(X)[:, _NAV_IN_BODY]
        jacobians[0] = jx
        for c in range(K):
            jd = np.zeros((n, 3))
            jd[:len(e_x)] = Ji[:, 9 + 3 * c:12 + 3 * c]
            jacobians[1 + c] = jd
        if with_bias:
            jb = np.zeros((n, 6))
            jb[n - 6:n - 3, 3:6] = np.eye(3)             # ConstantBias's tangent: [accelerometer, gyro]
            jb[n - 3:, 0:3] = np.eye(3)
            jacobians[1 + K] = jb
    if not with_bias:
        return e_x
    return np.concatenate([e_x, bias.gyroscope() - b_hat[:3], bias.accelerometer() - b_hat[3:]])


def invariant_prior_factor(key_x: int, d_keys: list[int], key_b: int | None, est: tuple,
                           cov: np.ndarray) -> gtsam.CustomFactor:
    """CustomFactor on (X (NavState), D_1..D_K (points), (B)) with the filter's covariance cov over the error's
    rows (invariant_prior_error); est as there."""
    R_hat, v_hat, p_hat, d_hat, b_hat = (np.array(a, float) if a is not None else None for a in est)
    est = (R_hat, v_hat, p_hat, d_hat.reshape(-1, 3), b_hat if key_b is not None else None)
    K = len(d_keys)

    def error(this, values, jacobians):
        keys = this.keys()
        bias = values.atConstantBias(keys[1 + K]) if key_b is not None else None
        return invariant_prior_error(values.atNavState(keys[0]), [values.atPoint3(k) for k in keys[1:1 + K]],
                                     bias, est, jacobians)

    C = 0.5 * (np.asarray(cov, float) + np.asarray(cov, float).T)
    keys = [key_x] + list(d_keys) + ([key_b] if key_b is not None else [])
    return gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Covariance(C), keys, error)
