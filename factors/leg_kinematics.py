"""Leg-kinematics factor: the support foot seen from the base, e = R_k^T (D_k - p_k) - h_p(q_k).

A custom factor because no built-in GTSAM factor relates a NavState and a world
point through a body-frame offset (Python has no expression factors). The error is
in the base frame, so its noise J_p S_q J_p^T + S_c (encoder noise through the leg
Jacobian, plus contact) is used as it comes from the kinematics.

Jacobians (NavState tangent [dR, dp, dv], retract (R Exp(dR), p + R dp, v + R dv)):
    d e / d X = [ (R^T (D - p))^, -I, 0 ]      d e / d D = R^T
"""
from __future__ import annotations

import gtsam
import numpy as np

from ._linalg import hat


def leg_kinematics_error(nav: gtsam.NavState, d_world: np.ndarray, p_base_sole: np.ndarray,
                         jacobians: list | None = None) -> np.ndarray:
    """Error (3,) in the base frame; fills jacobians [dX (3x9), dD (3x3)] when given."""
    R = nav.attitude().matrix()
    r = R.T @ (np.asarray(d_world) - nav.position())
    if jacobians is not None:
        jacobians[0] = np.hstack([hat(r), -np.eye(3), np.zeros((3, 3))])   # d e / d X
        jacobians[1] = R.T                                                 # d e / d D
    return r - p_base_sole


def leg_kinematics_factor(key_x: int, key_d: int, p_base_sole: np.ndarray, cov_base: np.ndarray) -> gtsam.CustomFactor:
    """CustomFactor on (NavState key_x, Point3 key_d) with base-frame covariance cov_base (3x3)."""
    h = np.asarray(p_base_sole, dtype=float).copy()

    def error(this, values, jacobians):
        nav = values.atNavState(this.keys()[0])
        d = values.atPoint3(this.keys()[1])
        return leg_kinematics_error(nav, d, h, jacobians)

    return gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov_base, float)), [key_x, key_d], error)
