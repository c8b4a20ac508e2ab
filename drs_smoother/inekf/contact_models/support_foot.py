"""The support-foot policy of the biped filter (one contact column, Gao & Gu's).

Contact flags are debounced: a foot counts as touched down once its flag has
been 1 for `debounce_s` without a break, and as lifted once it has been 0 for
`debounce_s`; shorter flickers are counted and ignored. At each kinematics
sample (in time order):
- a foot that touches down while the support foot is still down becomes the
  support foot through the jump d+ = d + R h_d (double support: the newest
  foot supports; with FilterConfig.touchdown_speed_m_s once its sole is still
  relative to the support sole, kinds/kinematics.py: a flag raised in swing
  is no touchdown);
- if the support foot lifts off with another foot down, or a foot touches
  down with none supporting, the column is re-initialised from the base:
  d = p + R h_p (its right-invariant error equals xi_p, so P_dd = P_pp);
- if the support foot lifts off with no other foot down (a flag dropped in
  stance, or a flight phase), it stays the support foot, held: its point
  moves with the surface, unmeasured, and when its flag returns the filter
  checks the first update against the held point (a failed check
  re-initialises it: the foot landed elsewhere; kinds/kinematics.py);
- measurements use the support foot only while its raw flag is 1.
Kinematics may be missing (NaN) for a foot out of contact (feet.csv, docs/formats.md):
an action that needs a foot's kinematics waits for a sample where they are
usable (raw flag 1 and finite values).
The schedule depends on the contact stream only, so it is computed once and
shared by every trial of a batched run.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import registers as rg
from ...numba_cache import njit
from ..stats import SupportCounts

NONE, SWITCH, REINIT = 0, 1, 2


@njit(cache=True)
def debounce_update(t, raw, stable, raw_now, since, started, hold_s):
    """One contact sample through the debouncer, in place (stable, raw_now, since: (F,) arrays; since
    NaN where no change is pending). The first sample is taken as it is; a change is confirmed at the
    first sample at least hold_s after it began; a run that ends sooner is a flicker.
    Returns the number of flickers this sample ended."""
    raw_now[:] = raw
    if not started:
        stable[:] = raw
        return 0
    flickers = 0
    for f in range(raw.shape[0]):
        pending = not np.isnan(since[f])
        if pending and raw[f] == stable[f]:
            flickers += 1
            since[f] = np.nan
        elif not pending and raw[f] != stable[f]:
            since[f] = t
        if not np.isnan(since[f]) and t >= since[f] + hold_s - 1e-12:
            stable[f] = raw[f]
            since[f] = np.nan
    return flickers


@njit(cache=True)
def support_step(cur, first, initial, down, started, use, was_down, still):
    """The support policy at one kinematics sample (module docstring), was_down updated in place.
    cur: the support foot before (-1 none); first: no sample seen yet; initial: the foot to start on
    (-1: any); down: debounced flags, started: whether any contact sample was seen; use: usable
    kinematics; still: the feet that may take support from a support foot (FilterConfig.touchdown_speed_m_s; a
    touchdown of a foot that is not still waits). Returns (foot, action, previous, measure); a foot returned that is not down is held."""
    previous, action = cur, NONE
    F = use.shape[0]
    if not started:
        return cur, NONE, previous, False
    if cur < 0:
        if initial >= 0 and first and use[initial]:
            cur, action = initial, REINIT
        else:
            for f in range(F):
                if down[f] and use[f]:
                    cur, action = f, REINIT
                    break
    else:
        new = -1
        for f in range(F):
            if down[f] and not was_down[f] and use[f] and still[f] and f != cur:
                new = f
                break
        if down[cur] and new >= 0 and use[cur]:
            cur, action = new, SWITCH
        elif down[cur] and new >= 0:
            cur, action = new, REINIT      # the old foot's kinematics are missing
        elif not down[cur]:
            found = -1
            for f in range(F):
                if down[f] and use[f]:
                    found = f
                    break
            if found >= 0:
                cur, action = found, REINIT
            # else: no foot down, the support foot is held (the module docstring)
    # a touchdown whose kinematics are missing, or (with a support foot) that is not still, stays 'new'
    for f in range(F):
        was_down[f] = down[f] and ((use[f] and (still[f] or cur < 0 or f == cur)) or was_down[f])
    return cur, action, previous, cur >= 0 and use[cur]


@dataclass(frozen=True)
class SupportStep:
    """The support policy at one kinematics sample: the support foot (-1 none) after it, the action
    (NONE / SWITCH / REINIT), the support foot before it, and whether the support foot is measured."""

    foot: int
    action: int
    previous: int
    measure: bool

    @property
    def is_event(self) -> bool:
        """A jump or a re-initialisation (the smoother makes it a keyframe)."""
        return self.action != NONE

    @staticmethod
    def skipped(n_feet: int) -> "SupportStep":
        """The step of a kinematics sample the filter skipped (before the first IMU sample)."""
        return SupportStep(-1, NONE, -1, False)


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


class Debouncer:
    """Debounced contact flags, one contact sample at a time (debounce_update)."""

    def __init__(self, n_feet: int, hold_s: float):
        self.hold_s = hold_s
        self.stable = np.zeros(n_feet, dtype=bool)
        self.raw = np.zeros(n_feet, dtype=bool)
        self._since = np.full(n_feet, np.nan)      # start time of an unconfirmed change (NaN: none)
        self.started = False
        self.flickers = 0

    def update(self, t: float, raw: np.ndarray) -> np.ndarray:
        self.flickers += debounce_update(float(t), np.asarray(raw, dtype=bool), self.stable, self.raw, self._since,
                                         self.started, self.hold_s)
        self.started = True
        return self.stable


def debounce(t: np.ndarray, flags: np.ndarray, hold_s: float) -> tuple[np.ndarray, int]:
    """Debounced flags (N, F) and the number of ignored flickers, by running a Debouncer."""
    d = Debouncer(flags.shape[1], hold_s)
    out = np.array([d.update(ti, f).copy() for ti, f in zip(t, flags)]).reshape(flags.shape)
    return out, d.flickers


def contact_at(t_kin: np.ndarray, t_contact: np.ndarray) -> np.ndarray:
    """(J,) index of the latest contact sample at or before each kinematics time (-1: none yet)."""
    return np.searchsorted(t_contact, t_kin, side="right") - 1


def usable_kinematics(t_kin: np.ndarray, t_contact: np.ndarray, flags: np.ndarray,
                      finite: np.ndarray | None) -> np.ndarray:
    """(J, F): the foot's raw contact flag is 1 at t_kin and its kinematics are finite."""
    idx = contact_at(t_kin, t_contact)
    raw = np.where(idx[:, None] >= 0, flags[np.maximum(idx, 0)], False).astype(bool)
    return raw if finite is None else raw & finite


