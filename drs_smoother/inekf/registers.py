"""The compiled event loop's data layout (engine.py): the indices of its own integer and float
registers and of its configuration array, the registers' Python holder, the outputs it writes, and
the groups its functions take (LoopRegisters, LoopOutputs: numba reads named tuples as typed records).

The loop's own registers hold what every measurement kind shares (time, the held IMU sample, the
contact model, the NIS total); each kind's counters and innovation sums are rows of `counts`,
`fcounts` and `innovations`, indexed by the kind's code (kinds/: one module per kind)."""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from ..numba_cache import njit

# integer registers
(I_N_IMU, I_N_KIN, I_N_SURF, I_N_FV, I_HELD, I_HELD_ROW, I_SUP_CUR, I_SUP_FIRST, I_SUP_INITIAL, I_HAS_SUPPORT,
 I_N_SWITCH, I_N_REINIT, I_N_TOUCH, I_N_LIFT, I_MAX_COLS, I_DEB_STARTED, I_N_INTERVALS, I_FALLBACK, I_NIS_DOF,
 I_DENSITY_N, I_BASE_IMU, I_BASE_KIN, I_REANCHORED, I_SUP_HELD) = range(24)
N_INT = 24          # I_BASE_IMU, I_BASE_KIN: the output rows of the run's first IMU and kinematics samples;
#                     I_REANCHORED: the support column was re-anchored (the smoothers' next support point starts
#                     at the next accepted sample); I_SUP_HELD: the support foot is held through a dropped flag
# float registers
(F_T_CUR, F_T_IMU_LAST, F_T_IMU0, F_NOMINAL_DT, F_NIS_SUM, F_DENSITY, F_T_KIN_PREV, F_KIN_DT) = range(8)
N_FLOAT = 8         # F_T_KIN_PREV: the previous kinematics sample's time (the feet's rates); F_KIN_DT: the
#                     interval to it at the latest sample (0 at the first)
# per measurement kind: up to MAX_COUNTERS integer and float counters, MAX_INNOVATIONS innovation kinds
# (each: NIS sum, log det S sum, rows; the trials' mean)
MAX_COUNTERS, MAX_INNOVATIONS = 12, 2
# configuration (floats), with_bias etc. as flags
(C_GYRO, C_ACCEL, C_GYRO_BIAS, C_ACCEL_BIAS, C_ENCODER, C_FV_NOISE, C_SURF_STD, C_VD_FLOOR, C_CONTACT_VAR,
 C_TILT_VAR, C_DEBOUNCE, C_FV_GAP, C_SMOOTHING, C_MULTI, C_USE_ORIENT, C_USE_VD, C_LIN_MEASURED,
 C_VD_STATE, C_HOLE_GYRO, C_HOLE_ACCEL, C_CONTACT_GATE, C_REANCHOR, C_TOUCH_SPEED, C_CONTACT_PROB, C_STANCE_SPEED,
 C_SLIP_SPEED, C_SLIP_DENSITY, C_CONTACT_PRIOR, C_FORCE_ON, C_FORCE_OFF, C_FORCE_GAP, C_FLAT, C_FOOT_TURN) = range(33)
N_CONFIG = 33

# the groups the compiled functions take
LoopRegisters = namedtuple("LoopRegisters", [
    "si", "sf", "cfg", "counts", "fcounts", "innovations", "g", "u_belt", "up", "stable", "raw", "since",
    "was_down", "has_column", "columns", "intervals", "rejected", "h_prev", "h_rate", "deferred", "rate_since",
    "force", "force_t", "stance"])
LoopState = namedtuple("LoopState", ["R", "v", "p", "bias", "Rf"])     # Rf: the flat foot's (state.FilterState)
LoopOutputs = namedtuple("LoopOutputs", [
    "cov_slot", "R", "v", "p", "d", "support", "b", "P", "std_slot", "std", "kin_R", "kin_v", "kin_p",
    "st_foot", "st_action", "st_previous", "st_measure", "st_has", "st_measure_f", "st_p_contact", "ring_f", "ring_i"])


# Python hands the groups over as plain tuples (in a loop_args.LoopArgs; numba types a plain tuple of arrays
# faster than a named one); the compiled code names them again
@njit(cache=True, internal=True)
def named_state(t):
    return LoopState(t[0], t[1], t[2], t[3], t[4])


