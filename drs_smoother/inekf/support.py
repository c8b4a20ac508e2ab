"""The support-foot policy of the biped filter (one contact column, the seed's).

Contact flags are debounced: a foot counts as touched down once its flag has
been 1 for `debounce_s` without a break, and as lifted once it has been 0 for
`debounce_s`; shorter flickers are counted and ignored. At each kinematics
sample (in time order):
- a foot that touches down while the support foot is still down becomes the
  support foot through the jump d+ = d + R h_d (double support: the newest
  foot supports);
- if the support foot lifts off with another foot down, or a foot touches
  down with none supporting, the column is re-initialised from the base:
  d = p + R h_p (its right-invariant error equals xi_p, so P_dd = P_pp);
- measurements use the support foot only while its raw flag is 1.
Kinematics may be missing (NaN) for a foot out of contact (feet.csv, log-format.md):
an action that needs a foot's kinematics waits for a sample where they are
usable (raw flag 1 and finite values).
The schedule depends on the contact stream only, so it is computed once and
shared by every trial of a batched run.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NONE, SWITCH, REINIT = 0, 1, 2


@dataclass(frozen=True)
class SupportSchedule:
    """Per kinematics sample: support foot (-1 none), action, and whether to measure."""

    support: np.ndarray   # (J,) int
    action: np.ndarray    # (J,) NONE / SWITCH / REINIT
    previous: np.ndarray  # (J,) support foot before the action (-1 none)
    measure: np.ndarray   # (J,) bool
    n_switches: int
    n_reinit: int
    n_flickers: int


def debounce(t: np.ndarray, flags: np.ndarray, hold_s: float) -> tuple[np.ndarray, int]:
    """Debounced flags (N, F) and the number of ignored flickers (runs shorter than hold_s).

    A change is confirmed hold_s after it began; a run that ends sooner is a flicker."""
    out = flags.astype(bool).copy()
    flickers = 0
    for f in range(flags.shape[1]):
        x = out[:, f].copy()
        edges = np.flatnonzero(np.diff(x.astype(int)) != 0) + 1
        state = bool(x[0])
        for s, e in zip(edges, np.append(edges[1:], len(x))):
            run_on = bool(x[s])
            if run_on == state:
                out[s:e, f] = state
                continue
            t_end = t[e] if e < len(x) else np.inf
            if t_end - t[s] < hold_s:
                flickers += 1
                out[s:e, f] = state
            else:
                c = min(int(np.searchsorted(t, t[s] + hold_s - 1e-12)), e)
                out[s:c, f] = state
                out[c:e, f] = run_on
                state = run_on
    return out, flickers


def contact_at(t_kin: np.ndarray, t_contact: np.ndarray) -> np.ndarray:
    """(J,) index of the latest contact sample at or before each kinematics time (-1: none yet)."""
    return np.searchsorted(t_contact, t_kin, side="right") - 1


def usable_kinematics(t_kin: np.ndarray, t_contact: np.ndarray, flags: np.ndarray,
                      finite: np.ndarray | None) -> np.ndarray:
    """(J, F): the foot's raw contact flag is 1 at t_kin and its kinematics are finite."""
    idx = contact_at(t_kin, t_contact)
    raw = np.where(idx[:, None] >= 0, flags[np.maximum(idx, 0)], False).astype(bool)
    return raw if finite is None else raw & finite


def support_schedule(t_kin: np.ndarray, t_contact: np.ndarray, flags: np.ndarray, debounce_s: float,
                     initial: int | None = None, finite: np.ndarray | None = None) -> SupportSchedule:
    """The support foot, jumps and re-initialisations at the kinematics times t_kin.

    finite: (J, F) where the kinematics are finite (None: everywhere)."""
    stable, flickers = debounce(t_contact, flags, debounce_s)
    idx = contact_at(t_kin, t_contact)
    J = len(t_kin)
    usable = usable_kinematics(t_kin, t_contact, flags, finite)
    ok = np.ones(flags.shape[1], dtype=bool) if finite is None else None
    support = np.full(J, -1)
    action = np.zeros(J, dtype=int)
    previous = np.full(J, -1)
    measure = np.zeros(J, dtype=bool)
    cur = -1
    was_down = np.zeros(flags.shape[1], dtype=bool)
    for j in range(J):
        previous[j] = cur
        if idx[j] < 0:
            support[j] = cur
            continue
        down = stable[idx[j]]
        use = usable[j] if ok is None else ok
        if cur < 0:
            if initial is not None and j == 0 and use[initial]:
                cur = initial
                action[j] = REINIT
            elif (down & use).any():
                cur = int(np.flatnonzero(down & use)[0])
                action[j] = REINIT
        else:
            new = np.flatnonzero(down & ~was_down & use)
            new = new[new != cur]
            if down[cur] and len(new) and use[cur]:
                cur, action[j] = int(new[0]), SWITCH
            elif down[cur] and len(new):
                cur, action[j] = int(new[0]), REINIT      # the old foot's kinematics are missing
            elif not down[cur]:
                if (down & use).any():
                    cur, action[j] = int(np.flatnonzero(down & use)[0]), REINIT
                else:
                    cur = -1
        # a touchdown whose kinematics are missing stays 'new' until a usable sample
        was_down = down & (use | was_down)
        support[j] = cur
        measure[j] = cur >= 0 and bool(usable[j, cur])
    return SupportSchedule(support, action, previous, measure, int((action == SWITCH).sum()),
                           int((action == REINIT).sum()), flickers)
