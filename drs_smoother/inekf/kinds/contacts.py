"""Contact flags: one bool per foot, debounced (contact_models/support_foot.debounce_update).

A flag change counts once it has held for the debounce time; shorter runs are flickers, counted and
ignored. The contact model reads the debounced and the raw flags at each kinematics sample."""
from __future__ import annotations

import numpy as np

from ...errors import DrsError
from ...numba_cache import njit
from ..borrowed import borrowed_field
from ..front import admitted, release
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


def at_once(f, front, t, flags) -> bool:
    """add_contacts' at-once path (front.py): a bool array (F,) appended and released in one compiled call; False:
    not taken (the general path checks, appends and reports)."""
    if type(flags) is not np.ndarray or not (flags.dtype is BOOL or flags.dtype == BOOL) or flags.shape != (f.F,):
        return False
    h = f.histories[CODE].flags
    n = h.n
    call, kept, key = front.call(_at_once_kept, (h,), n)
    if not call(key, (kept, n, float(t), tuple(flags.tolist()))):
        return False
    h.n = n + 1
    return True


@njit(cache=True)
def _at_once_kept(kept, n, t, flags) -> bool:
    """Row n of the batch's flags (kept.arrays: the front's shared arrays, the flags' buffer) <- flags (a tuple)
    at t, released (front.release); False, nothing written: not released at once."""
    a = borrowed_field(kept, "arrays")
    if not admitted(a[:5], t, PRIORITY):
        return False
    buf = a[5]
    for k in range(len(flags)):
        buf[n, k] = flags[k]
    release(a[:5], t, PRIORITY, CODE, n)
    return True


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


@njit(cache=True, internal=True, inline="always")
def apply(t, r, d, P, x, reg, streams, out):
    reg.counts[CODE, N_FLICKERS] += debounce_update(t, streams[CODE][0][r], reg.stable, reg.raw, reg.since,
                                                    reg.si[I_DEB_STARTED] != 0, reg.cfg[C_DEBOUNCE])
    reg.si[I_DEB_STARTED] = 1
    return d, P