@njit(cache=True, internal=True)
def named_registers(t):
    return LoopRegisters(t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7], t[8], t[9], t[10], t[11], t[12], t[13],
                         t[14], t[15], t[16], t[17], t[18], t[19], t[20], t[21], t[22], t[23])


@njit(cache=True, internal=True)
def named_outputs(t):
    return LoopOutputs(t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7], t[8], t[9], t[10], t[11], t[12], t[13],
                       t[14], t[15], t[16], t[17], t[18], t[19], t[20], t[21])


class EngineRegisters:
    """The event loop's state besides the filter state (the module docstring): integer and float
    registers, the debouncer's per-foot flags, the contact model's per-foot arrays, the first IMU
    intervals, each foot's run of updates the contact gate rejected, each sole's previous position and smoothed rate
    in the base frame (and since when the rate runs), whether its touchdown waits for it to be still
    (kinds/kinematics.py), each foot's latest finite normal force (N) and its time (NaN before one;
    kinds/foot_force.py), and per trial the contact probability's stance variance per axis (m^2/s^2) and its
    weights' sum (stance (M, 2))."""

    FIELDS = ("si", "sf", "counts", "fcounts", "innovations", "stable", "raw", "since", "was_down", "has_column",
              "columns", "intervals", "rejected", "h_prev", "h_rate", "deferred", "rate_since", "force", "force_t",
              "stance")

    def __init__(self, si, sf, counts, fcounts, innovations, stable, raw, since, was_down, has_column, columns,
                 intervals, rejected, h_prev, h_rate, deferred, rate_since, force, force_t, stance):
        self.si, self.sf, self.counts, self.fcounts, self.innovations = si, sf, counts, fcounts, innovations
        self.stable, self.raw, self.since = stable, raw, since
        self.was_down, self.has_column, self.columns, self.intervals = was_down, has_column, columns, intervals
        self.rejected, self.h_prev, self.h_rate, self.deferred = rejected, h_prev, h_rate, deferred
        self.rate_since, self.force, self.force_t, self.stance = rate_since, force, force_t, stance

    @classmethod
    def start(cls, n_feet: int, t0: float, n_kinds: int, n_trials: int = 1) -> "EngineRegisters":
        si = np.zeros(N_INT, np.int64)
        si[I_SUP_CUR], si[I_SUP_FIRST], si[I_SUP_INITIAL], si[I_DENSITY_N] = -1, 1, -1, -1
        sf = np.zeros(N_FLOAT)
        sf[F_T_CUR], sf[F_T_IMU_LAST], sf[F_T_IMU0], sf[F_T_KIN_PREV] = t0, np.nan, t0, np.nan
        F = n_feet
        return cls(si, sf, np.zeros((n_kinds, MAX_COUNTERS), np.int64), np.zeros((n_kinds, MAX_COUNTERS)),
                   np.zeros((n_kinds, MAX_INNOVATIONS, 3)), np.zeros(F, np.bool_), np.zeros(F, np.bool_),
                   np.full(F, np.nan), np.zeros(F, np.bool_), np.zeros(F, np.bool_), np.zeros(F, np.int64),
                   np.zeros(50), np.zeros(F, np.int64), np.full((F, 3), np.nan), np.full((F, 3), np.nan),
                   np.zeros(F, np.bool_), np.full(F, np.nan), np.full(F, np.nan), np.full(F, np.nan),
                   np.zeros((n_trials, 2)))

    def copy(self) -> "EngineRegisters":
        return EngineRegisters(*(getattr(self, k).copy() for k in self.FIELDS))

    def loop(self, cfg, g, u_belt, up) -> tuple:
        """The registers as the compiled loop takes them (LoopRegisters' fields), with the run's configuration."""
        return (self.si, self.sf, cfg, self.counts, self.fcounts, self.innovations, g, u_belt, up,
                             self.stable, self.raw, self.since, self.was_down, self.has_column, self.columns,
                             self.intervals, self.rejected, self.h_prev, self.h_rate, self.deferred,
                             self.rate_since, self.force, self.force_t, self.stance)


