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

from ..lie import hat


def support_switch_error(nav: gtsam.NavState, d_old: np.ndarray, d_new: np.ndarray, h_d_base: np.ndarray,
                         jacobians: list | None = None) -> np.ndarray:
    """Error (3,) in the base frame; fills jacobians [dX (3x9), dD_old, dD_new] when given."""
    R = nav.attitude().matrix()
    r = R.T @ (np.asarray(d_new) - np.asarray(d_old))
    if jacobians is not None:
        jacobians[0] = np.hstack([hat(r), np.zeros((3, 6))])
        jacobians[1] = -R.T
        jacobians[2] = R.T
    return r - h_d_base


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
