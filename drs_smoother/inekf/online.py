"""The InEKF as a streaming estimator: measurements in as they arrive, the latest estimate out.

    f = OnlineFilter(log.metadata, FilterConfig(), robot=log.robot_model())
    f.add_imu(t, gyro_base, accel_base)          # rad/s, m/s^2, IMU frame
    f.add_joints(t, q)                           # URDF joint order (or add_feet / add_kinematics)
    f.add_contacts(t, flags)                     # one bool per foot
    f.add_foot_velocity(t, v_world)              # (F, 3) v~d per foot, world frame
    f.add_surface(t, p, q_wxyz, v, w)            # surface pose and twist in the world
    est = f.estimate()                           # state and covariance after the latest event
    est = f.estimate(t_now)                      # ... predicted to t_now with the held IMU sample

Every measurement carries its own time stamp. Events are applied in time order (on equal
times: contacts, surface and foot velocity first, then the IMU sample, then kinematics),
each at its own stamp: between IMU and kinematics events the state is propagated with the
latest IMU sample held, v~d and the surface taken as known at the step's start
(histories.py). Arrivals up to `tolerance_s` out of order are buffered and applied in
order: an event is applied once a measurement at least `tolerance_s` newer has arrived
(so the estimate lags the newest measurement by the tolerance; 0 applies at once). A
measurement older than what was already applied is rejected, counted per stream in
`stats["late_rejected"]` and reported in `warnings`, never applied out of order.
Without an initial state the filter waits for `init_window_s` of IMU data and
initialises roll and pitch from it (yaw 0, v = 0, p = 0), as the log runner does.

The log runner (`filter.run_filter`) feeds a log's streams through this class, so the
command line and the online use share one code path; it runs M trials in lockstep when
the initial state has M rows.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DrsError
from ..lie import cross
from ..logs import Metadata
from .config import (FilterConfig, InitialState, attitude_initial_state, contact_velocity_density, estimates_bias,
                     resolve_noise)
from .contacts import CONTACT_MODELS
from .events import CONTACTS, FOOT_VELOCITY, IMU, KINEMATICS, STREAMS, SURFACE, EventQueue
from .histories import FootVelocityHistory, SurfaceHistory
from .inputs import attitude_from_specific_force, joint_kinematics
from .measurements import contact_update, plane_basis
from .process import IsotropicNoise, propagate, propagate_isotropic
from .state import FilterState, world_error_jacobian
from .support import Debouncer


@dataclass(frozen=True)
class KinematicsSample:
    """One kinematics reading, base (IMU) frame, per foot f."""

    p_base_sole: np.ndarray            # (F, 3) sole positions (NaN rows: foot without kinematics)
    n_base_sole: np.ndarray | None     # (F, 3) sole normals bR_f e3
    cov_pos: np.ndarray                # (F, 3, 3)
    cov_rot: np.ndarray | None         # (F, 3, 3)
    J_pos: np.ndarray | None           # (F, 3, nq) for the jump's covariance

    @property
    def finite(self) -> np.ndarray:
        return np.isfinite(self.p_base_sole).all(axis=-1)


@dataclass
class OnlineEstimate:
    """The filter's state at time t for M trials, with the covariance of [R, v, p, d, (biases)]."""

    t: float
    R: np.ndarray            # (M, 3, 3) R_world_base
    v: np.ndarray            # (M, 3) m/s, world
    p: np.ndarray            # (M, 3) m, world
    d: np.ndarray            # (M, 3) support (oldest) contact point, NaN without contact
    bias: np.ndarray | None  # (M, 6) [bg, ba]
    P: np.ndarray            # (M, n, n) right-invariant covariance, n = 12 (+6)
    support: int             # foot of the reported contact column (-1: none)

    @property
    def std_world(self) -> np.ndarray:
        """(M, n) std of the world-frame errors [dtheta, dv, dp, dd (, bg, ba)] (NaN d without contact)."""
        T = world_error_jacobian(self.v, self.p, np.nan_to_num(self.d)[:, None, :], self.P.shape[-1])
        std = np.sqrt(np.maximum(np.einsum("mij,mjk,mik->mi", T, self.P, T), 0.0))
        std[:, 9:12] = np.where(np.isnan(self.d), np.nan, std[:, 9:12])
        return std


