"""A periodic biped gait defined in the surface frame.

Coordinates: the gait lives in "belt coordinates" xi, fixed to the belt's
material (on a surface without belt, the surface frame itself); surface
coordinates are s = xi + u_belt t. Stance soles are fixed in belt
coordinates, so they stay on the surface and move with it.

Timing: the log starts in double support. Step k (k = 0, 1, ...) swings the
left foot for even k, the right for odd k, over
[t0 + k T, t0 + k T + T_ss] with t0 = T_ds; double support fills the rest of
each period T. The footprint of step k lies at x = v t_k + L/2 where t_k is
its touchdown time and L = v T, so the base (x = v t) stays centred between
its feet. Swing soles follow a minimum-jerk path forward and a
64 s^3 (1-s)^3 lift, and stay parallel to the surface.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .motion import RigidMotion, Signal

DEG = np.pi / 180.0
FEET = ("left", "right")


@dataclass(frozen=True)
class Gait:
    """Gait parameters (m, s, rad); defaults walk a Digit-sized robot at 0.4 m/s."""

    step_length_m: float = 0.2
    step_period_s: float = 0.5
    double_support_s: float = 0.1
    step_width_m: float = 0.2
    base_height_m: float = 1.0      # IMU above the sole plane
    sway_m: float = 0.03
    bob_m: float = 0.01
    swing_apex_m: float = 0.06
    roll_rad: float = 2.0 * DEG
    pitch_rad: float = 1.0 * DEG
    yaw_rad: float = 3.0 * DEG

    @property
    def speed_m_s(self) -> float:
        return self.step_length_m / self.step_period_s

    @property
    def single_support_s(self) -> float:
        return self.step_period_s - self.double_support_s

    def base_motion(self, belt_velocity_surface: np.ndarray) -> RigidMotion:
        """IMU-frame motion relative to the surface frame (surface coordinates, belt drift included)."""
        T, t0 = self.step_period_s, self.double_support_s
        half = (np.pi / T, -np.pi * t0 / T)     # phase of a stride-rate sinusoid (period 2T)
        full = (2 * np.pi / T, -2 * np.pi * t0 / T)
        u = np.asarray(belt_velocity_surface, dtype=float)
        x = Signal(slope=self.speed_m_s + u[0])
        y = Signal(slope=u[1], sines=((-self.sway_m, half[0], half[1]),))
        z = Signal(offset=self.base_height_m, slope=u[2], sines=((self.bob_m, full[0], full[1] + np.pi / 2),))
        yaw = Signal(sines=((self.yaw_rad, half[0], half[1]),))
        pitch = Signal(sines=((self.pitch_rad, full[0], full[1]),))
        roll = Signal(sines=((self.roll_rad, half[0], half[1] + np.pi),))
        return RigidMotion(rotations=(((0, 0, 1.0), yaw), ((0, 1.0, 0), pitch), ((1.0, 0, 0), roll)),
                           translation=(x, y, z))

    def _footprint(self, k: np.ndarray) -> np.ndarray:
        """Belt-coordinate footprint (K, 3) of steps k (left for even k, right for odd)."""
        k = np.asarray(k)
        t_touch = self.double_support_s + k * self.step_period_s + self.single_support_s
        y = np.where(k % 2 == 0, self.step_width_m / 2, -self.step_width_m / 2)
        return np.stack([self.speed_m_s * t_touch + self.step_length_m / 2, y, np.zeros_like(y, dtype=float)], -1)

    def _phase(self, t: np.ndarray):
        """Step index k and swing fraction s in [0, 1) (s >= 1 means double support)."""
        tau = np.asarray(t, dtype=float) - self.double_support_s
        k = np.floor(tau / self.step_period_s).astype(int)
        s = (tau - k * self.step_period_s) / self.single_support_s
        return k, s

    def in_contact(self, t: np.ndarray) -> np.ndarray:
        """(N, 2) bool, feet in FEET order: true contact state."""
        k, s = self._phase(t)
        swinging = (k >= 0) & (s < 1.0)
        left_swings = swinging & (k % 2 == 0)
        right_swings = swinging & (k % 2 == 1)
        return np.stack([~left_swings, ~right_swings], axis=1)

    def sole_positions(self, t: np.ndarray, belt_velocity_surface: np.ndarray) -> np.ndarray:
        """(N, 2, 3) sole-frame origins in surface coordinates (soles parallel to the surface)."""
        return self.sole_motion(t, belt_velocity_surface)[0]

    def sole_motion(self, t: np.ndarray, belt_velocity_surface: np.ndarray):
        """(position, velocity, acceleration), each (N, 2, 3), of the sole-frame origins in surface
        coordinates: minimum-jerk swings between footprints (s = swing fraction) with a
        64 s^3 (1 - s)^3 apex, carried by the belt; analytic derivatives."""
        t = np.asarray(t, dtype=float)
        k, s = self._phase(t)
        T = self.single_support_s
        pos, vel, acc = (np.empty((len(t), 2, 3)) for _ in range(3))
        for f in range(2):
            # last step index with this foot (even = left), at or before k
            own = k - ((k - f) % 2)
            landed = self._footprint(own)
            previous = self._footprint(own - 2)
            swing = (own == k) & (k >= 0) & (s < 1.0)
            sc = np.clip(s, 0.0, 1.0)
            mj = 10 * sc**3 - 15 * sc**4 + 6 * sc**5
            dmj = (30 * sc**2 - 60 * sc**3 + 30 * sc**4) / T
            ddmj = (60 * sc - 180 * sc**2 + 120 * sc**3) / T**2
            u = 1.0 - sc
            apex = self.swing_apex_m * 64
            z = apex * sc**3 * u**3
            dz = apex * (3 * sc**2 * u**3 - 3 * sc**3 * u**2) / T
            ddz = apex * (6 * sc * u**3 - 18 * sc**2 * u**2 + 6 * sc**3 * u) / T**2
            step = landed - previous
            w = swing[:, None]
            pos[:, f] = np.where(w, previous + step * mj[:, None], landed)
            vel[:, f] = np.where(w, step * dmj[:, None], 0.0)
            acc[:, f] = np.where(w, step * ddmj[:, None], 0.0)
            pos[:, f, 2] = np.where(swing, z, 0.0)
            vel[:, f, 2] = np.where(swing, dz, 0.0)
            acc[:, f, 2] = np.where(swing, ddz, 0.0)
        u_belt = np.asarray(belt_velocity_surface, dtype=float)[None, None, :]
        return pos + u_belt * t[:, None, None], vel + u_belt, acc
