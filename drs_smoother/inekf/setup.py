"""What the streaming estimators know of the robot and its sensors, apart from the file format.

A log builds it in one place (streams.Metadata.setup: metadata.json's feet, gravity, noise and the
treadmill's belt velocity); a robot that streams builds it directly.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class SensorSetup:
    """foot_names: the contact columns' feet, in order; gravity (m/s^2, world); noise: metadata.json's noise
    keys (missing ones: inekf.config.DEFAULT_NOISE); belt_velocity_surface: a treadmill belt's velocity in
    the surface frame (m/s), added to the surface's motion under a foot; contact_force: the feet's contact
    thresholds {"on_n": N, "off_n": N} (metadata.json's "contact_force": the contact probability's force prior,
    checked when it is used), None if not given."""

    foot_names: tuple[str, ...]
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))
    noise: dict = field(default_factory=dict)
    belt_velocity_surface: np.ndarray = field(default_factory=lambda: np.zeros(3))
    contact_force: dict | None = None


def sensor_setup(source) -> SensorSetup:
    """A SensorSetup as given, or the one of a log's Metadata (anything with a setup() method)."""
    return source if isinstance(source, SensorSetup) else source.setup()
