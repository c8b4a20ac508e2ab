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

from . import kernel

NONE, SWITCH, REINIT = 0, 1, 2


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
    """Debounced contact flags, one contact sample at a time (the same rule as `debounce`).

    A change is confirmed at the first sample at least hold_s after it began; a run that
    ends sooner is a flicker (counted, ignored). The first sample is taken as it is."""

    def __init__(self, n_feet: int, hold_s: float):
        self.hold_s = hold_s
        self.stable = np.zeros(n_feet, dtype=bool)
        self.raw = np.zeros(n_feet, dtype=bool)
        self._since = np.full(n_feet, np.nan)      # start time of an unconfirmed change (NaN: none)
        self.started = False
        self.flickers = 0

    def update(self, t: float, raw: np.ndarray) -> np.ndarray:
        raw = np.asarray(raw, dtype=bool)
        self.raw = raw.copy()
        if not self.started:
            self.stable, self.started = raw.copy(), True
            return self.stable
        pending = ~np.isnan(self._since)
        back = pending & (raw == self.stable)              # returned before confirmation: a flicker
        self.flickers += int(back.sum())
        self._since[back] = np.nan
        new = ~pending & (raw != self.stable)
        self._since[new] = t
        confirm = ~np.isnan(self._since) & (t >= self._since + self.hold_s - 1e-12)
        self.stable[confirm] = raw[confirm]
        self._since[confirm] = np.nan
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
    """The support foot, one kinematics sample at a time (see the module docstring).

    step(down, usable): the debounced flags at the sample's time and where the kinematics
    are usable (raw flag 1, finite); returns a SupportStep."""

    def __init__(self, n_feet: int, initial: int | None = None):
        self.cur = -1
        self.was_down = np.zeros(n_feet, dtype=bool)
        self.initial = initial
        self.first = True
        self.n_switches = self.n_reinit = 0

    def step(self, down: np.ndarray | None, usable: np.ndarray) -> SupportStep:
        previous, cur, action = self.cur, self.cur, NONE
        if down is None:                                      # no contact sample yet
            self.first = False
            return SupportStep(cur, NONE, previous, False)
        use = usable
        if cur < 0:
            if self.initial is not None and self.first and use[self.initial]:
                cur, action = self.initial, REINIT
            elif (down & use).any():
                cur, action = int(np.flatnonzero(down & use)[0]), REINIT
        else:
            new = np.flatnonzero(down & ~self.was_down & use)
            new = new[new != cur]
            if down[cur] and len(new) and use[cur]:
                cur, action = int(new[0]), SWITCH
            elif down[cur] and len(new):
                cur, action = int(new[0]), REINIT      # the old foot's kinematics are missing
            elif not down[cur]:
                if (down & use).any():
                    cur, action = int(np.flatnonzero(down & use)[0]), REINIT
                else:
                    cur = -1
        # a touchdown whose kinematics are missing stays 'new' until a usable sample
        self.was_down = down & (use | self.was_down)
        self.cur, self.first = cur, False
        self.n_switches += action == SWITCH
        self.n_reinit += action == REINIT
        return SupportStep(cur, action, previous, bool(cur >= 0 and use[cur]))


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
    """The seed's contact model for the filter: one contact column, the support foot's, carried over a
    support switch by the jump and re-initialised from the base when it is lost (module docstring).

    encoder_std_rad: for the jump's covariance from the joint Jacobians; S_contact (3, 3): the
    contact-point uncertainty added to a kinematics covariance."""

    name = "support"

    def __init__(self, n_feet: int, encoder_std_rad: float, S_contact: np.ndarray):
        self.policy = SupportPolicy(n_feet)
        self.encoder_std_rad, self.S_contact = encoder_std_rad, S_contact
        self.has_support = False
        self.foot = -1                       # the support foot in force

    def initial_state(self, init, with_bias: bool):
        """The filter state at initialisation: one column at the base (filled at the first support)."""
        from .config import expand_prior
        from .state import FilterState
        bias = None if init.bias is None else init.bias.copy()
        return FilterState(init.R.copy(), init.v.copy(), init.p.copy(), init.p.copy()[:, None, :], bias,
                           expand_prior(init.P0, with_bias))

    def step(self, state, down, usable, kin) -> tuple[SupportStep, list]:
        """The policy at this kinematics sample, its jump or re-initialisation applied to state;
        returns the step and the measured (column, foot) pairs."""
        step = self.policy.step(down, usable)
        foot, action, previous = step.foot, step.action, step.previous
        if action == SWITCH and self.has_support:
            h = kin.p_base_sole[foot] - kin.p_base_sole[previous]
            if kin.J_pos is not None:
                Jh = kin.J_pos[foot] - kin.J_pos[previous]
                cov_h = self.encoder_std_rad ** 2 * Jh @ Jh.T
            else:
                cov_h = kin.cov_pos[foot] + kin.cov_pos[previous]
            kernel.jump(state.R, state.d, state.P, np.ascontiguousarray(h), np.ascontiguousarray(cov_h))
        elif action == REINIT or (action == SWITCH and not self.has_support):
            kernel.reinit_contact(state.R, state.p, state.d, state.P, np.ascontiguousarray(kin.p_base_sole[foot]),
                                  np.ascontiguousarray(kin.cov_pos[foot] + self.S_contact))
            self.has_support = True
        self.has_support = self.has_support and foot >= 0
        self.foot = foot
        return step, ([(0, foot)] if step.measure and self.has_support else [])

    def column_feet(self) -> list[int]:
        """The foot of each contact column whose v~d drives it."""
        return [self.foot] if self.has_support and self.foot >= 0 else []

    def reported(self, state) -> tuple[np.ndarray, int]:
        """(d (M, 3) of the support point, NaN without one; its foot, -1 without)."""
        if self.has_support:
            return state.d[:, 0], self.foot
        return np.full((state.n_trials, 3), np.nan), -1

    def reported_covariance(self, state, n_std: int) -> np.ndarray:
        return state.P.copy()

    def counts(self) -> dict:
        return {"support_switches": self.policy.n_switches, "support_reinit": self.policy.n_reinit}