def engine_config(config, noise: dict, use_orientation: bool, n_feet: int) -> np.ndarray:
    """The filter settings and noise values (config.FilterConfig, resolved noise) as the loop reads them."""
    c = np.zeros(N_CONFIG)
    c[C_GYRO], c[C_ACCEL] = noise["gyro"], noise["accel"]
    c[C_GYRO_BIAS], c[C_ACCEL_BIAS] = noise["gyro_bias"], noise["accel_bias"]
    c[C_ENCODER], c[C_FV_NOISE], c[C_SURF_STD] = noise["encoder"], noise["foot_velocity"], noise["surface_orientation"]
    c[C_VD_FLOOR], c[C_CONTACT_VAR] = noise["contact"], config.contact_std_m ** 2
    c[C_TILT_VAR], c[C_DEBOUNCE] = config.sole_tilt_std_rad ** 2, config.debounce_s
    c[C_FV_GAP], c[C_SMOOTHING] = config.foot_velocity_max_gap_s, config.surface_smoothing_s
    c[C_MULTI], c[C_USE_ORIENT] = config.contacts == "all", use_orientation
    c[C_USE_VD], c[C_LIN_MEASURED] = config.variant != "static-contact", config.linearize_vd == "measured"
    c[C_VD_STATE] = config.vd_model == "state"
    c[C_HOLE_GYRO], c[C_HOLE_ACCEL] = config.imu_hole_gyro_std_rad_s, config.imu_hole_accel_std_m_s2
    c[C_CONTACT_GATE] = config.contact_gate_nis if config.contact_gate_nis is not None else 0.0
    c[C_REANCHOR] = config.contact_gate_reanchor
    c[C_TOUCH_SPEED] = config.touchdown_speed_m_s if config.touchdown_speed_m_s is not None else 0.0
    c[C_CONTACT_PROB] = config.contact_probability
    c[C_STANCE_SPEED], c[C_SLIP_SPEED] = config.stance_speed_std_m_s, config.slip_speed_std_m_s
    c[C_SLIP_DENSITY], c[C_CONTACT_PRIOR] = config.slip_density_m_s_sqrt_hz, config.contact_prior
    c[C_FORCE_GAP] = config.foot_force_max_gap_s
    c[C_FLAT], c[C_FOOT_TURN] = config.flat_feet, config.foot_turn_std_rad_sqrt_s
    if config.contact_force_on_n is not None:          # else 0: no force thresholds (the prior alone)
        c[C_FORCE_ON], c[C_FORCE_OFF] = config.contact_force_on_n, config.contact_force_off_n
    return c


# the ring's rows (FilterOutputs' ring_f, ring_i): floats [R 9, v 3, p 3, bias 6, d 3 per column, P n x n], ints [kinematics
# row, n, columns, flat-foot rotations, where P starts in the floats, the integer registers, the contact columns' feet]
RING_R, RING_V, RING_P, RING_B, RING_D = 0, 9, 12, 15, 21
RING_J, RING_N, RING_K, RING_NF, RING_COV, RING_SI = 0, 1, 2, 3, 4, 5


def ring_widths(n_feet: int) -> tuple[int, int, int]:
    """(floats, ints per ring row, where P starts in the floats): room for a contact column per foot, or the support
    foot's and a flat foot's."""
    max_columns = n_feet + 1
    n_max = 9 + 3 * max_columns + 6
    return RING_D + 3 * max_columns + n_max * n_max, RING_SI + N_INT + n_feet, RING_D + 3 * max_columns


def ring_row_bytes(n_feet: int) -> int:
    """The memory of one ring row."""
    n_f, n_i, _ = ring_widths(n_feet)
    return 8 * (n_f + n_i)


