"""Contact flags from the feet's normal forces (foot_force.csv) when a log has no contacts.csv: a Schmitt
trigger per foot, contact made once the force has stayed above `on_n` for `dwell_s`, broken once it has
stayed below `off_n` for `dwell_s`. The thresholds come from the robot's weight on its standing phase (the
median of the summed normal forces over the first STANDING_S), ON_SHARE and OFF_SHARE of it rounded to
the newton (the thresholds said are the ones used), unless
metadata.json's "contact_force" gives them: {"on_n": N, "off_n": N, "dwell_s": s}."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .errors import LogFormatError
from .streams import ContactStream, FootForceStream

STANDING_S = 1.0
ON_SHARE, OFF_SHARE = 0.45, 0.36      # of the weight: 150 N and 120 N on the 333 N iCub (its papers' thresholds)
DWELL_S = 0.01


@dataclass(frozen=True)
class ForceTrigger:
    """The trigger's thresholds (N), dwell (s) and where they came from (the weight W in N, or metadata)."""

    on_n: float
    off_n: float
    dwell_s: float
    weight_n: float | None             # None: the thresholds were given
    source: str = "foot_force.csv"     # the file of the normal forces (foot_wrench.csv: its force z)

    def describe(self) -> str:
        how = (f"{ON_SHARE:g} and {OFF_SHARE:g} of the weight {self.weight_n:.0f} N (the summed normal forces' "
               f"median over the first {STANDING_S:g} s; metadata.json \"contact_force\" sets them)"
               if self.weight_n is not None else "metadata.json's \"contact_force\"")
        return (f"contacts from {self.source}: made above {self.on_n:.0f} N, broken below {self.off_n:.0f} N, "
                f"{1e3 * self.dwell_s:g} ms dwell ({how})")


def force_trigger(force: FootForceStream, given: dict | None = None) -> ForceTrigger:
    """The trigger for these forces: metadata.json's "contact_force" (given) or the standing weight's shares."""
    if given is not None:
        try:
            on, off = float(given["on_n"]), float(given["off_n"])
            dwell = float(given.get("dwell_s", DWELL_S))
        except (KeyError, TypeError, ValueError):
            raise LogFormatError("metadata.json: 'contact_force' must be {\"on_n\": N, \"off_n\": N[, \"dwell_s\": s]}"
                                 ) from None
        if not (np.isfinite([on, off, dwell]).all() and on > off >= 0 and dwell >= 0):
            raise LogFormatError(f"metadata.json: 'contact_force': on_n > off_n >= 0 and dwell_s >= 0 expected, got "
                                 f"{on:g}, {off:g}, {dwell:g}")
        return ForceTrigger(on, off, dwell, None)
    t = force.t
    if len(t) == 0:
        raise LogFormatError("foot_force.csv: no rows: no contact flags can be made from it")
    first = t <= t[0] + STANDING_S
    weight = float(np.median(np.nansum(force.force_n[first], axis=1)))
    if not weight > 0:
        raise LogFormatError(f"foot_force.csv: the summed normal forces over the first {STANDING_S:g} s have median "
                             f"{weight:g} N: no standing weight to set the contact thresholds (metadata.json "
                             "\"contact_force\" sets them)")
    return ForceTrigger(float(round(ON_SHARE * weight)), float(round(OFF_SHARE * weight)), DWELL_S, weight)


def flags_from_forces(force: FootForceStream, given: dict | None = None,
                      source: str = "foot_force.csv") -> tuple[ContactStream, ForceTrigger]:
    """The contact flags of a log without contacts.csv and the trigger that made them (force_trigger's; source:
    the file the normal forces came from, as describe() says it)."""
    trigger = replace(force_trigger(force, given), source=source)
    return contacts_from_forces(force, trigger), trigger


def contacts_from_forces(force: FootForceStream, trigger: ForceTrigger) -> ContactStream:
    """The flags at foot_force.csv's stamps (a missing force holds the foot's state)."""
    t, f = force.t, force.force_n
    N, F = f.shape
    flags = np.zeros((N, F), bool)
    times = t.tolist()
    for k in range(F):
        above, below = (f[:, k] > trigger.on_n).tolist(), (f[:, k] < trigger.off_n).tolist()   # (NaN: neither)
        state = bool(f[0, k] > trigger.off_n)   # standing at the start: in contact (a missing force: out)
        since = None                            # when the force first crossed towards the other state
        column = [False] * N
        for i in range(N):
            if not (below[i] if state else above[i]):
                since = None
            else:
                since = times[i] if since is None else since
                if times[i] - since >= trigger.dwell_s:
                    state, since = not state, None
            column[i] = state
        flags[:, k] = column
    return ContactStream(t.copy(), flags)