class SupportPolicy:
    """The support foot, one kinematics sample at a time (support_step, the module docstring).

    step(down, usable): the debounced flags at the sample's time (None before any contact sample) and
    where the kinematics are usable (raw flag 1, finite); returns a SupportStep."""

    def __init__(self, n_feet: int, initial: int | None = None):
        self.cur = -1
        self.was_down = np.zeros(n_feet, dtype=bool)
        self.initial = initial
        self.first = True
        self.n_switches = self.n_reinit = 0

    def step(self, down: np.ndarray | None, usable: np.ndarray) -> SupportStep:
        started = down is not None
        down = np.zeros_like(self.was_down) if down is None else np.asarray(down, dtype=bool)
        foot, action, previous, measure = support_step(self.cur, self.first, -1 if self.initial is None else self.initial,
                                                       down, started, np.asarray(usable, dtype=bool), self.was_down,
                                                       np.ones_like(self.was_down))
        self.cur, self.first = int(foot), False
        self.n_switches += action == SWITCH
        self.n_reinit += action == REINIT
        return SupportStep(int(foot), int(action), int(previous), bool(measure))


def support_schedule(t_kin: np.ndarray, t_contact: np.ndarray, flags: np.ndarray, debounce_s: float,
                     initial: int | None = None, finite: np.ndarray | None = None) -> SupportSchedule:
    """The support foot, jumps and re-initialisations at the kinematics times t_kin, by running
    the SupportPolicy over the samples (finite: (J, F) where the kinematics are finite, None: everywhere)."""
    stable, flickers = debounce(t_contact, flags, debounce_s)
    idx = contact_at(t_kin, t_contact)
    usable = usable_kinematics(t_kin, t_contact, flags, finite)
    policy = SupportPolicy(flags.shape[1], initial)
    rows = [policy.step(stable[i] if i >= 0 else None, usable[j]) for j, i in enumerate(idx)]
    support, action, previous, measure = (np.array([getattr(r, k) for r in rows]).reshape(len(t_kin))
                                          for k in ("foot", "action", "previous", "measure"))
    return SupportSchedule(support.astype(int), action.astype(int), previous.astype(int), measure.astype(bool),
                           policy.n_switches, policy.n_reinit, flickers)


