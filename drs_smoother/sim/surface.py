"""Surface motions of the scenarios (analytic), with an optional treadmill belt.

The surface frame's origin lies on the walking plane (z_s = 0 is the surface)
and on the rotation axis, so a rocking treadmill pitches about its own origin.
The belt, where there is one, moves every surface point at a constant
velocity `belt_velocity_surface` (surface frame): the material point under a
stance sole then has world velocity v_s + w_s x (R_s r) + R_s u_belt.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SettingError
from .motion import RigidMotion, Signal

DEG = np.pi / 180.0


@dataclass(frozen=True)
class Surface:
    """A moving rigid walking surface: its motion in world and its belt velocity (surface frame, m/s)."""

    name: str
    motion: RigidMotion
    belt_velocity_surface: np.ndarray


def rocking_treadmill(belt_speed_m_s: float = 0.4, amplitude_deg: float = 3.0, omega_rad_s: float = 1.5 * np.pi) -> Surface:
    """Gao & Gu's experiment: pitch amplitude * sin(1.5 pi t) about the horizontal y axis; belt runs backwards."""
    return Surface("rocking-treadmill",
                   RigidMotion(rotations=(((0.0, 1.0, 0.0), Signal(sines=((amplitude_deg * DEG, omega_rad_s, 0.0),))),)),
                   np.array([-belt_speed_m_s, 0.0, 0.0]))


def flat() -> Surface:
    """A level, static floor."""
    return Surface("flat", RigidMotion(), np.zeros(3))


def ship() -> Surface:
    """A ship deck: roll, pitch, heave and a slow yaw at incommensurate frequencies (no belt)."""
    yaw = Signal(sines=((3.0 * DEG, 2 * np.pi / 37.0, 0.3),))
    pitch = Signal(sines=((2.0 * DEG, 2 * np.pi / 5.1, 1.1),))
    roll = Signal(sines=((4.0 * DEG, 2 * np.pi / 7.3, 0.0),))
    heave = Signal(sines=((0.3, 2 * np.pi / 9.7, 0.5),))
    surge = Signal(sines=((0.2, 2 * np.pi / 13.3, 0.0),))
    return Surface("ship",
                   RigidMotion(rotations=(((0, 0, 1.0), yaw), ((0, 1.0, 0), pitch), ((1.0, 0, 0), roll)),
                               translation=(surge, Signal(), heave)),
                   np.zeros(3))


def platform() -> Surface:
    """A tilting platform: pitch 4 deg at 0.6 Hz, roll 1.5 deg at 0.45 Hz, heave 5 cm at 0.3 Hz, about a
    point 4 m behind and 1 m beside the walk's start (the walk, 0.4 m/s along x, moves away from it;
    10 m from it, after 15 s, the surface under the feet accelerates at up to 10 m/s^2)."""
    pitch = Signal(sines=((4.0 * DEG, 2 * np.pi * 0.6, 0.0),))
    roll = Signal(sines=((1.5 * DEG, 2 * np.pi * 0.45, 0.7),))
    heave = Signal(sines=((0.05, 2 * np.pi * 0.3, 0.2),))
    return Surface("platform", RigidMotion(rotations=(((0, 1.0, 0), pitch), ((1.0, 0, 0), roll)),
                                           translation=(Signal(), Signal(), heave), offset=(4.0, 1.0, 0.0)),
                   np.zeros(3))


def deck() -> Surface:
    """A ship's deck far from its centre of roll and pitch: roll 5 deg at 0.09 Hz, pitch 2 deg at 0.13 Hz,
    heave 0.4 m at 0.1 Hz, the walk starting 18 m from the centre (12 m ahead, 14 m to the side) and
    moving away from it (23 m after 15 s)."""
    roll = Signal(sines=((5.0 * DEG, 2 * np.pi * 0.09, 0.0),))
    pitch = Signal(sines=((2.0 * DEG, 2 * np.pi * 0.13, 1.3),))
    heave = Signal(sines=((0.4, 2 * np.pi * 0.1, 0.4),))
    return Surface("deck", RigidMotion(rotations=(((0, 1.0, 0), pitch), ((1.0, 0, 0), roll)),
                                       translation=(Signal(), Signal(), heave), offset=(12.0, 14.0, 0.0)),
                   np.zeros(3))


SCENARIOS = {"rocking-treadmill": rocking_treadmill, "flat": flat, "ship": ship, "platform": platform, "deck": deck}


def make_surface(name: str, belt_speed_m_s: float | None = None) -> Surface:
    """Surface of a named scenario; belt speed applies to the treadmill only."""
    if name not in SCENARIOS:
        raise SettingError("SimConfig.scenario", f"unknown scenario '{name}' (choose from {', '.join(SCENARIOS)})")
    if name == "rocking-treadmill" and belt_speed_m_s is not None:
        return rocking_treadmill(belt_speed_m_s)
    if belt_speed_m_s not in (None, 0.0) and name != "rocking-treadmill":
        raise SettingError("SimConfig.belt_speed_m_s", f"scenario '{name}' has no belt")
    return SCENARIOS[name]()
