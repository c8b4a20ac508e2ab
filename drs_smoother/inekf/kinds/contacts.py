"""Contact flags: one bool per foot, debounced (contact_models/support_foot.debounce_update).

A flag change counts once it has held for the debounce time; shorter runs are flickers, counted and
ignored. The contact model reads the debounced and the raw flags at each kinematics sample."""
from __future__ import annotations

import numpy as np

from ...errors import DrsError
from ...numba_cache import njit
from ..contact_models.support_foot import debounce_update
from ..histories import Growing
from ..registers import C_DEBOUNCE, I_DEB_STARTED
from .counting import skip_nothing

BOOL = np.dtype(np.bool_)
LABEL = "contacts"
CODE = 0
PRIORITY = 0
PROPAGATES = False
COUNTERS = ("contact_flickers_ignored",)
FLOAT_COUNTERS = ()
INNOVATIONS = ()
N_FLICKERS = 0
skip = skip_nothing


def payload(f, flags):
    if type(flags) is np.ndarray and (flags.dtype is BOOL or flags.dtype == BOOL) and flags.shape == (f.F,):
        return flags                    # (the streaming calls' usual argument; appended as a copy)
    a = np.asarray(flags)
    if a.shape != (f.F,):
        raise DrsError(f"add_contacts: expected {f.F} flags (feet {', '.join(f.setup.foot_names)}), got shape {a.shape}")
    return a.astype(bool)


class History:
    """The flags of the current batch of released events (a log: all of them)."""

    per_batch = True

    def __init__(self, f):
        self.flags = Growing((f.F,), 16, np.bool_)

    def append(self, t: float, payload) -> int:
        self.flags.append(payload)
        return self.flags.n - 1

    def begin_log(self, log, kin) -> None:
        self.flags = Growing(log.contacts.in_contact.shape[1:], 16, np.bool_)
        self.flags.extend(log.contacts.in_contact)

    def arrays(self):
        return (self.flags.buffer,)

    def clear(self) -> None:
        self.flags.n = 0


def log_times(log, kin_t):
    return log.contacts.t


def send(f, log, t, r, kin) -> None:
    f.add_contacts(t, log.contacts.in_contact[r])


@njit(cache=True, inline="always")
def apply(t, r, d, P, x, reg, streams, out):
    reg.counts[CODE, N_FLICKERS] += debounce_update(t, streams[CODE][0][r], reg.stable, reg.raw, reg.since,
                                                    reg.si[I_DEB_STARTED] != 0, reg.cfg[C_DEBOUNCE])
    reg.si[I_DEB_STARTED] = 1
    return d, P
