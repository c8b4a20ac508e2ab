"""Leg kinematics: each foot's sole position (and normal, rotation) in the base frame, from the joints through the
robot model or given directly (feet.csv), with their covariances.

At each sample the contact model takes its step (contact_models/: the single support foot with its
jump, or one column per foot on the ground), the contact gate checks the measured columns, with the
contact probability a doubted column's point gets a slip's process noise (contact_models/contact_probability.py),
then every measured column is updated with the sole position and, in the proposed variant, the
sole/surface-normal alignment (kernel.contact_update); with the flat foot the support sole's rotation too, the
normal alignment then on it, and its rotation taken from the base at each new support (kernel.reset_rotation). The state after the sample, the contact model's step and
the contacts' probability are recorded (row n_kinematics)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...errors import DrsError
from .validation import FLOAT64
from ...numba_cache import njit
from .. import kernel
from ..contact_models.columns import columns_step
from ..contact_models.support_foot import REINIT, SWITCH, support_step
from ..contact_models import contact_probability as cp
from ...chain import kept_work, sole_measurements_rows
from ..inputs import joint_kinematics
from ..histories import (Growing, KeptBundle, foot_velocity_at, smoothed_normal, surface_values,
                         surface_velocity_field)
from ..borrowed import borrowed_field
from ..front import admitted, release
from ..registers import (C_CONTACT_GATE, C_CONTACT_PRIOR, C_CONTACT_PROB, C_CONTACT_VAR, C_ENCODER, C_FORCE_GAP,
                         C_FORCE_OFF, C_FORCE_ON, C_FV_GAP, C_MULTI, C_REANCHOR, C_SLIP_DENSITY, C_SLIP_SPEED,
                         C_SMOOTHING, C_STANCE_SPEED, C_SURF_STD, C_TILT_VAR, C_TOUCH_SPEED, C_USE_ORIENT, C_USE_VD,
                         C_VD_STATE, F_KIN_DT, F_T_KIN_PREV, I_BASE_KIN, I_DEB_STARTED,
                         I_HAS_SUPPORT, I_HELD, I_HELD_ROW, I_MAX_COLS, I_N_FV, I_N_KIN, I_N_LIFT, I_N_REINIT,
                         I_N_SURF, I_N_SWITCH, I_N_TOUCH, I_REANCHORED, I_SUP_CUR, I_SUP_FIRST, I_SUP_HELD,
                         I_SUP_INITIAL, N_INT, RING_B, RING_D, RING_J, RING_K, RING_N, RING_NF, RING_P, RING_R,
                         RING_COV, RING_SI, RING_V)
from . import foot_velocity, imu, surface
from .counting import count_innovations

LABEL = "kinematics"
CODE = 4
PRIORITY = 2
PROPAGATES = True
COUNTERS = ("kinematics_before_imu", "kinematics_missing", "updates_position", "updates_orientation",
            "orientation_before_surface", "contacts_rejected", "contacts_suspect", "contacts_reanchored",
            "contacts_held", "contacts_landed_elsewhere", "touchdowns_deferred", "contacts_doubted")
FLOAT_COUNTERS = ()
INNOVATIONS = ("kinematics position", "sole orientation")
(N_BEFORE, N_MISSING, N_POSITION, N_ORIENTATION, N_ORIENTATION_BEFORE, N_REJECTED, N_SUSPECT, N_REANCHORED, N_HELD,
 N_LANDED_ELSEWHERE, N_DEFERRED, N_DOUBTED) = range(12)
# an applied position update whose NIS (3 rows) exceeds this is counted as suspect (a slip or a false contact
# the gate, when off, let through): chi-square(3) exceeds it with probability 1e-8
SUSPECT_NIS = 40.0
TOUCH_TAU_S = 0.02          # the soles' rates (touchdown speed, contact probability) smoothed over this time constant
RATE_SETTLED_S = 3 * TOUCH_TAU_S    # a sole's rate is evidence of a slip once it has run this long


@dataclass(frozen=True)
class KinematicsSample:
    """One kinematics reading, base (IMU) frame, per foot f."""

    p_base_sole: np.ndarray            # (F, 3) sole positions (NaN rows: foot without kinematics)
    n_base_sole: np.ndarray | None     # (F, 3) sole normals bR_f e3
    cov_pos: np.ndarray                # (F, 3, 3)
    cov_rot: np.ndarray | None         # (F, 3, 3)
    J_pos: np.ndarray | None           # (F, 3, nq) for the jump's covariance
    R_base_sole: np.ndarray | None = None   # (F, 3, 3) sole rotations bR_f (the flat foot)

    @property
    def finite(self) -> np.ndarray:
        return np.isfinite(self.p_base_sole).all(axis=-1)

    def copy(self) -> "KinematicsSample":
        """The sample with copies of its arrays."""
        return KinematicsSample(*(None if a is None else a.copy() for a in (
            self.p_base_sole, self.n_base_sole, self.cov_pos, self.cov_rot, self.J_pos, self.R_base_sole)))


@njit(cache=True)
def _not_covariance(p, cov):
    """The first foot with a finite position whose cov (F, 3, 3) has a non-finite entry or a negative variance
    (-1: none)."""
    for f in range(p.shape[0]):
        if not (np.isfinite(p[f, 0]) and np.isfinite(p[f, 1]) and np.isfinite(p[f, 2])):
            continue
        for i in range(3):
            if not cov[f, i, i] >= 0.0:
                return f
            for j in range(3):
                if not np.isfinite(cov[f, i, j]):
                    return f
    return -1


def _plain(sample: KinematicsSample, F: int, flat: bool) -> bool:
    """Whether the sample's arrays are float64 NumPy arrays of its feet's shapes (the streaming calls' usual
    argument: checked by _not_covariance, used as it is; without the flat foot, whose rotations are checked in
    NumPy)."""
    if sample.p_base_sole is None or sample.cov_pos is None:
        return False
    for a, shape in ((sample.p_base_sole, (F, 3)), (sample.n_base_sole, (F, 3)), (sample.cov_pos, (F, 3, 3)),
                     (sample.cov_rot, (F, 3, 3)), (sample.R_base_sole, (F, 3, 3)), (sample.J_pos, None)):
        if a is not None and (type(a) is not np.ndarray or not (a.dtype is FLOAT64 or a.dtype == FLOAT64) or
                              (shape and a.shape != shape)):
            return False
    return not flat and (sample.J_pos is None or (sample.J_pos.ndim == 3 and sample.J_pos.shape[:2] == (F, 3)))


def payload(f, sample: KinematicsSample) -> KinematicsSample:
    """The sample checked against the feet and the variant (as float arrays; the streaming filter copies a
    buffered one, online._owned, and appends its values)."""
    if f.use_orientation and sample.n_base_sole is None:
        raise DrsError("add_kinematics: the proposed variant needs sole orientations (n_base_sole; add_feet: "
                       "quat_base_sole_wxyz); use the position-only variant")
    if _plain(sample, f.F, f.config.flat_feet):
        bad = _not_covariance(sample.p_base_sole, sample.cov_pos)
        name = "cov_pos"
        if bad < 0 and sample.cov_rot is not None:
            bad, name = _not_covariance(sample.p_base_sole, sample.cov_rot), "cov_rot"
        if bad < 0:                     # (the rotations kept with the flat foot only)
            return sample if sample.R_base_sole is None else KinematicsSample(
                sample.p_base_sole, sample.n_base_sole, sample.cov_pos, sample.cov_rot, sample.J_pos)
        raise DrsError(f"add_kinematics: {name} of foot {f.setup.foot_names[bad]}: not a covariance (a "
                       f"non-finite or negative variance) where its position is given")
    if f.config.flat_feet and (sample.R_base_sole is None or sample.cov_rot is None):
        raise DrsError("add_kinematics: FilterConfig.flat_feet needs the soles' rotations and their covariance "
                       "(R_base_sole, cov_rot; add_feet: quat_base_sole_wxyz)")
    F = f.F
    for name in ("p_base_sole", "cov_pos"):
        if getattr(sample, name) is None:
            raise DrsError(f"add_kinematics: {name}: missing (None): a sample needs the soles' positions and their "
                           "covariance")
    for name, shape in (("p_base_sole", (F, 3)), ("n_base_sole", (F, 3)), ("cov_pos", (F, 3, 3)),
                        ("cov_rot", (F, 3, 3)), ("R_base_sole", (F, 3, 3))):
        a = getattr(sample, name)
        if a is not None and np.shape(a) != shape:
            raise DrsError(f"add_kinematics: {name}: expected shape {shape} (feet "
                           f"{', '.join(f.setup.foot_names)}), got {np.shape(a)}")
    at = np.isfinite(np.asarray(sample.p_base_sole, float)).all(axis=-1)       # the feet with kinematics
    for name in ("cov_pos", "cov_rot"):
        c = getattr(sample, name)
        if c is None:
            continue
        c = np.asarray(c, float)
        ok = np.isfinite(c).all(axis=(-2, -1)) & (np.diagonal(c, axis1=-2, axis2=-1) >= 0).all(axis=-1)
        bad = np.flatnonzero(at & ~ok)
        if len(bad):
            raise DrsError(f"add_kinematics: {name} of foot {f.setup.foot_names[bad[0]]}: not a covariance (a "
                           f"non-finite or negative variance) where its position is given")
    rot = None
    if f.config.flat_feet:              # (unused without the flat foot: not kept)
        rot = np.array(sample.R_base_sole, dtype=float)
        err = np.abs(np.swapaxes(rot, -1, -2) @ rot - np.eye(3)).max(axis=(-2, -1))
        det = np.linalg.det(np.where(np.isfinite(rot), rot, 0.0))
        bad = np.flatnonzero(at & ~((err < 1e-6) & (det > 0)))          # (det < 0: a reflection)
        if len(bad):
            raise DrsError(f"add_kinematics: R_base_sole of foot {f.setup.foot_names[bad[0]]}: not a rotation "
                           f"(|R^T R - I| = {err[bad[0]]:.3g}, det {det[bad[0]]:.3g}) where its position is given")
    return KinematicsSample(*(None if a is None else np.array(a, dtype=float) for a in (
        sample.p_base_sole, sample.n_base_sole, sample.cov_pos, sample.cov_rot, sample.J_pos)), rot)


@njit(cache=True)
def sole_measurements_kept(Q, row0, kept):
    """chain.sole_measurements_rows with its lasting arrays in one Bundle (loop_args), kept.arrays: the chain's
    arrays and var_q (robot.chain_arrays' order), the buffers p, n, cov_pos, cov_rot, J_pos, R_base_sole, then
    chain.kept_work's (numba unboxes 20 arrays passed one by one, and counts references to each, in about 1 us).
    The arrays are borrowed: the History's Bundle holds them."""
    a = borrowed_field(kept, "arrays")
    sole_measurements_rows(Q, a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11], row0, a[12],
                           a[13], a[14], a[15], a[16], a[17], a[18], a[19])


