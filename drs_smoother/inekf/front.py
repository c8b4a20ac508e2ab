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

from ..numba_cache import CompiledCall, njit
from .histories import Growing, buffers_with_room
from .loop_args import args_type, bundle


class Front:
    """The at-once path's shared arrays (the event queue's clock, the batch's arrays and sizes) and, per kind, its
    compiled call and its kept Bundle."""

    def __init__(self, events, batch):
        self.events, self.batch = events, batch
        self._kept: dict = {}

    def call(self, compiled, growings: tuple, n: int, extra: tuple = ()) -> tuple:
        """(the CompiledCall of a kind's compiled at-once function, its Bundle, the Bundle's type: the call's key)
        with room for row n in the history's growings: the Bundle holds the shared arrays, then extra (arrays the
        call keeps: a chain's), then the growings' buffers; kept (per compiled function) while none is replaced and
        it has room."""
        kept = self._kept.get(compiled)
        if kept is not None and kept[0] == Growing.epoch and n < kept[1]:
            return kept[2], kept[3], kept[4]
        room = buffers_with_room(growings, n + 1, None)
        b = self.batch
        arrays = bundle((self.events.clock, b.t, b.kind, b.row, b.sizes, *extra, *room[1]))
        entry = kept[2] if kept is not None else CompiledCall(compiled)
        self._kept[compiled] = kept = (Growing.epoch, room[2], entry, arrays, args_type(arrays))
        return kept[2], kept[3], kept[4]


@njit(cache=True, inline="always")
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
