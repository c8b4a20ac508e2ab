"""Contact-velocity-driven foot motion: D_k+1 - D_k = sum(v~d dt), a built-in BetweenFactorPoint3.

The displacement integrates the measured contact-point velocity (world frame) over the
keyframe interval; its covariance is the integrated process noise of the filter's d
column, density^2 * (t_k+1 - t_k) * I. BetweenFactorPoint3's error,
(D_k+1 - D_k) - displacement, is exactly the model, so no custom factor is needed.
"""
from __future__ import annotations

import gtsam
import numpy as np


def integrate_velocity(t: np.ndarray, v_world: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Integral of the piecewise-linear velocity samples (t, v) over [t0, t1] (trapezoid rule)."""
    grid = np.concatenate([[t0], t[(t > t0) & (t < t1)], [t1]])
    v = np.stack([np.interp(grid, t, v_world[:, i]) for i in range(3)], axis=1)
    return np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(grid)[:, None], axis=0)


def foot_motion_factor(key_a: int, key_b: int, displacement_world: np.ndarray, dt_s: float,
                       density_m_s: float) -> gtsam.BetweenFactorPoint3:
    """BetweenFactorPoint3(D_a, D_b, displacement) with covariance density^2 dt I."""
    sigma = density_m_s * np.sqrt(max(dt_s, 1e-9))
    return gtsam.BetweenFactorPoint3(key_a, key_b, np.asarray(displacement_world, float),
                                     gtsam.noiseModel.Isotropic.Sigma(3, sigma))