ALL_PRESENT = (True, True, True, True)        # a joints reading's sample: normals, cov_rot, J_pos, R_base_sole


def joints_at_once(f, front, t, q) -> bool:
    """add_joints' at-once path (front.py): a float64 array (nq,) (C-contiguous, writeable: the compiled call's
    argument type) through the robot model into the batch's rows and released, in one compiled call; False: not
    taken (the general path checks, appends and reports)."""
    h = f.histories[CODE]
    robot = f.robot
    # (h.q: joints readings left to stage, the rows then in order only through the general path)
    if robot is None or type(q) is not np.ndarray or not (q.dtype is FLOAT64 or q.dtype == FLOAT64) or \
            q.shape != (robot.nq,) or (h.q is not None and h.q.n) or not _c_arrays(q):
        return False
    n = h.p.n
    if h.present != ALL_PRESENT or h.J.buffer.shape[1:] != (h.F, 3, q.shape[0]):
        return False                    # (a batch of other samples, or its first reading: the general path begins it)
    out = (h.p, h.n, h.cov_pos, h.cov_rot, h.J, h.rot)
    call, kept, key = front.call(_joints_at_once_kept, out, n, h.chain_and_work)
    if not call(key, (kept, n, float(t), q)):
        return False
    for g in out:
        g.n = n + 1
    h._last, h._last_q, h._last_row = None, None, n         # (last: read from the buffers when asked)
    return True


