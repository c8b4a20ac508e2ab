"""Contact-velocity-driven foot motion: D_k+1 - D_k = sum(v~d dt), a built-in BetweenFactorPoint3.

The displacement integrates the measured contact-point velocity (world frame) over the
keyframe interval (drs_smoother.inekf.histories.FootVelocityHistory.integral, causal); its covariance is the integrated process noise of the filter's d
column, density^2 * (t_k+1 - t_k) * I. BetweenFactorPoint3's error,
(D_k+1 - D_k) - displacement, is exactly the model, so no custom factor is needed.
"""
from __future__ import annotations

import gtsam
import numpy as np

from .robust import robust


def foot_motion_factor(key_a: int, key_b: int, displacement_world: np.ndarray, dt_s: float,
                       density_m_s: float, huber_k: float | None = None) -> gtsam.BetweenFactorPoint3:
    """BetweenFactorPoint3(D_a, D_b, displacement) with covariance density^2 dt I (under a Huber loss of
    threshold huber_k when given)."""
    sigma = density_m_s * np.sqrt(max(dt_s, 1e-9))
    return gtsam.BetweenFactorPoint3(key_a, key_b, np.asarray(displacement_world, float),
                                     robust(gtsam.noiseModel.Isotropic.Sigma(3, sigma), huber_k))


def surface_foot_motion_error(d_a: np.ndarray, d_b: np.ndarray, offset_world: np.ndarray, rate: np.ndarray,
                              jacobians: list | None = None) -> np.ndarray:
    """e = D_b - D_a - (offset + rate D_a) (3,); fills jacobians [dD_a, dD_b] when given."""
    if jacobians is not None:
        jacobians[0] = -(np.eye(3) + rate)
        jacobians[1] = np.eye(3)
    return np.asarray(d_b) - np.asarray(d_a) - offset_world - rate @ np.asarray(d_a)


def surface_foot_motion_factor(key_a: int, key_b: int, offset_world: np.ndarray, rate: np.ndarray, dt_s: float,
                               density_m_s: float, huber_k: float | None = None) -> gtsam.CustomFactor:
    """A support point carried by a moving surface whose velocity at the point depends on where it is (no
    foot_velocity.csv: v~d is the surface's twist at D, the filter's vd_model "state"): over [t_a, t_b] the
    trapezoid of v_s + w_s x (D_a - p_s) + R_s u_belt is offset + rate D_a (rate = dt (w_a^ + w_b^) / 2), so
    D_b - D_a - (offset + rate D_a) ~ N(0, density^2 dt I). The dependence on D_a is what makes the position
    observable on a rotating surface, as in the filter.

    Jacobians: d e / d D_a = -(I + rate), d e / d D_b = I."""
    off, W = np.asarray(offset_world, float).copy(), np.asarray(rate, float).copy()

    def error(this, values, jacobians):
        k = this.keys()
        return surface_foot_motion_error(values.atPoint3(k[0]), values.atPoint3(k[1]), off, W, jacobians)

    sigma = density_m_s * np.sqrt(max(dt_s, 1e-9))
    return gtsam.CustomFactor(robust(gtsam.noiseModel.Isotropic.Sigma(3, sigma), huber_k), [key_a, key_b], error)
