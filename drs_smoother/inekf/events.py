"""The streaming filter's events: the stream kinds, their order on equal time stamps, and the buffer
that applies arrivals up to a tolerance out of order and rejects later ones.

On equal time stamps: contacts, surface and foot velocity first, then the IMU sample, then
kinematics, then the camera's base pose. An event is released once a measurement at least `tolerance_s` newer has arrived
(0: at once). A measurement older than what was already released is rejected, counted per
stream and reported (the first three per stream) in `warnings`, never applied out of order.
"""
from __future__ import annotations

import heapq
import math

import numpy as np

from ..errors import DrsError
from .histories import Growing
from .kinds import REGISTRY, Stream  # noqa: F401  (the stream kinds, derived from the registry)

PRIORITY = {s: REGISTRY.priority[s] for s in Stream}
CONTACTS, SURFACE, FOOT_VELOCITY, IMU, KINEMATICS, CAMERA_POSE, FOOT_FORCE = (
    Stream.CONTACTS, Stream.SURFACE, Stream.FOOT_VELOCITY, Stream.IMU, Stream.KINEMATICS, Stream.CAMERA_POSE,
    Stream.FOOT_FORCE)
STREAMS = {s: s.name.lower() for s in Stream}


class EventQueue:
    """Events in time order (then priority, then arrival), released up to a horizon."""

    def __init__(self, tolerance_s: float = 0.0, kinds=REGISTRY):
        if tolerance_s < 0:
            raise DrsError(f"tolerance: must be >= 0 s, got {tolerance_s}")
        self.tolerance_s = tolerance_s
        self._priority, self._labels = kinds.priority, kinds.labels
        self._heap: list = []
        self._seq = 0
        # [t, priority] of the latest released event, the newest time stamp pushed (done, newest; an array: the
        # streaming calls' compiled at-once path updates it, front.py)
        self.clock = np.array([-np.inf, -1.0, -np.inf])
        self.late_rejected: dict[str, int] = {}
        self.warnings: list[str] = []

    @property
    def done(self) -> tuple[float, int]:
        """(t, priority) of the latest released event."""
        return float(self.clock[0]), int(self.clock[1])

    @done.setter
    def done(self, t_prio: tuple[float, int]) -> None:
        self.clock[0], self.clock[1] = t_prio

    @property
    def newest(self) -> float:
        """The newest time stamp pushed."""
        return float(self.clock[2])

    @newest.setter
    def newest(self, t: float) -> None:
        self.clock[2] = t

    def push(self, t: float, kind: Stream, payload) -> bool:
        """Buffer one measurement; False (and counted) when it is older than what was released."""
        t = float(t)
        if not self._admitted(t, kind):
            return False
        heapq.heappush(self._heap, (t, self._priority[kind], self._seq, kind, payload))
        self._seq += 1
        self.newest = max(self.newest, t)
        return True

    def accept(self, t: float, kind: Stream) -> bool:
        """Release one measurement at once, unbuffered (tolerance 0, nothing pending): push and release in
        one step; False (and counted) when it is older than what was released."""
        if not self._admitted(t, kind):
            return False
        clock = self.clock
        clock[0], clock[1] = t, self._priority[kind]
        if t > clock[2]:
            clock[2] = t
        return True

    def _admitted(self, t: float, kind: Stream) -> bool:
        """A finite time stamp not older than what was released (else counted and reported)."""
        if not math.isfinite(t):
            raise DrsError(f"{self._labels[kind]}: time stamp {t} is not finite")
        if (t, self._priority[kind]) >= self.done:
            return True                 # (the at-once path's compiled test: front.admitted)
        name = self._labels[kind]
        n = self.late_rejected[name] = self.late_rejected.get(name, 0) + 1
        if n <= 3:
            self.warnings.append(f"{name}: measurement at t = {t:.6f} s arrived after t = {self.done[0]:.6f} s "
                                 f"had been applied (tolerance {self.tolerance_s:g} s): rejected")
        return False

    def pending(self):
        """The buffered events (t, priority, seq, kind, payload), unordered."""
        return self._heap

    def release(self, horizon: float):
        """Yield (t, kind, payload) of the buffered events up to horizon, in order."""
        q = self._heap
        while q and q[0][0] <= horizon:
            t, prio, _, kind, payload = heapq.heappop(q)
            self.done = (t, prio)
            yield t, kind, payload


class EventBatch:
    """Released events not yet through the loop, in release order: time, kind and row (into the
    stream's history, or for contacts and kinematics into this batch's own rows). `sizes`: [the number of
    events, then the events of each kind] (an array: the streaming calls' compiled at-once path adds to it,
    front.py); a batch that grows counts as a replaced buffer (Growing.epoch)."""

    def __init__(self, n_kinds: int = len(REGISTRY), capacity: int = 64):
        self.t, self.kind, self.row = np.empty(capacity), np.empty(capacity, np.int64), np.empty(capacity, np.int64)
        self.sizes = np.zeros(1 + n_kinds, np.int64)

    def add(self, t: float, kind: int, row: int) -> None:
        sizes, times = self.sizes, self.t
        n = int(sizes[0])
        if n == times.shape[0]:
            self.t, self.kind, self.row = (np.concatenate([a, np.empty_like(a)]) for a in (self.t, self.kind, self.row))
            times = self.t
            Growing.epoch += 1
        times[n] = t
        self.kind[n] = kind
        self.row[n] = row
        sizes[0] = n + 1
        sizes[1 + kind] += 1

    def clear(self) -> None:
        self.sizes.fill(0)


def log_events(log, kin_t: np.ndarray, t_from: float = -np.inf, t_to: float = np.inf, kinds=REGISTRY
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, kinds, row indices) of every measurement of a log with t_from <= t < t_to in the online
    filter's order (time, then each kind's priority: contacts / surface / foot velocity, IMU, kinematics
    and camera; then the kinds' order): consecutive windows give the whole log's order piece by piece."""
    parts = [(t, m.CODE) for m in kinds.modules if (t := m.log_times(log, kin_t)) is not None]
    spans = [(int(np.searchsorted(t, t_from, side="left")), int(np.searchsorted(t, t_to, side="left")))
             for t, _ in parts]
    times = np.concatenate([t[a:b] for (t, _), (a, b) in zip(parts, spans)])
    codes = np.concatenate([np.full(b - a, int(k), np.int64) for (_, k), (a, b) in zip(parts, spans)])
    rows = np.concatenate([np.arange(a, b) for a, b in spans])
    prio = np.array(kinds.priority)[codes]
    order = np.lexsort((codes, prio, times))
    return times[order], codes[order], rows[order]