@njit(cache=True, internal=True)
def _joints_at_once_kept(kept, n, t, q) -> bool:
    """Row n of the batch's buffers <- the kinematics of the joints reading q at t (chain.sole_measurements_rows;
    kept.arrays: the front's shared arrays, the chain's arrays and var_q, chain.kept_work's, then the buffers p, n,
    cov_pos, cov_rot, J_pos, R_base_sole), released (front.release); False, nothing written: q not finite, or not
    released at once."""
    a = borrowed_field(kept, "arrays")
    for i in range(q.shape[0]):
        if not math.isfinite(q[i]):
            return False
    if not admitted(a[:5], t, PRIORITY):
        return False
    c = a[5:]
    sole_measurements_rows(q.reshape((1, q.shape[0])), c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9],
                           c[10], c[11], n, c[14], c[15], c[16], c[17], c[18], c[19], c[12], c[13])
    release(a[:5], t, PRIORITY, CODE, n)
    return True


def _c_arrays(*arrays) -> bool:
    """Whether every array is C-contiguous, writeable and aligned (the compiled at-once calls' argument types)."""
    for a in arrays:
        flags = a.flags
        if not (flags.c_contiguous and flags.writeable and flags.aligned):
            return False
    return True


def at_once(f, front, t, sample) -> bool:
    """add_kinematics' at-once path (front.py): a sample of float64 arrays (payload's fast check, _plain; without
    the flat foot) checked, appended and released in one compiled call; False: not taken (the general path checks,
    appends and reports)."""
    if type(sample) is not KinematicsSample or not _plain(sample, f.F, f.config.flat_feet):
        return False
    p, nb, cp, cr, J = sample.p_base_sole, sample.n_base_sole, sample.cov_pos, sample.cov_rot, sample.J_pos
    present = (nb is not None, cr is not None, J is not None, False)      # (R_base_sole: kept with the flat foot only)
    if (f.use_orientation and nb is None) or not _c_arrays(p, cp, *(a for a in (nb, cr, J) if a is not None)):
        return False
    h = f.histories[CODE]
    if h.q is not None and h.q.n:                   # (joints readings left to stage: rows in order)
        return False
    n = h.p.n
    if present != h.present or (J is not None and J.shape != h.J.buffer.shape[1:]):
        return False                    # (a batch of other samples, or the first of their kind: the general path)
    if J is None:
        J_rows, J_sample = h.no_J, h.no_J_sample
    else:
        J_rows, J_sample = h.J, J
    out = (h.p, h.n, h.cov_pos, h.cov_rot, J_rows)
    call, kept, key = front.call(_sample_at_once_kept, out, n)
    if not call(key, (kept, n, float(t), p, p if nb is None else nb, cp, cp if cr is None else cr, J_sample,
                      present[0], present[1], present[2])):
        return False
    h.p.n = h.cov_pos.n = n + 1                         # (the rows it has: as History.append counts them)
    if present[0]:
        h.n.n = n + 1
    if present[1]:
        h.cov_rot.n = n + 1
    if present[2]:
        h.J.n = n + 1
    h._last, h._last_q, h._last_row = None, None, n         # (last: read from the buffers when asked)
    return True


@njit(cache=True, internal=True)
def _sample_at_once_kept(kept, n, t, p, nb, cp, cr, J, has_n, has_r, has_J) -> bool:
    """Row n of the batch's buffers (kept.arrays: the front's shared arrays, then p, n, cov_pos, cov_rot, J_pos) <- a
    sample at t (nb, cr, J: unused without has_n, has_r, has_J), released (front.release); False, nothing written: a
    covariance is not one where its foot has a position (_not_covariance), or the sample is not released at once."""
    if _not_covariance(p, cp) >= 0 or (has_r and _not_covariance(p, cr) >= 0):
        return False
    a = borrowed_field(kept, "arrays")
    if not admitted(a[:5], t, PRIORITY):
        return False
    c = a[5:]
    c[0][n] = p
    c[2][n] = cp
    if has_n:
        c[1][n] = nb
    if has_r:
        c[3][n] = cr
    if has_J:
        c[4][n] = J
    release(a[:5], t, PRIORITY, CODE, n)
    return True


