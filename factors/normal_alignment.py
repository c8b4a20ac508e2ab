"""Foot/surface normal alignment: R_k bR_f(q_k) e3 = R_s e3, a built-in AttitudeFactorNavState.

GTSAM's attitude factor constrains a body-frame direction (bMeasured = the sole normal
in the base frame, from the kinematics) to point along a world direction (nRef = the
surface normal, from surface.csv); its 2-D error (Unit3 error) is exactly the seed's
orientation measurement, so no custom factor is needed.
"""
from __future__ import annotations

import gtsam
import numpy as np


def normal_alignment_factor(key_x: int, n_world_surface: np.ndarray, n_base_sole: np.ndarray,
                            sigma_rad: float) -> gtsam.AttitudeFactorNavState:
    """AttitudeFactorNavState with an isotropic 2-D noise of sigma_rad."""
    return gtsam.AttitudeFactorNavState(key_x, gtsam.Unit3(np.asarray(n_world_surface, float)),
                                        gtsam.noiseModel.Isotropic.Sigma(2, sigma_rad),
                                        gtsam.Unit3(np.asarray(n_base_sole, float)))
