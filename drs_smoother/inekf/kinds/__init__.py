"""The measurement kinds of the filter, one module each, and their registry.

A kind's module holds everything about one stream (`imu.py` is the smallest complete example):

    LABEL            its name (events, warnings, statistics)
    CODE             its index in the registry below (the event kind the compiled loop reads)
    PRIORITY         order on equal time stamps, lower first
    PROPAGATES       True for a measurement of the state: the state is propagated to its stamp first,
                     and a sample before the first IMU sample goes to `skip`; False for an input the
                     model reads (contacts, surface, foot velocity), taken at once
    COUNTERS         names of its integer counters (FilterStats fields), FLOAT_COUNTERS of its float ones
    INNOVATIONS      names of the innovation kinds its updates count (NIS, log det S, rows)
    payload(f, ...)  the arguments of `OnlineFilter.add(LABEL, t, ...)` checked and converted
    History          its history in the online filter: `append(t, payload) -> row`, `arrays()` (the tuple
                     the compiled functions read as streams[CODE]), `begin_log(log, kin)` (a whole log's
                     samples at once), `per_batch` (rows restart with each batch of released events),
                     optionally `stage()` (fills the rows its appends left to compute, before each loop call:
                     the kinematics of joints readings, one compiled call per batch)
    at_once(f, front, t, ...)   optional: the add call's at-once path (front.py): the usual arguments appended
                     and released in one compiled call, True; False leaves the measurement to payload and the
                     general path (which checks, reports and refuses); without it every measurement takes that one
    log_times(log, kin_t)   its time stamps in a log (None: the log has none)
    send(f, log, t, r, kin) row r of the log's stream to the online filter
    apply, skip      compiled (numba): apply(t, r, d, P, x, reg, streams, out) -> (d, P) updates the
                     state and counters at its event (registers.LoopState x, LoopRegisters reg,
                     LoopOutputs out); skip(t, r, reg, streams, out) counts a sample before the first IMU sample;
                     an update passes the state's flat-foot rotations to kernel.update_rows (x.Rf: the loop
                     refuses an update that moved the flat foot's column, FilterConfig.flat_feet)

A new kind is a new module and one entry in REGISTRY; `MeasurementKinds.extended` adds one at run
time (the loop is then compiled for it in the process).
"""
from __future__ import annotations

from enum import IntEnum

from . import camera_pose, contacts, foot_force, foot_velocity, imu, kinematics, surface

_PROTOCOL = ("LABEL", "CODE", "PRIORITY", "PROPAGATES", "COUNTERS", "FLOAT_COUNTERS", "INNOVATIONS", "payload",
             "History", "log_times", "send", "apply", "skip")


class MeasurementKinds:
    """An ordered registry of kind modules (their CODE is their position): the stream enum, the order on
    equal stamps and the labels derived from it (the loop's tables of compiled functions: engine._tables)."""

    def __init__(self, modules: tuple):
        from .. import registers
        for i, m in enumerate(modules):
            missing = [name for name in _PROTOCOL if not hasattr(m, name)]
            if missing:
                raise TypeError(f"measurement kind {m.__name__}: missing {', '.join(missing)}")
            if m.CODE != i:
                raise TypeError(f"measurement kind {m.LABEL}: CODE {m.CODE}, but it is entry {i} of the registry")
            if max(len(m.COUNTERS), len(m.FLOAT_COUNTERS)) > registers.MAX_COUNTERS or \
                    len(m.INNOVATIONS) > registers.MAX_INNOVATIONS:
                raise TypeError(f"measurement kind {m.LABEL}: more counters than registers.MAX_COUNTERS / "
                                "MAX_INNOVATIONS")
        self.modules = tuple(modules)
        self.labels = tuple(m.LABEL for m in modules)
        if len(set(self.labels)) != len(self.labels):
            raise TypeError(f"measurement kinds: a label twice in {self.labels}")
        self.stream = IntEnum("Stream", [(m.LABEL.upper(), m.CODE) for m in modules], module=__name__)
        self.priority = tuple(m.PRIORITY for m in modules)

    def __len__(self) -> int:
        return len(self.modules)

    def code(self, label: str) -> int:
        """The code of a kind by its label."""
        try:
            return self.labels.index(label)
        except ValueError:
            raise KeyError(f"no measurement kind '{label}' (kinds: {', '.join(self.labels)})") from None

    def extended(self, module) -> "MeasurementKinds":
        """This registry with one more kind (its CODE must be len(self))."""
        return MeasurementKinds(self.modules + (module,))


# the registry: one line per kind, in the order of their codes
REGISTRY = MeasurementKinds((
    contacts,
    surface,
    foot_velocity,
    imu,
    kinematics,
    camera_pose,
    foot_force,
))
Stream = REGISTRY.stream