class History:
    """The kinematics samples of the current batch of released events, stacked as the loop reads them
    (a log: one window of rows at a time, `use_rows`)."""

    per_batch = True

    def __init__(self, f):
        self.F = F = f.F
        self.p, self.cov_pos = Growing((F, 3), 16), Growing((F, 3, 3), 16)
        self.n, self.cov_rot = Growing((F, 3), 16), Growing((F, 3, 3), 16)
        self.rot = Growing((F, 3, 3), 16)
        self.J: Growing | None = None
        # (the at-once path's stand-ins for a sample without J_pos: a buffer and a sample of no joints, unused)
        self.no_J, self.no_J_sample = Growing((F, 3, 0), 16), np.zeros((F, 3, 0))
        self.present = (False, False, False, False)     # n_base_sole, cov_rot, J_pos, R_base_sole of the batch's
        self._last: KinematicsSample | None = None  # the latest sample appended (None: of the latest joints, _last_q)
        self._last_q = self._last_row = None        # (the latest joints reading; its staged row)
        self._rows = None                           # a log's window (use_rows)
        self.robot, self.encoder_std_rad = f.robot, f.noise.get("encoder", 0.0)
        self._chain = () if f.robot is None else (*f.robot.chain_arrays(), float(self.encoder_std_rad) ** 2)
        # (the chain's arrays and var_q, then chain.kept_work's: the compiled chain kinematics' lasting arguments)
        self._work = () if f.robot is None else kept_work(len(self._chain[0]), F, f.robot.nq)
        self.chain_and_work = (*self._chain, *self._work)
        self.q: Growing | None = None               # joints readings whose kinematics are not computed yet
        self._chain_call = KeptBundle(sole_measurements_kept)      # (stage's)

    @property
    def last(self) -> KinematicsSample | None:
        """The latest sample appended (of joints: their kinematics when asked, from the buffers once staged)."""
        if self._last is None and self._last_row is not None:
            r = self._last_row
            has_n, has_r, has_J, has_R = self.present
            self._last = KinematicsSample(self.p.buffer[r].copy(), self.n.buffer[r].copy() if has_n else None,
                                          self.cov_pos.buffer[r].copy(),
                                          self.cov_rot.buffer[r].copy() if has_r else None,
                                          self.J.buffer[r].copy() if has_J else None,
                                          self.rot.buffer[r].copy() if has_R else None)
        elif self._last is None and self._last_q is not None:
            self._last = KinematicsSample(*joint_kinematics(self.robot, self._last_q, self.encoder_std_rad))
        return self._last

    def append_joints(self, q: np.ndarray) -> int:
        """A joints reading (nq,) through the robot model: its kinematics are computed with the batch's other
        readings, in one compiled call (stage), before the loop reads them; returns its row."""
        if self.p.n == 0 and (self.q is None or self.q.n == 0):
            self._begin_batch((True, True, True, True), (self.F, 3, len(q)))
        elif self.present != (True, True, True, True):
            self._mixed((True, True, True, True))
        elif self.J.buffer.shape[1:] != (self.F, 3, len(q)):
            raise DrsError(f"kinematics: J_pos of {self.J.buffer.shape[-1]} joints and a joints reading of {len(q)} "
                           "in one batch")
        if self.q is None:
            self.q = Growing((len(q),), 16)
        self.q.append(q)
        self._last, self._last_q, self._last_row = None, q, None
        return self.p.n + self.q.n - 1

    def stage(self) -> None:
        """The pending joints readings' kinematics (sole_measurements_kept) into the batch's rows."""
        if self.q is None or self.q.n == 0:
            return
        k, n = self.q.n, self.p.n
        self.q.n = 0
        out = (self.p, self.n, self.cov_pos, self.cov_rot, self.J, self.rot)
        kept, key = self._chain_call.bundle(out, n + k, self._chain, self._work)
        self._chain_call.call(key, (self.q.buffer[:k], n, kept))
        for g in out:
            g.n = n + k
        if self._last is None and self._last_q is not None:
            self._last_row = n + k - 1              # (the latest sample: last reads it from the buffers)

    def _begin_batch(self, present: tuple, J_shape: tuple | None) -> None:
        if present != self.present:
            Growing.epoch += 1          # arrays() changes with it
        self.present = present
        if present[2] and (self.J is None or self.J.buffer.shape[1:] != J_shape):
            self.J = Growing(J_shape, 16)

    def _mixed(self, present: tuple):
        name = ("n_base_sole", "cov_rot", "J_pos", "R_base_sole")[[a != b for a, b in zip(present, self.present)].index(True)]
        raise DrsError(f"kinematics: {name} given for some samples and not for others")

    def append(self, t: float, sample: KinematicsSample) -> int:
        self.stage()                    # (the joints readings before it first: rows in order)
        present = (sample.n_base_sole is not None, sample.cov_rot is not None, sample.J_pos is not None,
                   sample.R_base_sole is not None)
        if self.p.n == 0:
            self._begin_batch(present, None if sample.J_pos is None else sample.J_pos.shape)
        elif present != self.present:
            self._mixed(present)
        elif present[2] and np.shape(sample.J_pos) != self.J.buffer.shape[1:]:
            raise DrsError(f"kinematics: J_pos of shape {np.shape(sample.J_pos)} in a batch of "
                           f"{self.J.buffer.shape[1:]} (another joint count)")
        self.p.append(sample.p_base_sole)
        self.cov_pos.append(sample.cov_pos)
        if present[0]:
            self.n.append(sample.n_base_sole)
        if present[1]:
            self.cov_rot.append(sample.cov_rot)
        if present[2]:
            self.J.append(sample.J_pos)
        if present[3]:
            self.rot.append(sample.R_base_sole)
        self._last, self._last_q, self._last_row = None, None, self.p.n - 1     # (last: a copy when asked)
        return self.p.n - 1

    def begin_log(self, log, kin) -> None:
        return              # a log's kinematics go window by window (use_rows)

    def use_rows(self, kin) -> None:
        """A log's rows (inputs.Kinematics.rows) as the arrays of the next loop calls (None: the batch's again)."""
        self._rows = None if kin is None else rows_arrays(kin, self.F)
        Growing.epoch += 1

    def arrays(self):
        """(p, n, cov_pos, cov_rot, J_pos, has_n, has_J, R_base_sole, has_R): the whole buffers (the loop reads
        the batch's rows), zeros where the samples have none."""
        if self._rows is not None:
            return self._rows
        cap, F = len(self.p.buffer), self.F
        has_n, has_r, has_J, has_R = self.present      # (an empty batch's: the previous one's, unread)
        return (self.p.buffer, self.n.buffer if has_n else _zeros((cap, F, 3)), self.cov_pos.buffer,
                self.cov_rot.buffer if has_r else _zeros((cap, F, 3, 3)),
                self.J.buffer if has_J else _zeros((cap, F, 3, 0)), has_n, has_J,
                self.rot.buffer if has_R else _zeros((cap, F, 3, 3)), has_R)

    def clear(self) -> None:
        if self.p.n or (self.q is not None and self.q.n):     # (rows appended in this batch: all of them at 0 else)
            for g in (self.p, self.cov_pos, self.n, self.cov_rot, self.rot, self.J, self.q):
                if g is not None:
                    g.n = 0


_ZEROS: dict = {}


def _zeros(shape: tuple) -> np.ndarray:
    """An array of zeros (the loop's stand-in for an input a stream does not have; never written), cached
    for the small batches of the streaming calls."""
    if shape[0] > 256:
        return np.zeros(shape)
    if shape not in _ZEROS:
        _ZEROS[shape] = np.zeros(shape)
    return _ZEROS[shape]


def rows_arrays(kin, F: int):
    """inputs.Kinematics as the loop reads it: (p, n, cov_pos, cov_rot, J_pos, has_n, has_J, R_base_sole, has_R),
    zeros where it has none."""
    J = len(kin.p_base_sole)
    return (kin.p_base_sole, kin.n_base_sole if kin.n_base_sole is not None else _zeros((J, F, 3)), kin.cov_pos,
            kin.cov_rot if kin.cov_rot is not None else _zeros((J, F, 3, 3)),
            kin.J_pos if kin.J_pos is not None else _zeros((J, F, 3, 0)),
            kin.n_base_sole is not None, kin.J_pos is not None,
            kin.R_base_sole if kin.R_base_sole is not None else _zeros((J, F, 3, 3)), kin.R_base_sole is not None)


def sample_of(kin, j: int) -> KinematicsSample:
    """Row j of an inputs.Kinematics as a KinematicsSample."""
    return KinematicsSample(kin.p_base_sole[j], None if kin.n_base_sole is None else kin.n_base_sole[j],
                            kin.cov_pos[j], None if kin.cov_rot is None else kin.cov_rot[j],
                            None if kin.J_pos is None else kin.J_pos[j],
                            None if kin.R_base_sole is None else kin.R_base_sole[j])


def log_times(log, kin_t):
    return kin_t


