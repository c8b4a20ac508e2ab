"""Support-foot switching factor: the new support point from the old one and the legs,
e = R_k^T (D_new - D_old) - h_d(q_k), h_d = new sole - old sole in the base frame.

The design note writes it in the world frame (D_new - D_old - R_k h_d); this is the same
constraint rotated into the base frame, where its noise (J_new - J_old) S_q (J_new - J_old)^T
comes straight from the kinematics. A custom factor: no built-in factor couples a
NavState's rotation with the difference of two points.

Jacobians: with w = D_new - D_old,
    d e / d X = [ (R^T w)^, 0, 0 ]     d e / d D_old = -R^T     d e / d D_new = R^T
"""
from __future__ import annotations

import gtsam
import numpy as np


def support_switch_error(nav: gtsam.NavState, d_old: np.ndarray, d_new: np.ndarray, h_d_base: np.ndarray,
                         jacobians: list | None = None) -> np.ndarray:
    """Error (3,) in the base frame; fills jacobians [dX (3x9), dD_old, dD_new] when given (the arithmetic on
    Python floats, as leg_kinematics_error)."""
    M = nav.matrix()
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = M[:3, :3].tolist()
    (a0, a1, a2), (b0, b1, b2) = d_old.tolist(), d_new.tolist()
    w0, w1, w2 = b0 - a0, b1 - a1, b2 - a2                           # D_new - D_old (world)
    e0 = r00 * w0 + r10 * w1 + r20 * w2                              # R^T w
    e1 = r01 * w0 + r11 * w1 + r21 * w2
    e2 = r02 * w0 + r12 * w1 + r22 * w2
    if jacobians is not None:
        J = np.zeros((3, 9))
        J[0, 1], J[0, 2], J[1, 0], J[1, 2], J[2, 0], J[2, 1] = -e2, e1, e2, -e0, -e1, e0   # [hat(R^T w), 0, 0]
        Rt = M[:3, :3].T
        jacobians[0] = J
        jacobians[1] = -Rt
        jacobians[2] = Rt
    h0, h1, h2 = h_d_base.tolist()
    return np.array((e0 - h0, e1 - h1, e2 - h2))


def support_switch_factor(key_x: int, key_old: int, key_new: int, h_d_base: np.ndarray,
                          cov_base: np.ndarray) -> gtsam.CustomFactor:
    """CustomFactor on (NavState, Point3 old, Point3 new) with base-frame covariance cov_base."""
    h = np.asarray(h_d_base, dtype=float).copy()

    def error(this, values, jacobians):
        k = this.keys()
        return support_switch_error(values.atNavState(k[0]), values.atPoint3(k[1]), values.atPoint3(k[2]),
                                    h, jacobians)

    return gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov_base, float)),
                              [key_x, key_old, key_new], error)