class OnlineFilter:
    """The streaming InEKF (module docstring). recorder: an object with imu(i, t, filter) and
    kinematics(j, t, filter) methods, called after each IMU and kinematics event (the log runner's)."""

    def __init__(self, metadata: Metadata, config: FilterConfig = FilterConfig(), init: InitialState | None = None,
                 robot=None, tolerance_s: float = 0.0, recorder=None, use_sole_orientation: bool = True):
        self.events = EventQueue(tolerance_s)
        self.meta, self.config, self.robot, self.tolerance_s, self.recorder = metadata, config, robot, tolerance_s, recorder
        self.noise = resolve_noise(metadata, config)
        self.with_bias = estimates_bias(metadata, config)
        if init is not None and (init.P0.shape[-1] == 15) != self.with_bias:
            raise DrsError("initial covariance size does not match the bias setting (9 without, 15 with biases)")
        self.F = F = len(metadata.foot_names)
        self.g = np.asarray(metadata.gravity, float)
        u = metadata.extra.get("belt_velocity_surface", [0.0, 0.0, 0.0])
        if not (isinstance(u, list) and len(u) == 3):
            raise DrsError("metadata.json: key 'belt_velocity_surface' must be a list of 3 numbers")
        self.u_belt = np.asarray(u, float)
        self.use_orientation = config.variant == "proposed" and use_sole_orientation
        self.use_vd = config.variant != "static-contact"
        self.surface = SurfaceHistory(self.g)
        self.fv = FootVelocityHistory(F, config.foot_velocity_max_gap_s)
        self.debouncer = Debouncer(F, config.debounce_s)
        self.S_contact = config.contact_std_m ** 2 * np.eye(3)
        self.contacts = CONTACT_MODELS[config.contacts](F, self.noise["encoder"], self.S_contact)
        self._init = init
        self.initial_state: InitialState | None = None     # the one used (after initialisation)
        self.state: FilterState | None = None
        self.t_cur = -np.inf                    # time of the state
        self._imu_held = None                   # (gyro, accel) of the latest applied IMU sample
        self._t_imu_last = None
        self._t_imu0 = None
        self._imu_span = None                   # (first, last) IMU time stamps before initialisation
        self._imu_intervals: list = []          # the first IMU intervals (the nominal period for gaps)
        self._density = (None, None)            # (number of v~d samples, density) cache
        self._basis = None                      # (normal, plane basis) cache
        self.n_imu = self.n_kinematics = 0
        self.last_kinematics: KinematicsSample | None = None
        self.last_step = None       # the contact model's step at the latest kinematics sample (None: skipped)
        self.warnings = self.events.warnings
        self.stats = {"imu_gaps": 0, "kinematics_before_imu": 0, "fallback_steps": 0, "updates_position": 0,
                      "updates_orientation": 0, "max_imu_gap_s": 0.0, "kinematics_missing": 0,
                      "late_rejected": self.events.late_rejected, "nis_sum": 0.0, "nis_dof": 0}
        self._nominal_dt = 0.0

    # ------------------------------------------------------------------ measurements in
    def add_imu(self, t: float, gyro_base, accel_base) -> None:
        self._push(t, IMU, (_array(gyro_base, (3,), "add_imu: gyro"), _array(accel_base, (3,), "add_imu: accel")))

    def add_joints(self, t: float, q) -> None:
        """Joint positions in the robot model's (URDF) order; the sole kinematics come from the model."""
        if self.robot is None:
            raise DrsError("add_joints needs the robot model (OnlineFilter(..., robot=log.robot_model()))")
        p, n, cov_pos, cov_rot, J_pos = joint_kinematics(self.robot, _array(q, (self.robot.nq,), "add_joints: q"),
                                                         self.noise["encoder"])
        self.add_kinematics(t, KinematicsSample(p, n, cov_pos, cov_rot, J_pos))

    def add_feet(self, t: float, p_base_sole, quat_base_sole_wxyz=None, pos_std_m: float | None = None,
                 rot_std_rad: float = 0.01) -> None:
        """Sole positions (F, 3) and optional orientations (F, 4) in the base frame (NaN: foot without)."""
        from ..lie import quat_wxyz_to_rotation
        p = _array(p_base_sole, (self.F, 3), "add_feet: p_base_sole", nan_ok=True)
        s = float(self.noise.get("foot_position", 0.005)) if pos_std_m is None else pos_std_m
        cov = np.broadcast_to(np.eye(3) * s * s, (self.F, 3, 3))
        n = cov_r = None
        if quat_base_sole_wxyz is not None:
            n = quat_wxyz_to_rotation(_array(quat_base_sole_wxyz, (self.F, 4), "add_feet: quat", nan_ok=True))[..., 2]
            cov_r = np.broadcast_to(np.eye(3) * rot_std_rad ** 2, (self.F, 3, 3))
        self.add_kinematics(t, KinematicsSample(p, n, cov, cov_r, None))

    def add_kinematics(self, t: float, sample: KinematicsSample) -> None:
        self._push(t, KINEMATICS, sample)

    def add_contacts(self, t: float, flags) -> None:
        f = np.asarray(flags)
        if f.shape != (self.F,):
            raise DrsError(f"add_contacts: expected {self.F} flags (feet {', '.join(self.meta.foot_names)}), "
                           f"got shape {f.shape}")
        self._push(t, CONTACTS, f.astype(bool))

    def add_foot_velocity(self, t: float, v_world) -> None:
        self._push(t, FOOT_VELOCITY, _array(v_world, (self.F, 3), "add_foot_velocity: v_world"))

    def add_surface(self, t: float, p, q_wxyz, v, w) -> None:
        q = _array(q_wxyz, (4,), "add_surface: q_wxyz")
        if abs(np.linalg.norm(q) - 1.0) > 1e-3:
            raise DrsError(f"add_surface: quaternion norm {np.linalg.norm(q):.6f} is not 1")
        self._push(t, SURFACE, (_array(p, (3,), "add_surface: p"), q, _array(v, (3,), "add_surface: v"),
                                _array(w, (3,), "add_surface: w")))

    def flush(self) -> None:
        """Apply everything buffered (the end of a stream)."""
        self._advance(np.inf)

    # ------------------------------------------------------------------ estimate out
    def estimate(self, t: float | None = None) -> OnlineEstimate | None:
        """The state after the latest applied event, or predicted to t (> that time) with the held
        IMU sample and no measurement (the covariance grows). None before initialisation."""
        if self.state is None:
            return None
        st, t_est = self.state, self.t_cur
        if t is not None and t > self.t_cur and self._imu_held is not None:
            st = self.state.copy()
            self._propagate(st, t - self.t_cur)
            t_est = t
        n_std = 12 + (6 if self.with_bias else 0)
        d, foot = self.contacts.reported(st)
        return OnlineEstimate(t_est, st.R.copy(), st.v.copy(), st.p.copy(), d.copy(),
                              None if st.bias is None else st.bias.copy(), self.contacts.reported_covariance(st, n_std),
                              foot)

    @property
    def held_imu(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(gyro, accel) of the latest applied IMU sample (held until the next one)."""
        return self._imu_held

    @property
    def nis_per_dof(self) -> float:
        """Normalised innovation squared per innovation dimension (about 1 when the noise model fits)."""
        return self.stats["nis_sum"] / self.stats["nis_dof"] if self.stats["nis_dof"] else float("nan")

    # ------------------------------------------------------------------ internals
    def _push(self, t: float, kind: int, payload) -> None:
        t = float(t)
        newer = t > self.events.newest
        if not self.events.push(t, kind, payload):
            return
        if kind == IMU and self.state is None:
            a, b = self._imu_span or (t, t)
            self._imu_span = (min(a, t), max(b, t))
        if newer:
            self._advance(t - self.tolerance_s)

    def _advance(self, horizon: float) -> None:
        if self.state is None and not self._try_initialise(horizon):
            return
        for t, kind, payload in self.events.release(horizon):
            self._apply(t, kind, payload)

    def _try_initialise(self, horizon: float) -> bool:
        """Initialise once the IMU covers init_window_s (or at the end of the stream)."""
        if self._imu_span is None:
            return False
        t0, t_last = self._imu_span
        window = self.config.init_window_s
        if t0 > horizon:        # an earlier IMU sample may still arrive within the tolerance
            return False
        if self._init is None and t_last <= t0 + window and np.isfinite(horizon):
            return False
        init = self._init
        if init is None:
            acc = np.array([e[4][1] for e in self.events.pending() if e[3] == IMU and e[0] <= t0 + window])
            init = attitude_initial_state(attitude_from_specific_force(acc.mean(axis=0), self.g), self.config,
                                          self.with_bias)
        self.initial_state = init
        self.state = self.contacts.initial_state(init, self.with_bias)
        self._t_imu0 = self.t_cur = t0
        return True

    def _apply(self, t: float, kind: int, payload) -> None:
        if kind == CONTACTS:
            self.debouncer.update(t, payload)
            return
        if kind == SURFACE:
            self.surface.append(t, *payload)
            return
        if kind == FOOT_VELOCITY:
            self.fv.append(t, payload)
            return
        if t < self._t_imu0:
            if kind == KINEMATICS:
                self.stats["kinematics_before_imu"] += 1
                self.last_kinematics, self.last_step = payload, None
                if self.recorder is not None:
                    self.recorder.kinematics(self.n_kinematics, t, self)
                self.n_kinematics += 1
            return
        if t > self.t_cur and self._imu_held is not None:
            self._propagate(self.state, t - self.t_cur, count=True)
        self.t_cur = max(self.t_cur, t)
        if kind == IMU:
            self._imu_event(t, payload)
        else:
            self._kinematics_event(t, payload)

    def _density_now(self) -> float:
        n = len(self.fv)
        if self._density[0] != n:
            self._density = (n, contact_velocity_density(self.config, self.noise, self.fv.rate_hz()))
        return self._density[1]

    def _propagate(self, state: FilterState, dt: float, count: bool = False) -> None:
        """One step of dt from self.t_cur with the held IMU sample and v~d / surface known at t_cur."""
        gyro, accel = self._imu_held
        vd, vd_lin = self._contact_velocities(state, count)
        nz = self.noise
        pnoise = IsotropicNoise(nz["gyro"], nz["accel"], self._density_now(),
                                nz["gyro_bias"] if self.with_bias else None, nz["accel_bias"] if self.with_bias else None)
        if self.with_bias:
            propagate(state, gyro, accel, vd, dt, self.g, pnoise.qc(state.n_contacts), vd_lin)
        else:
            propagate_isotropic(state, gyro, accel, vd, dt, self.g, pnoise, vd_lin)

    def _contact_velocities(self, state: FilterState, count: bool):
        """(v~d for the mean, v~d for A), each (M, K, 3), of the contact columns at t_cur.

        The mean takes the measured foot velocity where valid, else the surface twist at d^;
        A takes the surface twist at d^ (or the measured value with linearize_vd == "measured")."""
        M = state.n_trials
        feet = self.contacts.column_feet()
        if not self.use_vd or not feet or len(self.surface) == 0:
            zero = np.zeros((M, state.n_contacts, 3))
            return zero, zero
        R_s, p_s, v_s, w_s = self.surface.at(self.t_cur)
        lin = v_s + cross(w_s, state.d - p_s) + R_s @ self.u_belt      # (M, K, 3)
        vd = lin.copy()
        v_meas, valid = self.fv.at(self.t_cur) if len(self.fv) else (None, False)
        for k, f in enumerate(feet):
            if valid:
                vd[:, k] = v_meas[f]
            elif count:
                self.stats["fallback_steps"] += 1
        return vd, (vd if self.config.linearize_vd == "measured" else lin)

    def _imu_event(self, t: float, payload) -> None:
        if self._t_imu_last is not None:
            gap = t - self._t_imu_last
            if len(self._imu_intervals) < 50:
                self._imu_intervals.append(gap)
                self._nominal_dt = float(np.median(self._imu_intervals))
            if gap > 5 * self._nominal_dt:
                self.stats["imu_gaps"] += 1
                self.stats["max_imu_gap_s"] = max(self.stats["max_imu_gap_s"], float(gap))
        self._t_imu_last = t
        self._imu_held = payload
        if self.recorder is not None:
            self.recorder.imu(self.n_imu, t, self)
        self.n_imu += 1

    def _kinematics_event(self, t: float, kin: KinematicsSample) -> None:
        st = self.state
        finite = kin.finite
        self.stats["kinematics_missing"] += int((~finite).sum())
        down = self.debouncer.stable.copy() if self.debouncer.started else None
        usable = (self.debouncer.raw & finite) if self.debouncer.started else np.zeros(self.F, dtype=bool)
        self.last_kinematics = kin
        self.last_step, measured = self.contacts.step(st, down, usable, kin)
        if measured:
            orientation = None
            feet = [f for _, f in measured]
            use_orientation = self.use_orientation and len(self.surface) > 0    # no surface sample yet: skip
            if self.use_orientation and not use_orientation:
                self.stats["orientation_before_surface"] = self.stats.get("orientation_before_surface", 0) + 1
            if use_orientation:
                R_s = self.surface.at(t)[0]
                n_s = R_s[:, 2]
                n_lin = self.surface.smoothed_normal(t, self.config.surface_smoothing_s,
                                                     self.noise["surface_orientation"])
                if self._basis is None or self._basis[0] is not n_lin:
                    self._basis = (n_lin, plane_basis(n_lin))
                orientation = (kin.n_base_sole[feet], kin.cov_rot[feet], n_s, n_lin, self._basis[1],
                               self.noise["surface_orientation"] ** 2, self.config.sole_tilt_std_rad ** 2)
                self.stats["updates_orientation"] += len(measured)
            upd = contact_update(st, [k for k, _ in measured], kin.p_base_sole[feet],
                                 kin.cov_pos[feet] + self.S_contact, orientation)
            self.stats["updates_position"] += len(measured)
            self.stats["nis_sum"] += float(upd.nis.mean())
            self.stats["nis_dof"] += upd.dim
        if self.recorder is not None:
            self.recorder.kinematics(self.n_kinematics, t, self)
        self.n_kinematics += 1


def _array(x, shape: tuple, what: str, nan_ok: bool = False) -> np.ndarray:
    """x as a float array of the given shape, finite (NaN allowed with nan_ok), else a one-line error."""
    a = np.asarray(x, dtype=float)
    if a.shape != shape:
        raise DrsError(f"{what}: expected shape {shape}, got {a.shape}")
    if not (np.isfinite(a) | (nan_ok & np.isnan(a))).all():
        raise DrsError(f"{what}: not finite ({a.tolist()})")
    return a
