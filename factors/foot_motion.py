"""Contact-velocity-driven foot motion: D_k+1 - D_k = sum(v~d dt), a built-in BetweenFactorPoint3.

The displacement integrates the measured contact-point velocity (world frame) over the
keyframe interval (drs_smoother.inekf.histories.FootVelocityHistory.integral, causal); its covariance is the integrated process noise of the filter's d
column, density^2 * (t_k+1 - t_k) * I. BetweenFactorPoint3's error,
(D_k+1 - D_k) - displacement, is exactly the model, so no custom factor is needed.
"""
from __future__ import annotations

import gtsam
import numpy as np


def foot_motion_factor(key_a: int, key_b: int, displacement_world: np.ndarray, dt_s: float,
                       density_m_s: float) -> gtsam.BetweenFactorPoint3:
    """BetweenFactorPoint3(D_a, D_b, displacement) with covariance density^2 dt I."""
    sigma = density_m_s * np.sqrt(max(dt_s, 1e-9))
    return gtsam.BetweenFactorPoint3(key_a, key_b, np.asarray(displacement_world, float),
                                     gtsam.noiseModel.Isotropic.Sigma(3, sigma))
