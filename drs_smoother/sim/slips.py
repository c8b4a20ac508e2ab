"""Slips: a stance foot sliding on the surface. A slip of foot f starts inside one of its single-support
stances, slides `distance_m` along a random horizontal direction of the surface in `duration_s` (a
minimum-jerk profile), stays there for the rest of the stance, and the next swing takes the foot back onto
its planned footprint; the contact flag stays up throughout (a slip the flags do not show). The base's
motion is the gait's: the legs (the joint angles by inverse kinematics) absorb the slide."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SettingError
from .gait import Gait


@dataclass(frozen=True)
class SlipConfig:
    count: int = 8
    distance_m: tuple[float, float] = (0.03, 0.10)     # each slip's length, drawn uniformly in this range
    duration_s: float = 0.1

    def __post_init__(self):
        lo, hi = self.distance_m
        if self.count < 0 or not (0 < lo <= hi) or not self.duration_s > 0:
            raise SettingError("SimConfig.slips", f"count >= 0, 0 < distance min <= max and duration > 0 expected, "
                                                  f"got {self.count}, {lo:g}-{hi:g} m, {self.duration_s:g} s")


@dataclass(frozen=True)
class Slip:
    foot: int                   # index in FEET order
    t_start: float
    t_end: float                # the slide's end (the foot then rests slid until it lifts off)
    distance_m: float
    direction: np.ndarray       # (3,) unit, in the surface's x-y plane


def _minimum_jerk(s):
    s = np.clip(s, 0.0, 1.0)
    return 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5


def draw_slips(config: SlipConfig, gait: Gait, duration_s: float, rng) -> list[Slip]:
    """config.count slips in distinct single-support stances of a log of duration_s (none in the last step)."""
    T, T_ss, t0 = gait.step_period_s, gait.single_support_s, gait.double_support_s
    if config.duration_s >= T_ss:
        raise SettingError("SimConfig.slips", f"duration {config.duration_s:g} s: a slip must fit in a "
                                              f"{T_ss:g} s single support")
    steps = np.arange(1, int((duration_s - t0) // T) - 1)       # swings k: the stance foot is the other one
    if config.count > len(steps):
        raise SettingError("SimConfig.slips", f"{config.count} slips: the log has {len(steps)} stances for them")
    out = []
    for k in np.sort(rng.choice(steps, config.count, replace=False)):
        start = t0 + k * T + rng.uniform(0.0, T_ss - config.duration_s)
        angle = rng.uniform(0.0, 2 * np.pi)
        out.append(Slip(int(1 - k % 2), float(start), float(start + config.duration_s),
                        float(rng.uniform(*config.distance_m)), np.array([np.cos(angle), np.sin(angle), 0.0])))
    return out


def slip_offsets(slips: list[Slip], gait: Gait, t: np.ndarray) -> np.ndarray:
    """(N, 2, 3) the soles' displacement from their planned positions (surface frame) at times t."""
    t = np.asarray(t, dtype=float)
    out = np.zeros((len(t), 2, 3))
    T, T_ss, t0 = gait.step_period_s, gait.single_support_s, gait.double_support_s
    for s in slips:
        k = int(np.floor((s.t_start - t0) / T))
        lift = t0 + (k + 1) * T                                 # the stance foot's next swing starts here
        scale = np.where(t < lift, _minimum_jerk((t - s.t_start) / (s.t_end - s.t_start)),
                         1.0 - _minimum_jerk((t - lift) / T_ss))
        scale = np.where(t < s.t_start, 0.0, scale)
        out[:, s.foot] += scale[:, None] * (s.distance_m * s.direction)
    return out


def slips_table(slips: list[Slip]):
    """groundtruth_slips.csv: (header, t_start, rows) of every slip: foot, end, distance, direction."""
    header = ["foot", "t_end", "distance_m", "ux", "uy"]
    t = np.array([s.t_start for s in slips])
    rows = np.array([[s.foot, s.t_end, s.distance_m, s.direction[0], s.direction[1]] for s in slips]).reshape(-1, 5)
    return header, t, rows