def send(f, log, t, r, kin) -> None:
    """Row r of the precomputed `kin`, or (kin None) the joints / feet reading, computed online."""
    if kin is not None:
        f.add_kinematics(t, sample_of(kin, r))
    elif log.joints is not None:
        f.add_joints(t, log.joints.q[r])
    else:
        q = log.feet.quat_base_sole_wxyz
        f.add_feet(t, log.feet.p_base_sole[r], None if q is None else q[r])


@njit(cache=True, internal=True)
def skip(t, r, reg, streams, out):
    """A sample before the first IMU sample: counted, its step recorded as skipped (-2)."""
    si = reg.si
    reg.counts[CODE, N_BEFORE] += 1
    if si[I_N_KIN] - si[I_BASE_KIN] < out.st_foot.shape[0]:
        out.st_foot[si[I_N_KIN] - si[I_BASE_KIN]] = -2
        out.st_p_contact[si[I_N_KIN] - si[I_BASE_KIN], :] = 1.0
    si[I_N_KIN] += 1


@njit(cache=True, internal=True)
def plane_basis_of(n):
    """(3, 2) orthonormal basis of the plane normal to one unit vector n (3,): b1 = n x e (e = e_x, or e_y where n is
    near e_x) normalised, b2 = n x b1 (in scalars: one array made; it runs at every kinematics sample)."""
    if abs(n[0]) < 0.9:
        b0, b1, b2 = 0.0, n[2], -n[1]                # n x e_x
    else:
        b0, b1, b2 = -n[2], 0.0, n[0]                # n x e_y
    norm = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    b0, b1, b2 = b0 / norm, b1 / norm, b2 / norm
    B = np.empty((3, 2))
    B[0, 0], B[1, 0], B[2, 0] = b0, b1, b2
    B[0, 1], B[1, 1], B[2, 1] = n[1] * b2 - n[2] * b1, n[2] * b0 - n[0] * b2, n[0] * b1 - n[1] * b0
    return B


@njit(cache=True, internal=True, inline="always")
def _add_contact_var(cov, cfg):
    """cov (3, 3) += the contact point's own variance (FilterConfig.contact_std_m^2) on the diagonal, in place."""
    for i in range(3):
        cov[i, i] += cfg[C_CONTACT_VAR]


@njit(cache=True, internal=True)
def _with_contact_var(cov, cfg):
    """cov (3, 3) + the contact point's own variance on the diagonal (_add_contact_var)."""
    out = cov.copy()
    _add_contact_var(out, cfg)
    return out


@njit(cache=True, internal=True, inline="always")
def apply(t, r, d, P, x, reg, streams, out):
    R, v, p, bias = x.R, x.v, x.p, x.bias
    si, cfg, counts = reg.si, reg.cfg, reg.counts
    kin_p, kin_n, kin_cp, kin_cr, kin_J = (streams[CODE][0], streams[CODE][1], streams[CODE][2], streams[CODE][3],
                                           streams[CODE][4])
    has_J = streams[CODE][6]
    deb_stable, deb_raw, has_col, columns = reg.stable, reg.raw, reg.has_column, reg.columns
    F = deb_stable.shape[0]
    multi = cfg[C_MULTI] != 0.0
    j_out = si[I_N_KIN] - si[I_BASE_KIN]
    if j_out < out.st_p_contact.shape[0]:
        out.st_p_contact[j_out, :] = 1.0        # (reused rows of the streaming calls' outputs)
    flags = np.empty((3, F), np.bool_)      # finite, use, down (one allocation: this runs at every sample)
    finite = flags[0]
    finite[:] = True
    for f in range(F):
        for c in range(3):
            if not np.isfinite(kin_p[r, f, c]):
                finite[f] = False
        if not finite[f]:
            counts[CODE, N_MISSING] += 1
    if cfg[C_TOUCH_SPEED] > 0.0 or cfg[C_CONTACT_PROB] != 0.0:
        _sole_rates(t, r, reg, streams, finite)
    started = si[I_DEB_STARTED] != 0
    use = flags[1]
    use[:] = False
    if started:
        for f in range(F):
            use[f] = deb_raw[f] and finite[f]
    down = flags[2]
    down[:] = deb_stable
    measured = np.empty((2, F), np.int64)
    meas_cols, meas_feet = measured[0], measured[1]
    L = 0
    if multi:
        K = d.shape[1]
        touchdowns, liftoffs = columns_step(down, started, use, has_col)
        si[I_N_TOUCH] += touchdowns
        si[I_N_LIFT] += liftoffs
        for f in range(F):
            if not has_col[f]:
                reg.rejected[f] = 0     # the contact gate's runs end with the contact
        # lift-offs, then touchdowns (columns keep the order they were added in)
        k = np.int64(0)             # (not the literal 0: numba would compile remove_contact for it too)
        while k < K:
            if not has_col[columns[k]]:
                d, P = kernel.remove_contact(d, P, k)
                for j in range(k, K - 1):
                    columns[j] = columns[j + 1]
                K -= 1
            else:
                k += 1
        for f in range(F):
            if has_col[f]:
                present = False
                for j in range(K):
                    if columns[j] == f:
                        present = True
                if not present:
                    d, P = kernel.add_contact(R, p, d, P, kin_p[r, f].copy(), _with_contact_var(kin_cp[r, f], cfg))
                    columns[K] = f
                    K += 1
        si[I_MAX_COLS] = max(si[I_MAX_COLS], K)
        for k in range(K):
            if has_col[columns[k]] and use[columns[k]]:
                meas_cols[L], meas_feet[L] = k, columns[k]
                L += 1
        j = si[I_N_KIN] - si[I_BASE_KIN]
        if j < out.st_has.shape[0]:
            out.st_foot[j] = -1
            for f in range(F):
                out.st_has[j, f] = has_col[f]
                out.st_measure_f[j, f] = has_col[f] and use[f]
    else:
        still = _still_feet(r, reg, streams, finite)
        for f in range(F):          # touchdowns waiting for the sole to be still, counted once each
            waiting = down[f] and use[f] and not still[f] and not reg.was_down[f] and f != si[I_SUP_CUR]
            if waiting and not reg.deferred[f]:
                counts[CODE, N_DEFERRED] += 1
            reg.deferred[f] = waiting
        foot, action, previous, measure = support_step(si[I_SUP_CUR], si[I_SUP_FIRST] != 0, si[I_SUP_INITIAL],
                                                       down, started, use, reg.was_down, still)
        si[I_SUP_CUR], si[I_SUP_FIRST] = foot, 0
        si[I_N_SWITCH] += action == SWITCH
        si[I_N_REINIT] += action == REINIT
        if action != 0:
            reg.rejected[:] = 0         # a new support point: the contact gate's runs start again
        if action == SWITCH and si[I_HAS_SUPPORT]:
            hd = kin_p[r, foot] - kin_p[r, previous]
            if has_J:
                Jh = kin_J[r, foot] - kin_J[r, previous]
                cov_h = cfg[C_ENCODER] ** 2 * kernel.small_matmul_t(Jh, Jh)
            else:
                cov_h = kin_cp[r, foot] + kin_cp[r, previous]
            kernel.jump(R, d, P, hd, cov_h)
        elif action == REINIT or (action == SWITCH and not si[I_HAS_SUPPORT]):
            kernel.reinit_contact(R, p, d, P, kin_p[r, foot].copy(), _with_contact_var(kin_cp[r, foot], cfg))
            si[I_HAS_SUPPORT] = 1
        if action != 0:
            _reset_flat_foot(r, foot, d, P, x, reg, streams)
        si[I_HAS_SUPPORT] = 1 if (si[I_HAS_SUPPORT] and foot >= 0) else 0
        if measure and si[I_HAS_SUPPORT]:
            meas_cols[0], meas_feet[0] = 0, foot
            L = 1
        j = si[I_N_KIN] - si[I_BASE_KIN]
        if j < out.st_foot.shape[0]:
            out.st_foot[j], out.st_action[j], out.st_previous[j], out.st_measure[j] = foot, action, previous, measure
        # held (support_step): the support foot's flag dropped with no other foot down; its first update when
        # the flag returns is checked (_gate)
        if action != 0:
            si[I_SUP_HELD] = 0
        elif foot >= 0 and not down[foot] and not use[foot] and not si[I_SUP_HELD]:
            counts[CODE, N_HELD] += 1
            si[I_SUP_HELD] = 1
    resume = not multi and si[I_SUP_HELD] != 0
    if L > 0 and (cfg[C_CONTACT_GATE] > 0.0 or resume):
        L = _gate(r, d, P, x, reg, streams, out, meas_cols, meas_feet, L, multi, resume)
    if L > 0 and cfg[C_CONTACT_PROB] != 0.0:
        _doubt(t, r, P, x, reg, streams, out, meas_cols, meas_feet, L)
    if L > 0:
        d, P = _update(t, r, d, P, x, reg, streams, meas_cols[:L].copy(), meas_feet[:L])
    j = si[I_N_KIN] - si[I_BASE_KIN]
    if j < out.kin_R.shape[1]:                  # the states at the kinematics samples are kept
        out.kin_R[:, j], out.kin_v[:, j], out.kin_p[:, j] = R, v, p
    if out.ring_i.shape[0] > 0:
        keep_in_ring(j, d, P, R, v, p, bias, x.Rf.shape[1], si, columns, out.ring_f, out.ring_i)
    si[I_N_KIN] += 1
    return d, P


