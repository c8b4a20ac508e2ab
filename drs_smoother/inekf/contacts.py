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


def contact_schedule(t_kin: np.ndarray, t_contact: np.ndarray, flags: np.ndarray, debounce_s: float,
                     finite: np.ndarray | None = None) -> ContactSchedule:
    """Touchdowns, lift-offs and measured feet at the kinematics times t_kin (finite: (J, F) or None)."""
    stable, flickers = debounce(t_contact, flags, debounce_s)
    idx = contact_at(t_kin, t_contact)
    down = np.where(idx[:, None] >= 0, stable[np.maximum(idx, 0)], False)
    usable = usable_kinematics(t_kin, t_contact, flags, finite)
    has = np.zeros_like(down)
    prev = np.zeros(flags.shape[1], dtype=bool)
    for j in range(len(t_kin)):
        has[j] = down[j] & (prev | usable[j])
        prev = has[j]
    grown = has & ~np.vstack([np.zeros_like(has[:1]), has[:-1]])
    shrunk = ~has & np.vstack([np.zeros_like(has[:1]), has[:-1]])
    return ContactSchedule(has, has & usable, int(grown.sum()), int(shrunk.sum()), flickers)