class SupportContacts:
    """Gao & Gu's single-support-foot contact model for the filter: one contact column, the support foot's, carried over a
    support switch by the jump and re-initialised from the base when it is lost (module docstring).
    Its rules run in the compiled event loop (kinds/kinematics.py); this describes its state and steps."""

    name = "support"

    def __init__(self, n_feet: int):
        self.n_feet = n_feet

    def initial_state(self, init, with_bias: bool):
        """The filter state at initialisation: one column at the base (filled at the first support)."""
        from ..config import expand_prior
        from ..state import FilterState
        bias = None if init.bias is None else init.bias.copy()
        return FilterState(init.R.copy(), init.v.copy(), init.p.copy(), init.p.copy()[:, None, :], bias,
                           expand_prior(init.P0, with_bias))

    def column_feet(self, state, registers) -> list[int]:
        """The foot of each contact column of the state (the support foot, or none)."""
        return [int(registers.si[rg.I_SUP_CUR])] if registers.si[rg.I_HAS_SUPPORT] and state.n_contacts else []

    def reported(self, state, registers) -> tuple[np.ndarray, int]:
        """(d (M, 3) of the support point, NaN without one; its foot, -1 without)."""
        si = registers.si
        if si.item(rg.I_HAS_SUPPORT):
            return state.d[:, 0], si.item(rg.I_SUP_CUR)
        return np.full((state.n_trials, 3), np.nan), -1

    def reported_covariance(self, state, n_std: int) -> np.ndarray:
        if state.n_rotations:           # the flat foot's rotation left out
            from ..state import reported_covariance
            return reported_covariance(state.P, state.d.shape[1], n_std)
        return state.P.copy()

    def recorded_step(self, outputs, j: int) -> SupportStep | None:
        """The step the loop kept for kinematics sample j (None: skipped before the first IMU sample)."""
        if outputs.st_foot[j] == -2:
            return None
        return SupportStep(int(outputs.st_foot[j]), int(outputs.st_action[j]), int(outputs.st_previous[j]),
                           bool(outputs.st_measure[j]))

    def recorded_steps(self, outputs) -> list[SupportStep | None]:
        """recorded_step of every kinematics sample, in order (one pass over the kept arrays)."""
        return [None if foot == -2 else SupportStep(foot, action, previous, measure) for foot, action, previous, measure
                in zip(outputs.st_foot.tolist(), outputs.st_action.tolist(), outputs.st_previous.tolist(),
                       outputs.st_measure.tolist())]

    def recorded_events(self, outputs, j0: int, j1: int) -> tuple[np.ndarray, np.ndarray]:
        """(skipped, event) of kinematics samples j0 .. j1 - 1: recorded_step None, and its is_event."""
        skipped = outputs.st_foot[j0:j1] == -2
        return skipped, (outputs.st_action[j0:j1] != NONE) & ~skipped

    def counts(self, registers) -> SupportCounts:
        """stats.SupportCounts of the run so far."""
        si = registers.si
        return SupportCounts(int(si[rg.I_N_SWITCH]), int(si[rg.I_N_REINIT]))
