"""Camera base-pose factor: the base's world pose (R_m, p_m) measured by the camera at t_f,
referred to keyframe k (tau = t_f - t_k, a few ms):
    e_R = Log(R_m^T R_k dR),   e_p = R_k^T (p_k + tau v_k + g tau^2 / 2 - p_m) + b
dR = R_k^T R(t_f) and b, the specific force's motion beyond tau v_k in the base frame at t_k (the IMU's
strapdown between the two times), from the IMU: p(t_f) = p_k + tau v_k + g tau^2 / 2 + R_k b. b turns with
R_k (it holds the gravity reaction, about 2 mm at 20 ms): taken in the world with the front end's R_k it
would put the front end's attitude error into every frame (measured: 48 um at the true state with an IMU
mounted rotated, where the front end's attitude is 1 deg off).

A custom factor because GTSAM's pose priors are on Pose3, not on a NavState at another time
(Python has no expression factors). Its noise is the camera's covariance N over
[n_R (world), position] rotated into the error's frames: e_R ~ -R_m^T n_R, e_p ~ -R_k^T n_p.

Jacobians (NavState tangent [dR, dp, dv], retract (R Exp(dR), p + R dp, v + R dv)):
    d e_R / d X = [ J_r^-1(e_R) dR^T, 0, 0 ]      d e_p / d X = [ (e_p - b)^, I, tau I ]
"""
from __future__ import annotations

import gtsam
import numpy as np

from ..lie import hat, so3_log, so3_right_jacobian_inverse


def camera_pose_error(nav: gtsam.NavState, R_meas: np.ndarray, p_meas: np.ndarray, dR: np.ndarray,
                      beyond_base: np.ndarray, gravity: np.ndarray, tau_s: float,
                      jacobians: list | None = None) -> np.ndarray:
    """Error (6,) [e_R, e_p]; beyond_base: b (base frame at t_k), gravity: the world's g; fills jacobians
    [dX (6x9)] when given."""
    R = nav.attitude().matrix()
    e_R = so3_log(R_meas.T @ R @ dR)
    world = R.T @ (nav.position() + tau_s * nav.velocity() + 0.5 * tau_s * tau_s * gravity - p_meas)
    e_p = world + beyond_base
    if jacobians is not None:
        J = np.zeros((6, 9))
        J[0:3, 0:3] = so3_right_jacobian_inverse(e_R) @ dR.T
        J[3:6, 0:3] = hat(world)
        J[3:6, 3:6] = np.eye(3)
        J[3:6, 6:9] = tau_s * np.eye(3)
        jacobians[0] = J
    return np.concatenate([e_R, e_p])


def camera_pose_factor(key_x: int, R_meas: np.ndarray, p_meas: np.ndarray, cov_world: np.ndarray,
                       dR: np.ndarray, beyond_base: np.ndarray, gravity: np.ndarray, tau_s: float,
                       R_key: np.ndarray) -> gtsam.CustomFactor:
    """CustomFactor on NavState key_x; cov_world (6, 6) over [n_R, n_p] (world), R_key: the keyframe's
    attitude estimate (the frame of e_p's noise)."""
    R_m, p_m = np.array(R_meas, float), np.array(p_meas, float)
    dR, b, g, tau = np.array(dR, float), np.array(beyond_base, float), np.array(gravity, float), float(tau_s)
    T = np.zeros((6, 6))
    T[0:3, 0:3], T[3:6, 3:6] = R_m.T, np.asarray(R_key, float).T
    cov = T @ np.asarray(cov_world, float) @ T.T

    def error(this, values, jacobians):
        return camera_pose_error(values.atNavState(key_x), R_m, p_m, dR, b, g, tau, jacobians)
    return gtsam.CustomFactor(gtsam.noiseModel.Gaussian.Covariance(0.5 * (cov + cov.T)), [key_x], error)
