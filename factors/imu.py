"""Preintegrated IMU between keyframes: GTSAM's PreintegratedImuMeasurements and ImuFactor2.

Noise densities follow docs/formats.md (gyro rad/s/sqrt(Hz), accel m/s^2/sqrt(Hz)).
"""
from __future__ import annotations

import gtsam
import numpy as np


def preintegration_params(gravity_world: np.ndarray, gyro_density: float, accel_density: float,
                          integration_std: float = 1e-6) -> gtsam.PreintegrationParams:
    """Parameters for a world frame with gravity `gravity_world` (z up: [0, 0, -g])."""
    g = np.asarray(gravity_world, float)
    params = gtsam.PreintegrationParams(g)
    params.setGyroscopeCovariance(gyro_density**2 * np.eye(3))
    params.setAccelerometerCovariance(accel_density**2 * np.eye(3))
    params.setIntegrationCovariance(integration_std**2 * np.eye(3))
    return params


def preintegrate(params: gtsam.PreintegrationParams, bias: gtsam.imuBias.ConstantBias, t: np.ndarray,
                 gyro: np.ndarray, accel: np.ndarray, t0: float, t1: float) -> gtsam.PreintegratedImuMeasurements:
    """Preintegrate the IMU over [t0, t1] with the midpoint rule: between samples i and i+1 the
    mean of the two readings (second order; the last sample is held up to t1)."""
    pim = gtsam.PreintegratedImuMeasurements(params, bias)
    n = len(t)
    i0 = max(int(t.searchsorted(t0, side="right")) - 1, 0)
    i1 = min(max(int(t.searchsorted(t1, side="left")), i0 + 1), n)   # samples i0 .. i1 - 1 start a step
    hi = min(i1 + 1, n)
    a, w = accel[i0:hi], gyro[i0:hi]
    a_mid, w_mid = 0.5 * (a[:-1] + a[1:]), 0.5 * (w[:-1] + w[1:])
    ends = t[i0 + 1:hi].tolist()                        # each step's end: the next sample's time (plain floats)
    if hi == i1:                                        # the last sample starts a step: its reading held to t1
        a_mid, w_mid = np.vstack((a_mid, a[-1:])), np.vstack((w_mid, w[-1:]))
        ends.append(t1)
    tau, stop = t0, t1 - 1e-12
    for a_m, w_m, end in zip(a_mid, w_mid, ends):
        if tau >= stop:
            break
        dt = min(end, t1) - tau
        if dt > 0:
            pim.integrateMeasurement(a_m, w_m, dt)      # GTSAM's order: acc, omega, dt
        tau += dt
    return pim


def imu_factor(key_i: int, key_j: int, key_bias: int, pim: gtsam.PreintegratedImuMeasurements) -> gtsam.ImuFactor2:
    return gtsam.ImuFactor2(key_i, key_j, key_bias, pim)
