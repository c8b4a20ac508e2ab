"""Flat-foot factor: a stance foot does not turn on the surface, e = Log((R_s(t_k) O)^T R_k bR_f(q_k)).

O (a Rot3 variable per support phase) is the support sole's orientation in the surface frame, constant
while the foot stands; R_s(t_k) is the surface's rotation at keyframe k (surface.csv), R_k the base's
(the NavState's) and bR_f(q_k) the sole's in the base frame from the kinematics. With the seed's normal
alignment it makes the sole's full orientation a measurement: the two tilt directions and, which the
normal alignment leaves out, the heading, which a stance then holds against the gyro's drift (DILIGENT-KIO's
flat-foot constraint, on a moving surface).

Jacobians, with E = (R_s O)^T R_k bR_f and e = Log(E), for the right perturbations R_k Exp(dr), O Exp(do):
    d e / d X = [ J_r^-1(e) bR_f^T, 0, 0 ]          d e / d O = -J_r^-1(e) E^T
"""
from __future__ import annotations

import gtsam
import numpy as np

from ..lie import so3_log, so3_right_jacobian_inverse


def sole_orientation_error(nav: gtsam.NavState, o: gtsam.Rot3, R_world_surface: np.ndarray,
                           R_base_sole: np.ndarray, jacobians: list | None = None) -> np.ndarray:
    """Error (3,) in the sole frame; fills jacobians [dX (3x9), dO (3x3)] when given."""
    E = (R_world_surface @ o.matrix()).T @ nav.attitude().matrix() @ R_base_sole
    e = so3_log(E)
    if jacobians is not None:
        Jinv = so3_right_jacobian_inverse(e)
        jacobians[0] = np.hstack([Jinv @ R_base_sole.T, np.zeros((3, 6))])
        jacobians[1] = -Jinv @ E.T
    return e


def sole_orientation_factor(key_x: int, key_o: int, R_world_surface: np.ndarray, R_base_sole: np.ndarray,
                            sigma_rad: float) -> gtsam.CustomFactor:
    """CustomFactor on (NavState, Rot3 O) with an isotropic noise of sigma_rad."""
    Rs, Rb = np.array(R_world_surface, float), np.array(R_base_sole, float)

    def error(this, values, jacobians):
        k = this.keys()
        return sole_orientation_error(values.atNavState(k[0]), values.atRot3(k[1]), Rs, Rb, jacobians)

    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(3, sigma_rad), [key_x, key_o], error)


def sole_orientation_in_surface(R_world_surface: np.ndarray, R_world_base: np.ndarray,
                                R_base_sole: np.ndarray) -> gtsam.Rot3:
    """O's initial value: the sole's orientation in the surface frame, R_s^T R_k bR_f."""
    return gtsam.Rot3(R_world_surface.T @ R_world_base @ R_base_sole)
