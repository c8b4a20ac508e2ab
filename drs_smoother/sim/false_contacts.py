"""False contact flags: bursts of a flag raised while the foot swings and of a flag dropped while it stands
(single support), each `burst_s` long, so that `share` of each foot's swing time is under a raised flag and as
much of its stance under a dropped one (late touchdowns: SensorConfig.contact_delay_s). The feet move as the
gait says; only contacts.csv lies."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SettingError
from .gait import Gait


@dataclass(frozen=True)
class FalseContactConfig:
    share: float = 0.05                          # of the swing time under a raised flag (and of stances, dropped)
    burst_s: tuple[float, float] = (0.02, 0.06)  # each burst's length, drawn uniformly in this range

    def __post_init__(self):
        lo, hi = self.burst_s
        if not (0.0 < self.share <= 0.5) or not (0.0 < lo <= hi):
            raise SettingError("SimConfig.false_contacts", f"share in (0, 0.5] and 0 < burst min <= max expected, got "
                                                           f"{self.share:g}, {lo:g}-{hi:g} s")


def draw_false_contacts(config: FalseContactConfig, gait: Gait, duration_s: float, rng) -> np.ndarray:
    """(E, 4) events [t_start, t_end, foot, raised (1) or dropped (0)], each inside one single-support phase."""
    T, T_ss, t0 = gait.step_period_s, gait.single_support_s, gait.double_support_s
    steps = np.arange(0, int((duration_s - t0) // T))
    if len(steps) == 0:
        return np.zeros((0, 4))
    swing_time = len(steps) * T_ss                      # both feet together
    n = int(round(config.share * swing_time / np.mean(config.burst_s)))
    out = []
    for raised in (1.0, 0.0):
        for k in rng.choice(steps, n, replace=True):
            length = min(rng.uniform(*config.burst_s), 0.9 * T_ss)
            start = t0 + k * T + rng.uniform(0.0, T_ss - length)
            foot = k % 2 if raised else 1 - k % 2      # the swinging foot, or the standing one
            out.append([start, start + length, foot, raised])
    return np.array(sorted(out)).reshape(-1, 4)


def apply_false_contacts(events: np.ndarray, t: np.ndarray, flags: np.ndarray) -> np.ndarray:
    """The flags at times t with the events' bursts written over them."""
    out = flags.copy()
    for start, end, foot, raised in events:
        inside = (t >= start) & (t < end)
        out[inside, int(foot)] = bool(raised)
    return out
