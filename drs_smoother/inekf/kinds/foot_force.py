"""Foot forces: each foot's normal force (N, + pressing on the ground; NaN: no reading), an input the
contact probability reads (FilterConfig.contact_probability): each foot's latest finite force, while no older
than FilterConfig.foot_force_max_gap_s, sets its prior of being in contact at a kinematics sample
(contact_models/contact_probability.prior_of_force). Without the contact probability it is read and changes
nothing."""
from __future__ import annotations

import numpy as np

from ...numba_cache import njit
from ..histories import Growing
from .counting import skip_nothing
from .validation import vector

LABEL = "foot_force"
CODE = 6
PRIORITY = 0
PROPAGATES = False
COUNTERS = ()
FLOAT_COUNTERS = ()
INNOVATIONS = ()
skip = skip_nothing


def payload(f, force_n):
    """(F,) normal forces in N, NaN for a foot without a reading."""
    return vector(force_n, (f.F,), "add_foot_force: force_n", nan_ok=True)


class History:
    """The forces of the current batch of released events (a log: all of them)."""

    per_batch = True

    def __init__(self, f):
        self.force = Growing((f.F,), 16)

    def append(self, t: float, payload) -> int:
        self.force.append(payload)
        return self.force.n - 1

    def begin_log(self, log, kin) -> None:
        if log.foot_force is not None:
            self.force = Growing(log.foot_force.force_n.shape[1:], 16)
            self.force.extend(log.foot_force.force_n)

    def arrays(self):
        return (self.force.buffer,)

    def clear(self) -> None:
        self.force.n = 0


def log_times(log, kin_t):
    return None if log.foot_force is None else log.foot_force.t


def send(f, log, t, r, kin) -> None:
    f.add_foot_force(t, log.foot_force.force_n[r])


@njit(cache=True, internal=True, inline="always")
def apply(t, r, d, P, x, reg, streams, out):
    row = streams[CODE][0][r]
    for f in range(row.shape[0]):
        if np.isfinite(row[f]):             # a foot without a reading keeps its latest one (and its age)
            reg.force[f] = row[f]
            reg.force_t[f] = t
    return d, P