@njit(cache=True, internal=True)
def keep_in_ring(j, d, P, R, v, p, bias, n_rotations, si, columns, ring_f, ring_i):
    """Trial 0's whole state after kinematics row j, with the registers the contact model reads, into slot j % L
    of the ring (registers.FilterOutputs.ring_state reads it back)."""
    fi, ii = ring_f[j % ring_f.shape[0]], ring_i[j % ring_i.shape[0]]
    n, K = P.shape[1], d.shape[1]
    ii[RING_J], ii[RING_N], ii[RING_K], ii[RING_NF] = j, n, K, n_rotations
    ii[RING_SI:RING_SI + N_INT] = si
    ii[RING_SI + N_INT:] = columns
    for a in range(3):
        for b in range(3):
            fi[RING_R + 3 * a + b] = R[0, a, b]
        fi[RING_V + a], fi[RING_P + a] = v[0, a], p[0, a]
    for a in range(bias.shape[1]):
        fi[RING_B + a] = bias[0, a]
    for k in range(K):
        for a in range(3):
            fi[RING_D + 3 * k + a] = d[0, k, a]
    p0 = ii[RING_COV]
    for a in range(n):
        for b in range(n):
            fi[p0 + n * a + b] = P[0, a, b]


@njit(cache=True, internal=True)
def _sole_rates(t, r, reg, streams, finite):
    """Each sole's rate in the base frame (reg.h_rate), its position differences smoothed over TOUCH_TAU_S (NaN
    after a sample without kinematics: it starts again, at reg.rate_since), and sf[F_KIN_DT], the interval since
    the previous kinematics sample (0 at the first)."""
    sf = reg.sf
    kin_p = streams[CODE][0]
    h_prev, h_rate = reg.h_prev, reg.h_rate
    dt = t - sf[F_T_KIN_PREV]
    sf[F_KIN_DT] = dt if dt > 0.0 else 0.0
    for f in range(finite.shape[0]):
        if not finite[f]:
            h_rate[f, :] = np.nan
            h_prev[f, :] = np.nan
            continue
        if np.isfinite(h_prev[f, 0]) and dt > 0.0:
            fresh = np.isnan(h_rate[f, 0])
            if fresh:
                reg.rate_since[f] = t
            a = dt / (dt + TOUCH_TAU_S)
            for c in range(3):
                rate = (kin_p[r, f, c] - h_prev[f, c]) / dt
                h_rate[f, c] = rate if fresh else h_rate[f, c] + a * (rate - h_rate[f, c])
        h_prev[f] = kin_p[r, f]
    sf[F_T_KIN_PREV] = t


