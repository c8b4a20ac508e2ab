"""The measured world velocity v~d of the surface point under each foot (foot_velocity.csv): the
process model's input for the support point (engine._propagate), held while at most
foot_velocity_max_gap_s old (histories.FootVelocityHistory)."""
from __future__ import annotations

from ...numba_cache import njit
from ..histories import FootVelocityHistory
from ..registers import I_N_FV
from .counting import skip_nothing
from .validation import vector

LABEL = "foot_velocity"
CODE = 2
PRIORITY = 0
PROPAGATES = False
COUNTERS = ()
FLOAT_COUNTERS = ()
INNOVATIONS = ()
skip = skip_nothing


def payload(f, v_world):
    """(F, 3) m/s, world frame."""
    return vector(v_world, (f.F, 3), "add_foot_velocity: v_world")


class History(FootVelocityHistory):
    """Every foot-velocity sample so far."""

    per_batch = False

    def __init__(self, f):
        super().__init__(f.F, f.config.foot_velocity_max_gap_s)

    def append(self, t: float, payload) -> int:
        super().append(t, payload)
        return len(self) - 1

    def begin_log(self, log, kin) -> None:
        if log.foot_velocity is not None:
            self.extend(log.foot_velocity.t, log.foot_velocity.v_world)

    def arrays(self):
        return self.t.buffer, self.v.buffer


def log_times(log, kin_t):
    return None if log.foot_velocity is None else log.foot_velocity.t


def send(f, log, t, r, kin) -> None:
    f.add_foot_velocity(t, log.foot_velocity.v_world[r])


@njit(cache=True, internal=True, inline="always")
def apply(t, r, d, P, x, reg, streams, out):
    reg.si[I_N_FV] += 1
    return d, P
