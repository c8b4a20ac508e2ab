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
`stats.late_rejected` and reported in `warnings`, never applied out of order.
Without an initial state the filter waits for `init_window_s` of IMU data and
initialises roll and pitch from it (yaw 0, v = 0, p = 0), as the log runner does.

The rules run in the compiled event loop (engine.py): the streaming calls hand it the
events released since the last state query (each one at once when a recorder is attached),
and the log runner (`filter.run_filter`, through `run_log`) a whole log's events, so the
command line and the online use share one code path; it runs M trials in lockstep when the
initial state has M rows.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import DrsError
from ..logs import Metadata
from . import engine
from .config import FilterConfig, InitialState, attitude_initial_state, estimates_bias, resolve_noise
from .contacts import CONTACT_MODELS
from . import registers as rg
from .registers import EngineRegisters, FilterOutputs, engine_config
from .events import CONTACTS, FOOT_VELOCITY, IMU, KINEMATICS, SURFACE, EventQueue, Stream, log_events
from .histories import FootVelocityHistory, Growing, SurfaceHistory
from .inputs import attitude_from_specific_force, joint_kinematics
from .state import FilterState, world_error_jacobian
from .stats import FilterStats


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
    kinematics(j, t, filter) methods, called after each IMU and kinematics event; outputs: a
    FilterOutputs that keeps the state after every IMU and kinematics sample (the log runner's)."""

    def __init__(self, metadata: Metadata, config: FilterConfig = FilterConfig(), init: InitialState | None = None,
                 robot=None, tolerance_s: float = 0.0, recorder=None, use_sole_orientation: bool = True,
                 outputs: "FilterOutputs | None" = None):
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
        self.surface = SurfaceHistory(self.g)
        self.fv = FootVelocityHistory(F, config.foot_velocity_max_gap_s)
        self.imu_gyro, self.imu_accel = Growing((3,)), Growing((3,))
        self.contacts = CONTACT_MODELS[config.contacts](F)
        self._init = init
        self.initial_state: InitialState | None = None     # the one used (after initialisation)
        self._state: FilterState | None = None
        self._registers: EngineRegisters | None = None
        self._pending: list = []                # released events not yet through the loop (t, kind, row, payload)
        self._n_pending_of = dict.fromkeys(Stream, 0)
        self.outputs = outputs
        self._scratch: FilterOutputs | None = None          # outputs of a batch of events without `outputs`
        self._imu_span = None                   # (first, last) IMU time stamps before initialisation
        self._last_kinematics: KinematicsSample | None = None
        self._last_step = None      # the contact model's step at the latest kinematics sample (None: skipped)
        self.warnings = self.events.warnings
        self._config_array = engine_config(config, self.noise, self.use_orientation, F)
        self._no_kinematics = _empty_kinematics(F)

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
        if self.use_orientation and sample.n_base_sole is None:
            raise DrsError("add_kinematics: the proposed variant needs sole orientations (n_base_sole; add_feet: "
                           "quat_base_sole_wxyz); use the position-only variant")
        F = self.F
        for name, shape in (("p_base_sole", (F, 3)), ("n_base_sole", (F, 3)), ("cov_pos", (F, 3, 3)),
                            ("cov_rot", (F, 3, 3))):
            x = getattr(sample, name)
            if x is not None and np.shape(x) != shape:
                raise DrsError(f"add_kinematics: {name}: expected shape {shape} (feet "
                               f"{', '.join(self.meta.foot_names)}), got {np.shape(x)}")
        # copied: the sample may be applied later (tolerance, batching) than the caller reuses its arrays
        self._push(t, KINEMATICS, KinematicsSample(*(None if x is None else np.array(x, dtype=float) for x in (
            sample.p_base_sole, sample.n_base_sole, sample.cov_pos, sample.cov_rot, sample.J_pos))))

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

    def run_log(self, log, kin, progress: Callable[[float], None] | None = None) -> None:
        """Apply every measurement of a log (the log runner): the same rules as the streaming calls,
        without buffering (a log's streams are already in time order), in 40 slices of events
        (progress(fraction) after each). kin: the log's inputs.Kinematics."""
        if self._state is not None or self.events.pending():
            raise DrsError("run_log: the filter has already received measurements")
        if self.use_orientation and kin.n_base_sole is None:
            raise DrsError("run_log: the proposed variant needs sole orientations; use the position-only variant")
        if kin.p_base_sole.shape[1] != self.F:
            raise DrsError(f"run_log: kinematics for {kin.p_base_sole.shape[1]} feet, the metadata names {self.F}")
        imu = log.imu
        self._imu_span = (float(imu.t[0]), float(imu.t[-1]))
        self._start(self._init if self._init is not None else self._attitude_init(
            imu.accel_base[imu.t <= imu.t[0] + self.config.init_window_s]), float(imu.t[0]))
        s = log.surface
        self.surface.extend(s.t, s.p_world_surface, s.quat_world_surface_wxyz, s.v_world_surface, s.w_world_surface)
        if log.foot_velocity is not None:
            self.fv.extend(log.foot_velocity.t, log.foot_velocity.v_world)
        self.imu_gyro.extend(imu.gyro_base)
        self.imu_accel.extend(imu.accel_base)
        times, kinds, rows = log_events(log, kin.t)
        kinds = kinds.astype(np.int64)
        edges = np.linspace(0, len(times), 41).astype(int)
        for a, b in zip(edges[:-1], edges[1:]):
            self._run(times[a:b], kinds[a:b], rows[a:b], log.contacts.in_contact, kin, self.outputs)
            if progress is not None:
                progress(b / len(times))
        self.events.done = (float(times[-1]), 2)

    # ------------------------------------------------------------------ estimate out
    @property
    def state(self) -> FilterState | None:
        """The filter state after every released measurement (None before initialisation)."""
        self._process_pending()
        return self._state

    @property
    def last_kinematics(self) -> KinematicsSample | None:
        """The latest applied kinematics sample."""
        self._process_pending()
        return self._last_kinematics

    @property
    def last_step(self):
        """The contact model's step (support.SupportStep / contacts.ColumnsStep) at the latest applied
        kinematics sample (None: skipped, before the first IMU sample)."""
        self._process_pending()
        return self._last_step

    def apply_pending(self) -> None:
        """Apply the released measurements now (a state query does it too)."""
        self._process_pending()

    @property
    def registers(self) -> EngineRegisters | None:
        """The event loop's registers after every released measurement (None before initialisation)."""
        self._process_pending()
        return self._registers

    def estimate(self, t: float | None = None) -> OnlineEstimate | None:
        """The state after the latest applied event, or predicted to t (> that time) with the held
        IMU sample and no measurement (the covariance grows). None before initialisation."""
        if self.state is None:
            return None
        st, t_est = self.state, self.t_cur
        held = self.held_imu
        if t is not None and t > self.t_cur and held is not None:
            st = self.state.copy()
            reg = self.registers.copy()
            engine.predict(st.R, st.v, st.p, st.d, st.bias_array, st.P, reg.si, reg.sf, self._config_array, self.g,
                           self.u_belt, held[0], held[1], t - self.t_cur, reg.columns, *self._histories())
            t_est = t
        n_std = 12 + (6 if self.with_bias else 0)
        d, foot = self.contacts.reported(st, self.registers)
        return OnlineEstimate(t_est, st.R.copy(), st.v.copy(), st.p.copy(), d.copy(),
                              None if st.bias is None else st.bias.copy(), self.contacts.reported_covariance(st, n_std),
                              foot)

    @property
    def t_cur(self) -> float:
        """Time of the state (s); -inf before initialisation."""
        return float(self.registers.sf[rg.F_T_CUR]) if self.registers is not None else -np.inf

    @property
    def n_imu(self) -> int:
        return int(self.registers.si[rg.I_N_IMU]) if self.registers is not None else 0

    @property
    def n_kinematics(self) -> int:
        return int(self.registers.si[rg.I_N_KIN]) if self.registers is not None else 0

    @property
    def held_imu(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(gyro, accel) of the latest applied IMU sample (held until the next one)."""
        reg = self.registers
        if reg is None or not reg.si[rg.I_HELD]:
            return None
        r = int(reg.si[rg.I_HELD_ROW])
        return self.imu_gyro.a[r], self.imu_accel.a[r]

    @property
    def stats(self) -> FilterStats:
        """What the run counted so far (stats.FilterStats)."""
        reg = self.registers
        if reg is None:
            return FilterStats(late_rejected=dict(self.events.late_rejected))
        si, sf = reg.si, reg.sf
        return FilterStats(int(si[rg.I_IMU_GAPS]), float(sf[rg.F_MAX_GAP]), int(si[rg.I_KIN_BEFORE]),
                           int(si[rg.I_KIN_MISSING]), int(si[rg.I_FALLBACK]), int(si[rg.I_UPD_POS]),
                           int(si[rg.I_UPD_ORI]), int(si[rg.I_ORI_BEFORE]), float(sf[rg.F_NIS_SUM]),
                           int(si[rg.I_NIS_DOF]), dict(self.events.late_rejected), int(si[rg.I_FLICKERS]),
                           self.contacts.counts(reg))

    @property
    def nis_per_dof(self) -> float:
        """Normalised innovation squared per innovation dimension (about 1 when the noise model fits)."""
        return self.stats.nis_per_dof

    # ------------------------------------------------------------------ internals
    def _push(self, t: float, kind: int, payload) -> None:
        t = float(t)
        if self.tolerance_s == 0.0 and self._state is not None and not self.events.pending():
            if self.events.accept(t, kind):      # released at once, nothing buffered to order it against
                self._apply(t, kind, payload)
            return
        newer = t > self.events.newest
        if not self.events.push(t, kind, payload):
            return
        if kind == IMU and self._state is None:
            a, b = self._imu_span or (t, t)
            self._imu_span = (min(a, t), max(b, t))
        if newer:
            self._advance(t - self.tolerance_s)

    def _advance(self, horizon: float) -> None:
        if self._state is None and not self._try_initialise(horizon):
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
            init = self._attitude_init(np.array([e[4][1] for e in self.events.pending()
                                                 if e[3] == IMU and e[0] <= t0 + window]))
        self._start(init, t0)
        return True

    def _attitude_init(self, accel_base: np.ndarray) -> InitialState:
        """The initial state without one given: roll and pitch from the mean specific force of the first
        init_window_s of IMU samples (N, 3)."""
        return attitude_initial_state(attitude_from_specific_force(accel_base.mean(axis=0), self.g), self.config,
                                      self.with_bias)

    def _start(self, init: InitialState, t0: float) -> None:
        M = init.R.shape[0]
        if self.with_bias and init.bias is None:          # biases estimated from zero
            init = InitialState(init.R, init.v, init.p, init.P0, np.zeros((M, 6)))
        elif not self.with_bias and init.bias is not None:
            raise DrsError("initial state: biases given but not estimated (FilterConfig.estimate_bias or the "
                           "metadata's bias noise)")
        self.initial_state = init
        self._state = self.contacts.initial_state(init, self.with_bias)
        self._registers = EngineRegisters.start(self.F, t0)

    def _histories(self):
        s, fv = self.surface, self.fv
        return s.t.a, s.R.a, s.p.a, s.v.a, s.w.a, fv.t.a, fv.v.a

    def _run(self, times, kinds, rows, contact_flags, kin, outputs) -> None:
        """engine.apply_events over the given events; outputs: rows from the current counters."""
        st, reg = self._state, self._registers
        s, fv = self.surface, self.fv
        F, M = self.F, st.n_trials
        if outputs is not None:
            base_imu = base_kin = 0
            out = outputs
        else:
            base_imu, base_kin = int(reg.si[rg.I_N_IMU]), int(reg.si[rg.I_N_KIN])
            out = self._scratch_outputs(int(np.count_nonzero(kinds == int(IMU))),
                                       int(np.count_nonzero(kinds == int(KINEMATICS))))
        n_b, cov_rot, J_pos = _kinematics_arrays(kin, F)
        st.d, st.P = engine.apply_events(
            times, kinds, rows, st.R, st.v, st.p, st.d, st.bias_array, st.P, reg.si, reg.sf, self._config_with(kin),
            self.g, self.u_belt, s.up, reg.stable, reg.raw, reg.since, reg.was_down, reg.has_column, reg.columns,
            reg.intervals, self.imu_gyro.a, self.imu_accel.a, contact_flags, s.t.a, s.R.a, s.p.a, s.v.a, s.w.a,
            s.n_sum.a, fv.t.a, fv.v.a, kin.p_base_sole, n_b, kin.cov_pos, cov_rot, J_pos,
            base_imu, base_kin, out.cov_slot, out.R, out.v, out.p, out.d, out.support, out.b_array, out.P,
            out.kin_R, out.kin_v, out.kin_p,
            out.st_foot, out.st_action, out.st_previous, out.st_measure, out.st_has, out.st_measure_f)

    def _config_with(self, kin) -> np.ndarray:
        cfg = self._config_array
        cfg[rg.C_HAS_J] = kin.J_pos is not None
        cfg[rg.C_HAS_N] = kin.n_base_sole is not None
        return cfg

    def _scratch_outputs(self, n_imu: int, n_kin: int) -> "FilterOutputs":
        """Outputs for a batch of released events (without `outputs`): grown as needed, reused."""
        sc = self._scratch
        if sc is None or len(sc.support) < max(n_imu, 1) or len(sc.st_foot) < max(n_kin, 1):
            size = max(8, n_imu, n_kin)
            sc = self._scratch = FilterOutputs(size, size, self._state.n_trials, self.with_bias, 10 ** 9, True, self.F)
        return sc

    def _apply(self, t: float, kind: int, payload) -> None:
        """A released measurement: into its history, then through the loop, at once with a recorder
        (it is called after each IMU and kinematics sample), else with the next state query."""
        row = self._n_pending_of[kind]     # contacts, kinematics: row in this batch's stacked arrays
        if kind == SURFACE:
            self.surface.append(t, *payload)
            row = len(self.surface) - 1
        elif kind == FOOT_VELOCITY:
            self.fv.append(t, payload)
            row = len(self.fv) - 1
        elif kind == IMU:
            self.imu_gyro.append(payload[0])
            self.imu_accel.append(payload[1])
            row = self.imu_gyro.n - 1
        self._n_pending_of[kind] += 1
        self._pending.append((t, int(kind), row, payload))
        if self.recorder is not None:
            self._process_pending()

    def _compact_imu(self) -> None:
        """Streaming: keep only the held IMU sample once every released event went through the loop."""
        reg = self._registers
        if self.outputs is None and self.imu_gyro.n > 1024 and reg.si[rg.I_HELD]:
            r = int(reg.si[rg.I_HELD_ROW])
            g, a = self.imu_gyro.a[r].copy(), self.imu_accel.a[r].copy()
            self.imu_gyro, self.imu_accel = Growing((3,)), Growing((3,))
            self.imu_gyro.append(g)
            self.imu_accel.append(a)
            reg.si[rg.I_HELD_ROW] = 0

    def _process_pending(self) -> None:
        """The pending events through the loop in one call (contacts and kinematics stacked)."""
        pending = self._pending
        if not pending:
            return
        self._pending = []
        self._n_pending_of = dict.fromkeys(Stream, 0)
        kinds = np.array([e[1] for e in pending], np.int64)
        rows = np.array([e[2] for e in pending], np.int64)
        flags = [e[3] for e in pending if e[1] == CONTACTS]
        kins = [e[3] for e in pending if e[1] == KINEMATICS]
        reg = self._registers
        n_imu, n_kin = int(reg.si[rg.I_N_IMU]), int(reg.si[rg.I_N_KIN])
        out = self.outputs
        self._run(np.array([e[0] for e in pending]), kinds, rows,
                  np.array(flags) if flags else np.zeros((1, self.F), bool),
                  _stacked(kins) if kins else self._no_kinematics, out)
        if kins:
            self._last_kinematics = kins[-1]
            j = n_kin + len(kins) - 1
            self._last_step = self.contacts.recorded_step(out if out is not None else self._scratch,
                                                          j if out is not None else len(kins) - 1)
        self._compact_imu()
        if self.recorder is not None:           # one event
            t, kind = pending[0][0], pending[0][1]
            if kind == IMU and reg.si[rg.I_N_IMU] > n_imu:
                self.recorder.imu(n_imu, t, self)
            elif kind == KINEMATICS and reg.si[rg.I_N_KIN] > n_kin:
                self.recorder.kinematics(n_kin, t, self)


def _stacked(samples: list):
    """KinematicsSamples as inputs.Kinematics arrays (one row each) for the loop."""
    from .inputs import Kinematics

    def stack(name):
        rows = [getattr(k, name) for k in samples]
        if len(rows) == 1:
            return None if rows[0] is None else rows[0][None]
        present = [r is not None for r in rows]
        if any(present) and not all(present):
            raise DrsError(f"kinematics: {name} given for some samples and not for others")
        return None if rows[0] is None else np.ascontiguousarray(np.array(rows, dtype=float))

    return Kinematics(np.zeros(len(samples)), stack("p_base_sole"), stack("n_base_sole"), stack("cov_pos"),
                      stack("cov_rot"), stack("J_pos"))


_ZEROS: dict = {}


def _zeros(shape: tuple) -> np.ndarray:
    """An array of zeros (the loop's stand-in for an input a stream does not have; never written), cached
    for the small batches of the streaming calls."""
    if shape[0] > 64:
        return np.zeros(shape)
    if shape not in _ZEROS:
        _ZEROS[shape] = np.zeros(shape)
    return _ZEROS[shape]


def _kinematics_arrays(kin, F: int):
    """(sole normals, rotation covariances, J_pos) of inputs.Kinematics, zeros where it has none."""
    J = len(kin.p_base_sole)
    return (kin.n_base_sole if kin.n_base_sole is not None else _zeros((J, F, 3)),
            kin.cov_rot if kin.cov_rot is not None else _zeros((J, F, 3, 3)),
            kin.J_pos if kin.J_pos is not None else _zeros((J, F, 3, 0)))


def _empty_kinematics(F: int):
    from .inputs import Kinematics
    return Kinematics(np.zeros(1), np.zeros((1, F, 3)), None, np.zeros((1, F, 3, 3)), None, None)


def _array(x, shape: tuple, what: str, nan_ok: bool = False) -> np.ndarray:
    """x as a float array of the given shape, finite (NaN allowed with nan_ok), else a one-line error."""
    a = np.asarray(x, dtype=float)
    if a.shape != shape:
        raise DrsError(f"{what}: expected shape {shape}, got {a.shape}")
    if not math.isfinite(a.sum()) and not (np.isfinite(a) | (nan_ok & np.isnan(a))).all():
        raise DrsError(f"{what}: not finite ({a.tolist()})")
    return a
