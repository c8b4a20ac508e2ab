"""The multi-contact policy (Hartley et al.'s augmentation): one contact column per foot on the ground.

`--contacts all` (FilterConfig.contacts = "all"), beside the seed's single support
column (`support`, inekf/support.py, the biped DRS default). At each kinematics
sample, in time order:
- a foot whose debounced flag is down and whose kinematics are usable (raw flag 1,
  finite values) and that has no column gets one: d = p + R h_p, its
  right-invariant error equal to xi_p plus the kinematics noise (touchdown);
- a foot whose debounced flag is up loses its column: the column's rows and
  columns are deleted from the covariance, i.e. it is marginalised (lift-off);
- every foot with a column and usable kinematics is measured.
Columns are kept in the order they were added, so column 0 is the foot that has
been on the ground longest (it is the one reported as `d` in the estimate).
Like the support schedule it depends on the contact stream only and is shared by
every trial of a batched run.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .support import contact_at, debounce, usable_kinematics

POLICIES = ("support", "all")


@dataclass(frozen=True)
class ContactSchedule:
    """Per kinematics sample j and foot f: whether f has a column after the sample, and is measured."""

    has_column: np.ndarray   # (J, F) bool
    measure: np.ndarray      # (J, F) bool
    n_touchdowns: int
    n_liftoffs: int
    n_flickers: int

    def added(self, j: int) -> np.ndarray:
        before = self.has_column[j - 1] if j > 0 else np.zeros_like(self.has_column[0])
        return np.flatnonzero(self.has_column[j] & ~before)

    def removed(self, j: int) -> np.ndarray:
        before = self.has_column[j - 1] if j > 0 else np.zeros_like(self.has_column[0])
        return np.flatnonzero(before & ~self.has_column[j])


class ContactPolicy:
    """The feet with a column, one kinematics sample at a time: step(down, usable) -> (has_column, measure)."""

    def __init__(self, n_feet: int):
        self.has = np.zeros(n_feet, dtype=bool)
        self.n_touchdowns = self.n_liftoffs = 0

    def step(self, down: np.ndarray | None, usable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        down = np.zeros_like(self.has) if down is None else down
        has = down & (self.has | usable)
        self.n_touchdowns += int((has & ~self.has).sum())
        self.n_liftoffs += int((~has & self.has).sum())
        self.has = has
        return has.copy(), has & usable


def contact_schedule(t_kin: np.ndarray, t_contact: np.ndarray, flags: np.ndarray, debounce_s: float,
                     finite: np.ndarray | None = None) -> ContactSchedule:
    """Touchdowns, lift-offs and measured feet at the kinematics times t_kin (finite: (J, F) or None),
    by running the ContactPolicy over the samples."""
    stable, flickers = debounce(t_contact, flags, debounce_s)
    idx = contact_at(t_kin, t_contact)
    usable = usable_kinematics(t_kin, t_contact, flags, finite)
    policy = ContactPolicy(flags.shape[1])
    rows = [policy.step(stable[i] if i >= 0 else None, usable[j]) for j, i in enumerate(idx)]
    F = flags.shape[1]
    has = np.array([r[0] for r in rows], dtype=bool).reshape(len(t_kin), F)
    measure = np.array([r[1] for r in rows], dtype=bool).reshape(len(t_kin), F)
    return ContactSchedule(has, measure, policy.n_touchdowns, policy.n_liftoffs, flickers)