@njit(cache=True, internal=True)
def _still_feet(r, reg, streams, finite):
    """(F,) the feet that may take support from the support foot (support_step's still): with C_TOUCH_SPEED
    > 0, those whose sole moves slower than it relative to the support sole, |h_rate_f - h_rate_s + w x (h_f -
    h_s)| (base frame; h_rate: the soles' rates, _sole_rates, w: the held gyro sample; the surface's rotation
    between the two points neglected, w_s x step length: a few cm/s)."""
    si, cfg = reg.si, reg.cfg
    kin_p = streams[CODE][0]
    h_rate = reg.h_rate
    F = finite.shape[0]
    still = np.ones(F, np.bool_)
    if cfg[C_TOUCH_SPEED] <= 0.0:
        return still
    s = si[I_SUP_CUR]
    if s < 0 or not finite[s] or np.isnan(h_rate[s, 0]):
        return still
    w = streams[imu.CODE][0][si[I_HELD_ROW]] if si[I_HELD] else np.zeros(3)
    for f in range(F):
        if f == s or not finite[f] or np.isnan(h_rate[f, 0]):
            continue
        dh = kin_p[r, f] - kin_p[r, s]
        u0 = h_rate[f, 0] - h_rate[s, 0] + w[1] * dh[2] - w[2] * dh[1]
        u1 = h_rate[f, 1] - h_rate[s, 1] + w[2] * dh[0] - w[0] * dh[2]
        u2 = h_rate[f, 2] - h_rate[s, 2] + w[0] * dh[1] - w[1] * dh[0]
        still[f] = u0 * u0 + u1 * u1 + u2 * u2 <= cfg[C_TOUCH_SPEED] ** 2
    return still


@njit(cache=True, internal=True)
def _reference_velocity(t, f, reg, streams):
    """(3, 4) [v0 | W]: the velocity v0 + W x of the surface's material point at x under foot f, as the
    propagation takes v~d (engine._propagate): with vd_model "state" the surface's first-order twist and a fresh
    foot_velocity.csv sample carried to t with the surface's motion since it, with "input" the held twist or the
    sample itself; zero before any surface sample and in the static-contact variant."""
    si, cfg = reg.si, reg.cfg
    if cfg[C_USE_VD] == 0.0 or si[I_N_SURF] == 0:
        return np.zeros((3, 4))
    state = cfg[C_VD_STATE] != 0.0
    surf = streams[surface.CODE]
    n = si[I_N_SURF]
    out = surface_velocity_field(surf[0], surf[1], surf[2], surf[3], surf[4], n, t, reg.u_belt, state)
    fv = streams[foot_velocity.CODE]
    i, valid = foot_velocity_at(fv[0], si[I_N_FV], t, cfg[C_FV_GAP])
    if valid:
        if state:                   # v_i + s(t) - s(t_i): the field's change since the sample added to it
            out -= surface_velocity_field(surf[0], surf[1], surf[2], surf[3], surf[4], n, fv[0][i], reg.u_belt, state)
            out[:, 0] += fv[1][i, f]
        else:
            out[:, :] = 0.0
            out[:, 0] = fv[1][i, f]
    return out


@njit(cache=True, internal=True)
def _doubt(t, r, P, x, reg, streams, out, meas_cols, meas_feet, L):
    """FilterConfig.contact_probability: each measured column's contact probability (contact_probability.py),
    its point's process noise raised by (1 - p) slip_density^2 dt per axis (world; dt since the previous
    sample), in place, and each trial's running stance variance (reg.stance) updated once per sample with its
    measured feet's mean. No evidence (p = 1) until the sole's rate has run RATE_SETTLED_S. The outputs'
    st_p_contact: the trials' mean per foot; below cp.DOUBTED counted."""
    cfg, sf, si = reg.cfg, reg.sf, reg.si
    j = si[I_N_KIN] - si[I_BASE_KIN]
    var_slip, density2, dt = cfg[C_SLIP_SPEED] ** 2, cfg[C_SLIP_DENSITY] ** 2, sf[F_KIN_DT]
    floor = cfg[C_STANCE_SPEED] ** 2
    h_all = streams[CODE][0]
    gyro = streams[imu.CODE][0][si[I_HELD_ROW]] if si[I_HELD] else np.zeros(3)
    M = P.shape[0]
    stance = reg.stance
    p_sum_m, kin_sum_m, n_feet = np.zeros(M), np.zeros(M), 0     # this sample's, per trial, over its feet
    for l in range(L):
        k, f = meas_cols[l], meas_feet[l]
        if np.isnan(reg.h_rate[f, 0]) or t - reg.rate_since[f] < RATE_SETTLED_S:
            continue                        # a fresh rate (one raw difference): no evidence of a slip
        force = reg.force[f] if t - reg.force_t[f] <= cfg[C_FORCE_GAP] else np.nan
        prior = cp.prior_of_force(force, cfg[C_FORCE_ON], cfg[C_FORCE_OFF], cfg[C_CONTACT_PRIOR])
        v_ref = _reference_velocity(t, f, reg, streams)
        o = 9 + 3 * k
        p_mean = 0.0
        for m in range(M):
            var_kin = max(floor, stance[m, 0]) if stance[m, 1] > 0.0 else floor
            w = gyro - x.bias[m, :3] if x.bias.shape[1] == 6 else gyro
            speed_sq = cp.sole_speed_sq(x.R[m], x.v[m], x.p[m], w, h_all[r, f], reg.h_rate[f], v_ref)
            var_v = (P[m, 3, 3] + P[m, 4, 4] + P[m, 5, 5]) / 3.0
            pc = cp.probability(speed_sq, var_kin + var_v, var_slip, prior)
            for i in range(3):
                P[m, o + i, o + i] += (1.0 - pc) * density2 * dt
            p_sum_m[m] += pc
            kin_sum_m[m] += speed_sq / 3.0 - var_v          # the kinematic part, per axis (clamped on reading)
            p_mean += pc / M
        n_feet += 1
        if j < out.st_p_contact.shape[0]:
            out.st_p_contact[j, f] = p_mean
        if p_mean < cp.DOUBTED:
            reg.counts[CODE, N_DOUBTED] += 1
    if n_feet > 0:
        for m in range(M):                  # the running stance variance, weighted by the probability
            p_m = p_sum_m[m] / n_feet
            stance[m, 1] += p_m
            a = p_m * cp.stance_weight(dt, stance[m, 1])
            stance[m, 0] += a * (kin_sum_m[m] / n_feet - stance[m, 0])


