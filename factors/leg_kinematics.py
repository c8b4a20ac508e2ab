"""Leg-kinematics factor: the support foot seen from the base, e = R_k^T (D_k - p_k - tau v_k) - h_p.

tau = 0 is Hartley et al.'s measurement at the keyframe; tau < 0 refers a reading
averaged over the readings before the keyframe (mean time offset tau, see
drs_smoother/smoother/kinematics_window.py) to the keyframe's state, base velocity
included.

A custom factor because no built-in GTSAM factor relates a NavState and a world
point through a body-frame offset (Python has no expression factors). The error is
in the base frame, so its noise J_p S_q J_p^T + S_c (encoder noise through the leg
Jacobian, plus contact) is used as it comes from the kinematics.

Jacobians (NavState tangent [dR, dp, dv], retract (R Exp(dR), p + R dp, v + R dv)):
    d e / d X = [ (R^T (D - p - tau v))^, -I, -tau I ]      d e / d D = R^T
"""
from __future__ import annotations

import gtsam
import numpy as np

from .robust import robust

_J_X_CONSTANT = np.zeros((3, 9))
_J_X_CONSTANT[:, 3:6] = -np.eye(3)             # d e / d X's position block


def leg_kinematics_error(nav: gtsam.NavState, d_world: np.ndarray, p_base_sole: np.ndarray,
                         jacobians: list | None = None, tau_s: float = 0.0) -> np.ndarray:
    """Error (3,) in the base frame; fills jacobians [dX (3x9), dD (3x3)] when given. Written for the
    interpreter, which runs it at every linearisation and error of the graph (about ten times per
    keyframe in a batch solve): one read of the NavState (its 5x5 matrix [R p v]) and the arithmetic on
    Python floats (a NumPy operation per line cost 2.5x as much)."""
    M = nav.matrix()
    (r00, r01, r02, p0, v0), (r10, r11, r12, p1, v1), (r20, r21, r22, p2, v2) = M[:3].tolist()
    d0, d1, d2 = d_world.tolist()
    x0, x1, x2 = d0 - p0 - tau_s * v0, d1 - p1 - tau_s * v1, d2 - p2 - tau_s * v2     # D - p - tau v (world)
    e0 = r00 * x0 + r10 * x1 + r20 * x2                                                 # R^T (D - p - tau v)
    e1 = r01 * x0 + r11 * x1 + r21 * x2
    e2 = r02 * x0 + r12 * x1 + r22 * x2
    if jacobians is not None:
        J = _J_X_CONSTANT.copy()                                                        # d e / d X
        J[0, 1], J[0, 2], J[1, 0], J[1, 2], J[2, 0], J[2, 1] = -e2, e1, e2, -e0, -e1, e0   # hat(r)
        J[0, 6] = J[1, 7] = J[2, 8] = -tau_s
        jacobians[0] = J
        jacobians[1] = M[:3, :3].T                                                      # d e / d D = R^T
    h0, h1, h2 = p_base_sole.tolist()
    return np.array((e0 - h0, e1 - h1, e2 - h2))


def leg_kinematics_factor(key_x: int, key_d: int, p_base_sole: np.ndarray, cov_base: np.ndarray,
                          tau_s: float = 0.0, huber_k: float | None = None) -> gtsam.CustomFactor:
    """CustomFactor on (NavState key_x, Point3 key_d) with base-frame covariance cov_base (3x3), under a Huber
    loss of threshold huber_k when given (robust.py)."""
    h = np.asarray(p_base_sole, dtype=float).copy()
    tau = float(tau_s)

    def error(this, values, jacobians):
        return leg_kinematics_error(values.atNavState(key_x), values.atPoint3(key_d), h, jacobians, tau)
    model = robust(gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov_base, float)), huber_k)
    return gtsam.CustomFactor(model, [key_x, key_d], error)
