"""The multi-contact policy (Hartley et al.'s augmentation): one contact column per foot on the ground.

`--contacts all` (FilterConfig.contacts = "all"), beside Gao & Gu's single support
column (`support`, contact_models/support_foot.py, the biped DRS default). At each kinematics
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

from .. import registers as rg
from ...numba_cache import njit
from ..config import POLICIES  # noqa: F401  (re-exported: the policies' names)
from ..state import reported_covariance
from ..stats import ColumnCounts
from .support_foot import SupportContacts, SupportStep, contact_at, debounce, usable_kinematics

@dataclass(frozen=True)
class ColumnsStep:
    """The multi-contact policy at one kinematics sample: which feet have a column after it (F,) and
    which are measured (F,)."""

    has_column: np.ndarray
    measure: np.ndarray

    @property
    def is_event(self) -> bool:
        """Touchdowns and lift-offs are handled inside keyframe windows: never a forced keyframe."""
        return False

    @staticmethod
    def skipped(n_feet: int) -> "ColumnsStep":
        """The step of a kinematics sample the filter skipped (before the first IMU sample)."""
        return ColumnsStep(np.zeros(n_feet, dtype=bool), np.zeros(n_feet, dtype=bool))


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


@njit(cache=True)
def columns_step(down, started, use, has_column):
    """The feet with a column after one kinematics sample, in place: has = down & (has | usable) (no
    contact sample yet: none). Returns (touchdowns, lift-offs)."""
    touchdowns = liftoffs = 0
    for f in range(has_column.shape[0]):
        has = (down[f] if started else False) and (has_column[f] or use[f])
        touchdowns += has and not has_column[f]
        liftoffs += has_column[f] and not has
        has_column[f] = has
    return touchdowns, liftoffs


class ContactPolicy:
    """The feet with a column, one kinematics sample at a time: step(down, usable) -> ColumnsStep."""

    def __init__(self, n_feet: int):
        self.has = np.zeros(n_feet, dtype=bool)
        self.n_touchdowns = self.n_liftoffs = 0

    def step(self, down: np.ndarray | None, usable: np.ndarray) -> ColumnsStep:
        usable = np.asarray(usable, dtype=bool)
        started = down is not None
        touchdowns, liftoffs = columns_step(np.zeros_like(self.has) if down is None else np.asarray(down, dtype=bool),
                                            started, usable, self.has)
        self.n_touchdowns += touchdowns
        self.n_liftoffs += liftoffs
        return ColumnsStep(self.has.copy(), self.has & usable)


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
    has = np.array([r.has_column for r in rows], dtype=bool).reshape(len(t_kin), F)
    measure = np.array([r.measure for r in rows], dtype=bool).reshape(len(t_kin), F)
    return ContactSchedule(has, measure, policy.n_touchdowns, policy.n_liftoffs, flickers)


class ColumnContacts:
    """Hartley et al.'s contact model for the filter: one contact column per foot on the ground, added at
    touchdown (d = p + R h) and marginalised at lift-off (module docstring). Columns are kept in the
    order they were added; column 0 is reported as the estimate's contact point. Its rules run in the
    compiled event loop (kinds/kinematics.py); this describes its state and steps."""

    name = "all"

    def __init__(self, n_feet: int):
        self.n_feet = n_feet

    def initial_state(self, init, with_bias: bool):
        """The filter state at initialisation: no contact column until the first touchdown."""
        from ..state import FilterState
        M = init.R.shape[0]
        bias = None if init.bias is None else init.bias.copy()
        return FilterState(init.R.copy(), init.v.copy(), init.p.copy(), np.zeros((M, 0, 3)), bias, init.P0.copy())

    def column_feet(self, state, registers) -> list[int]:
        """The foot of each contact column of the state, in column order."""
        return [int(f) for f in registers.columns[:state.n_contacts]]

    def reported(self, state, registers) -> tuple[np.ndarray, int]:
        """(d (M, 3) of the oldest column, NaN without one; its foot, -1 without)."""
        if state.n_contacts:
            return state.d[:, 0], int(registers.columns[0])
        return np.full((state.n_trials, 3), np.nan), -1

    def reported_covariance(self, state, n_std: int) -> np.ndarray:
        """(M, n_std, n_std) covariance of [R, v, p, d of column 0 (zero without columns), biases]."""
        return reported_covariance(state.P, state.n_contacts, n_std)

    def recorded_step(self, outputs, j: int) -> ColumnsStep | None:
        """The step the loop kept for kinematics sample j (None: skipped before the first IMU sample)."""
        if outputs.st_foot[j] == -2:
            return None
        return ColumnsStep(outputs.st_has[j].copy(), outputs.st_measure_f[j].copy())

    def recorded_steps(self, outputs) -> list[ColumnsStep | None]:
        """recorded_step of every kinematics sample, in order."""
        return [self.recorded_step(outputs, j) for j in range(len(outputs.st_foot))]

    def recorded_events(self, outputs, j0: int, j1: int) -> tuple[np.ndarray, np.ndarray]:
        """(skipped, event) of kinematics samples j0 .. j1 - 1: recorded_step None, and its is_event (never)."""
        return outputs.st_foot[j0:j1] == -2, np.zeros(j1 - j0, np.bool_)

    def counts(self, registers) -> ColumnCounts:
        """stats.ColumnCounts of the run so far."""
        si = registers.si
        return ColumnCounts(int(si[rg.I_N_TOUCH]), int(si[rg.I_N_LIFT]), int(si[rg.I_MAX_COLS]))


CONTACT_MODELS = {"support": SupportContacts, "all": ColumnContacts}
STEP_TYPES = {"support": SupportStep, "all": ColumnsStep}
