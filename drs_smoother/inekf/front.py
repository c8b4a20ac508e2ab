"""The streaming calls' at-once path: a measurement released as it arrives, in one compiled call.

With no tolerance (tolerance_s 0) and no recorder, once the filter is initialised and what it buffered before is
released, a measurement is released as it arrives (nothing is buffered from then on: a measurement is buffered only
while others are). Each add call then checks its time stamp against what was released (events.EventQueue's
clock), appends its values to its kind's history and its event to the batch of released events (EventBatch) in
one compiled call of its kind (a kind's `at_once`: kinds/imu, surface, contacts and kinematics, and kinematics'
joints_at_once for add_joints), where the general path took a dozen Python calls. The call writes nothing and
returns False when the values are not the usual ones (not finite, a time stamp not after the latest release, a
batch or buffer without room, a kinematics batch of other samples); the general path then takes the measurement,
with its checks and messages (a late one is counted and reported there).

A kind's Bundle (loop_args) holds the five shared arrays (clock, batch t, kind, row, sizes: `shared`, the Bundle's
a[:5]) and its history's buffers; it is made again when one of them is replaced (Growing.epoch: a buffer grown,
the batch grown).
"""
from __future__ import annotations

import math

from ..numba_cache import njit
from .histories import KeptBundle


class Front:
    """The at-once path's shared arrays (the event queue's clock, the batch's arrays and sizes) and, per compiled
    at-once function, its KeptBundle."""

    def __init__(self, events, batch):
        self.events, self.batch = events, batch
        self._kept: dict = {}

    def call(self, compiled, growings: tuple, n: int, extra: tuple = ()) -> tuple:
        """(the CompiledCall of a kind's compiled at-once function, its Bundle, the Bundle's type: the call's key)
        with room for row n in the history's growings: the Bundle holds the shared arrays, then extra (arrays the
        call keeps: a chain's), then the growings' buffers (histories.KeptBundle; the batch grown counts as a
        buffer replaced)."""
        kept = self._kept.get(compiled)
        if kept is None:
            kept = self._kept[compiled] = KeptBundle(compiled)
        current = kept.kept(n + 1)          # (the usual case: the shared arrays' tuple is not built)
        if current is None:
            b = self.batch
            current = kept.bundle(growings, n + 1, (self.events.clock, b.t, b.kind, b.row, b.sizes, *extra))
        return kept.call, current[0], current[1]


@njit(cache=True, internal=True, inline="always")
def admitted(shared, t, prio) -> bool:
    """Whether an event at t of this priority is released at once: t finite, (t, prio) not before the latest
    release's (EventQueue: a late one is rejected), room in the batch."""
    clock, batch_t, sizes = shared[0], shared[1], shared[4]
    return math.isfinite(t) and (t > clock[0] or (t == clock[0] and prio >= clock[1])) and \
        sizes[0] < batch_t.shape[0]


@njit(cache=True, inline="always")
def release(shared, t, prio, kind, row) -> None:
    """The event (t, kind, history row) into the batch (EventBatch.add) and the clock (EventQueue.accept)."""
    clock, batch_t, batch_kind, batch_row, sizes = shared[0], shared[1], shared[2], shared[3], shared[4]
    n = sizes[0]
    batch_t[n], batch_kind[n], batch_row[n] = t, kind, row
    sizes[0] = n + 1
    sizes[1 + kind] += 1
    clock[0], clock[1] = t, prio
    if t > clock[2]:
        clock[2] = t