@njit(cache=True, internal=True, inline="always")
def _gate(r, d, P, x, reg, streams, out, meas_cols, meas_feet, L, multi, resume):
    """The consistency check of the measured columns' position updates (a slip or a false contact); returns how
    many are kept (meas_cols, meas_feet compacted in place).
    - The contact gate (cfg C_CONTACT_GATE > 0): an update whose NIS exceeds it is not applied; after C_REANCHOR
      rejections of a foot in a row, or at once over SUSPECT_NIS (not a chance excursion), the column is
      re-anchored from the kinematics (a slip), and from then until the foot's contact ends at every rejection.
    - resume (the support foot held through a dropped flag measured again): the held point is checked once,
      against the gate or SUSPECT_NIS; over it the foot landed elsewhere and the column is re-initialised.
    For the smoothers (the recorded steps): a rejected sample is not measured, and the first one accepted after
    a re-anchoring starts a new support point (no foot motion across the slip)."""
    R, p = x.R, x.p
    si, cfg, counts, rejected = reg.si, reg.cfg, reg.counts, reg.rejected
    kin_p, kin_cp = streams[CODE][0], streams[CODE][2]
    gate = cfg[C_CONTACT_GATE]
    kept = 0
    for l in range(L):
        f = meas_feet[l]
        cov = _with_contact_var(kin_cp[r, f], cfg)
        h = kin_p[r, f].copy()
        nis = kernel.position_nis(R, p, d, P, meas_cols[l], h, cov)
        if resume:
            _reset_flat_foot(r, f, d, P, x, reg, streams)   # held in the air: it may have turned there
        if resume and nis > (gate if gate > 0.0 else SUSPECT_NIS):
            kernel.reinit_column(R, p, d, P, meas_cols[l], h, cov)
            counts[CODE, N_LANDED_ELSEWHERE] += 1
            si[I_REANCHORED] = 1
        elif gate > 0.0 and nis > gate:
            counts[CODE, N_REJECTED] += 1
            rejected[f] += 1
            if rejected[f] >= cfg[C_REANCHOR] or nis > SUSPECT_NIS:
                kernel.reinit_column(R, p, d, P, meas_cols[l], h, cov)
                _reset_flat_foot(r, f, d, P, x, reg, streams)
                counts[CODE, N_REANCHORED] += 1
                rejected[f] = max(rejected[f], cfg[C_REANCHOR])     # slipping: until its contact ends
                si[I_REANCHORED] = 1
        else:
            if rejected[f] < cfg[C_REANCHOR]:
                rejected[f] = 0
            meas_cols[kept], meas_feet[kept] = meas_cols[l], f
            kept += 1
    if resume:
        si[I_SUP_HELD] = 0
    if not multi:
        j = si[I_N_KIN] - si[I_BASE_KIN]
        if j < out.st_action.shape[0]:
            if kept == 0:
                out.st_measure[j] = False
            elif si[I_REANCHORED]:
                out.st_action[j] = REINIT
        if kept > 0:
            si[I_REANCHORED] = 0
    return kept


@njit(cache=True, internal=True)
def _reset_flat_foot(r, foot, d, P, x, reg, streams):
    """The flat foot's rotation taken from the base and foot's kinematics at a new support point (a switch, a
    re-initialisation, a re-anchoring, a held support's return), in place; nothing without the flat foot."""
    if x.Rf.shape[1] == 0:
        return
    kin_cr, kin_R = streams[CODE][3], streams[CODE][7]
    kernel.reset_rotation(x.R, x.Rf, P, d.shape[1] - 1, kin_R[r, foot].copy(), kin_cr[r, foot].copy(),
                          reg.cfg[C_TILT_VAR])


@njit(cache=True, internal=True, inline="always")
def _update(t, r, d, P, x, reg, streams, cols, feet):
    """The stacked update of the measured columns cols (their feet): sole positions, and with the
    sole orientation the normal alignment against the surface's (smoothed for the linearisation); with the flat
    foot the sole's rotation, the normal alignment on it (kernel.contact_update)."""
    si, cfg, counts = reg.si, reg.cfg, reg.counts
    kin_p, kin_n, kin_cp, kin_cr = streams[CODE][0], streams[CODE][1], streams[CODE][2], streams[CODE][3]
    has_n = streams[CODE][5]
    surf = streams[surface.CODE]
    L = len(cols)
    use_orientation = cfg[C_USE_ORIENT] != 0.0 and has_n and si[I_N_SURF] > 0
    if cfg[C_USE_ORIENT] != 0.0 and not use_orientation:
        counts[CODE, N_ORIENTATION_BEFORE] += 1
    flat = x.Rf.shape[1] > 0
    work = np.zeros(33 * L + 3)         # hp, cp, nb, cr, rb, n_s in one allocation (this runs at every sample)
    hp = work[0:3 * L].reshape((L, 3))
    cp = work[3 * L:12 * L].reshape((L, 3, 3))
    nb = work[12 * L:15 * L].reshape((L, 3))
    cr = work[15 * L:24 * L].reshape((L, 3, 3))
    rb = work[24 * L:33 * L].reshape((L, 3, 3))
    n_s = work[33 * L:]
    for l in range(L):
        hp[l] = kin_p[r, feet[l]]
        cp[l] = kin_cp[r, feet[l]]
        _add_contact_var(cp[l], cfg)
        if use_orientation:
            nb[l] = kin_n[r, feet[l]]
        if use_orientation or flat:
            cr[l] = kin_cr[r, feet[l]]
        if flat:
            rb[l] = streams[CODE][7][r, feet[l]]
    if use_orientation:
        R_s = surface_values(surf[0], surf[1], surf[2], surf[3], surf[4], si[I_N_SURF], t, False)[0]
        for c in range(3):
            n_s[c] = R_s[c][2]
        n_lin = smoothed_normal(surf[0], surf[5], si[I_N_SURF], t, cfg[C_SMOOTHING], cfg[C_SURF_STD], reg.up)
        B = plane_basis_of(n_lin)
        counts[CODE, N_ORIENTATION] += L
    else:                               # (unused: the position rows only)
        n_lin, B = reg.up.copy(), np.zeros((3, 2))
    w2, logd = kernel.contact_update(x.R, x.v, x.p, d, x.bias, P, cols, hp, cp, use_orientation, nb, cr, n_s, n_lin,
                                     B, cfg[C_SURF_STD] ** 2, cfg[C_TILT_VAR], x.Rf, rb)
    counts[CODE, N_POSITION] += L
    if flat and not use_orientation:
        counts[CODE, N_ORIENTATION] += L
    rows = (5 if use_orientation else 3) + (3 if flat else 0)
    count_innovations(reg, CODE, w2, logd, rows, 3)
    M = w2.shape[0]
    for l in range(L):          # a column's first 3 whitened rows: its position NIS given the columns before
        nis = 0.0
        for m in range(M):
            nis += w2[m, l * rows] + w2[m, l * rows + 1] + w2[m, l * rows + 2]
        if nis / M > SUSPECT_NIS:
            counts[CODE, N_SUSPECT] += 1
    return d, P
