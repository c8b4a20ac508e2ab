"""Sensor models of the simulator: sample clocks, white noise, bias random walk, contact delay."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SensorConfig:
    """Rates (Hz), clock offsets and jitter (s) and noise levels (docs/formats.md units).

    gyro/accel are white-noise densities (per sqrt(Hz)); *_bias are bias
    random-walk densities (0 = no bias); encoder, foot_velocity and
    surface_orientation are per-sample standard deviations.
    """

    imu_hz: float = 500.0
    joints_hz: float = 500.0
    contacts_hz: float = 500.0
    foot_velocity_hz: float = 30.0
    surface_hz: float = 200.0
    groundtruth_hz: float = 500.0
    offsets_s: tuple[float, float, float, float, float] = (0.0, 0.0007, 0.0003, 0.011, 0.0013)  # imu, joints, contacts, foot velocity, surface
    jitter_s: float = 2e-4       # std of the time stamps of every stream but the IMU
    gyro: float = 0.002
    accel: float = 0.04
    gyro_bias: float = 0.0
    accel_bias: float = 0.0
    initial_gyro_bias: float = 0.0   # std of the initial gyro bias (rad/s) when biases are on
    initial_accel_bias: float = 0.0  # std of the initial accelerometer bias (m/s^2)
    encoder: float = 0.0087
    foot_velocity: float = 0.02
    surface_orientation: float = 0.0005   # rad: a ship motion-reference unit is good to about 0.03 deg
    contact_delay_s: float = 0.0

    def noise_metadata(self) -> dict[str, float]:
        """The metadata.json 'noise' entries this configuration produces."""
        out = {"gyro": self.gyro, "accel": self.accel, "encoder": self.encoder,
               "foot_velocity": self.foot_velocity, "surface_orientation": self.surface_orientation}
        if self.gyro_bias > 0 or self.accel_bias > 0:
            out.update(gyro_bias=self.gyro_bias, accel_bias=self.accel_bias)
        return out


@dataclass(frozen=True)
class FootImuConfig:
    """An IMU on each foot (`simulate --foot-imu`): its own clock (rate, offset from the base IMU's)
    and white-noise densities; frames: the URDF frame of each foot's IMU."""

    rate_hz: float = 400.0
    offset_s: float = 0.0009
    gyro: float = 0.003
    accel: float = 0.03
    frames: tuple[tuple[str, str], ...] = (("left", "left_foot_imu"), ("right", "right_foot_imu"))


def sample_times(duration_s: float, rate_hz: float, offset_s: float, jitter_s: float, rng) -> np.ndarray:
    """Strictly increasing stamps k/rate + offset (+ jitter, clipped to 40% of a period) within [0, duration]."""
    period = 1.0 / rate_hz
    t = np.arange(offset_s, duration_s + 1e-12, period)
    if jitter_s > 0:
        t = t + np.clip(rng.normal(0.0, jitter_s, len(t)), -0.4 * period, 0.4 * period)
        t = t[(t >= 0) & (t <= duration_s)]
    return t


def white(rng, shape, std_per_sample: float) -> np.ndarray:
    """Zero-mean Gaussian samples (zeros when std is 0, without consuming randomness)."""
    return rng.normal(0.0, std_per_sample, shape) if std_per_sample > 0 else np.zeros(shape)


def bias_random_walk(rng, t: np.ndarray, density: float, initial_std: float) -> np.ndarray:
    """(N, 3) bias: initial N(0, initial_std^2) plus a random walk of the given density (per sqrt(s))."""
    b0 = white(rng, 3, initial_std)
    if density <= 0:
        return np.broadcast_to(b0, (len(t), 3)).copy()
    dt = np.diff(t, prepend=t[0])
    steps = rng.normal(0.0, 1.0, (len(t), 3)) * density * np.sqrt(dt)[:, None]
    return b0 + np.cumsum(steps, axis=0)