class FilterOutputs:
    """What the loop keeps of a run: the state after every IMU sample (N rows; the reported covariance
    every cov_every-th, its world-frame std every std_every-th), and with at_kinematics the state and the contact model's step after every
    kinematics sample (J rows; the measured contacts' probability with FilterConfig.contact_probability, else 1),
    for M trials. ring > 0: also trial 0's whole state (every contact column, the biases, the full covariance; a flat
    foot's rotation only counted) and the integer and contact-column registers (the contact model reads its columns'
    feet from them), after each of the latest `ring` kinematics samples (row j in slot j % ring; ring_state reads one
    back), for a caller that stops the run to copy some of them."""

    def __init__(self, N: int, J: int, M: int, with_bias: bool, cov_every: int, at_kinematics: bool, n_feet: int,
                 std_every: int = 1, ring: int = 0):
        n_std = 12 + (6 if with_bias else 0)           # [R, v, p, d of the reported column (, biases)]
        self.R = np.empty((M, N, 3, 3))
        self.v, self.p, self.d = np.empty((M, N, 3)), np.empty((M, N, 3)), np.empty((M, N, 3))
        self.b = np.empty((M, N, 6)) if with_bias else None
        self.b_array = self.b if with_bias else np.empty((M, N, 0))     # as the loop takes it
        self.cov_idx = np.arange(0, N, max(1, cov_every))
        self.P = np.empty((M, len(self.cov_idx), n_std, n_std))
        self.cov_slot = np.full(N, -1, np.int64)
        self.cov_slot[self.cov_idx] = np.arange(len(self.cov_idx))
        self.std_idx = np.arange(0, N, max(1, std_every))       # world-frame std (state.world_std)
        self.std = np.empty((M, len(self.std_idx), n_std))
        self.std_slot = np.full(N, -1, np.int64)
        self.std_slot[self.std_idx] = np.arange(len(self.std_idx))
        self.support = np.full(N, -1, np.int64)
        self.at_kinematics = at_kinematics
        self.kin_R, self.kin_v, self.kin_p = (np.full((M, J, 3, 3), np.nan), np.full((M, J, 3), np.nan),
                                              np.full((M, J, 3), np.nan)) if at_kinematics else (
            np.empty((M, 1, 3, 3)), np.empty((M, 1, 3)), np.empty((M, 1, 3)))
        self.st_foot = np.full(J, -2, np.int64)      # the contact model's steps are always kept
        self.st_action, self.st_previous = np.zeros(J, np.int64), np.zeros(J, np.int64)
        self.st_measure = np.zeros(J, np.bool_)
        self.st_has, self.st_measure_f = np.zeros((J, n_feet), np.bool_), np.zeros((J, n_feet), np.bool_)
        self.st_p_contact = np.ones((J, n_feet))    # the measured contacts' probability (contact_probability)
        n_f, n_i, cov_at = ring_widths(n_feet)
        self.ring_f = np.zeros((ring, n_f))
        self.ring_i = np.full((ring, n_i), -1, np.int64)
        self.ring_i[:, RING_COV] = cov_at
        self._loop: tuple | None = None

    def ring_state(self, j: int):
        """(the FilterState of trial 0 after kinematics row j (a flat foot's rotation not kept: NaN), its integer
        registers, its contact columns' feet register) from the ring; None when the ring no longer (or never) held
        row j."""
        from .state import FilterState
        L = self.ring_i.shape[0]
        if L == 0 or self.ring_i[j % L, RING_J] != j:
            return None
        fi, ii = self.ring_f[j % L], self.ring_i[j % L]
        n, K = int(ii[RING_N]), int(ii[RING_K])
        c0 = int(ii[RING_COV])
        st = FilterState(fi[RING_R:RING_V].reshape(1, 3, 3).copy(), fi[RING_V:RING_P].reshape(1, 3).copy(),
                         fi[RING_P:RING_B].reshape(1, 3).copy(), fi[RING_D:RING_D + 3 * K].reshape(1, K, 3).copy(),
                         fi[RING_B:RING_D].reshape(1, 6).copy() if self.b is not None else None,
                         fi[c0:c0 + n * n].reshape(1, n, n).copy(), np.full((1, int(ii[RING_NF]), 3, 3), np.nan))
        return st, ii[RING_SI:RING_SI + N_INT].copy(), ii[RING_SI + N_INT:].copy()

    def loop(self) -> tuple:
        """The outputs as the compiled loop takes them (LoopOutputs' fields; built once: the arrays are never
        replaced)."""
        if self._loop is None:
            self._loop = self._grouped()
        return self._loop

    def _grouped(self) -> tuple:
        return (self.cov_slot, self.R, self.v, self.p, self.d, self.support, self.b_array, self.P,
                           self.std_slot, self.std, self.kin_R, self.kin_v, self.kin_p, self.st_foot, self.st_action,
                           self.st_previous, self.st_measure, self.st_has, self.st_measure_f, self.st_p_contact,
                           self.ring_f, self.ring_i)
