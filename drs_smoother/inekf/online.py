"""The InEKF as a streaming estimator: measurements in as they arrive, the latest estimate out.

    f = OnlineFilter(log.metadata.setup(), FilterConfig(), robot=log.robot_model())
    f.add_imu(t, gyro_base, accel_base)          # rad/s, m/s^2, IMU frame
    f.add_joints(t, q)                           # URDF joint order (or add_feet / add_kinematics)
    f.add_contacts(t, flags)                     # one bool per foot
    f.add_foot_velocity(t, v_world)              # (F, 3) v~d per foot, world frame
    f.add_surface(t, p, q_wxyz, v, w)            # surface pose and twist in the world
    f.add_camera_pose(t, R, p, cov)              # the base's world pose from the camera (6x6 cov)
    f.add_foot_force(t, force_n)                 # (F,) normal forces, N (FilterConfig.contact_probability)
    est = f.estimate()                           # state and covariance after the latest event
    est = f.estimate(t_now)                      # ... predicted to t_now with the held IMU sample

Every measurement carries its own time stamp. Events are applied in time order (on equal
times: contacts, surface and foot velocity first, then the IMU sample, then kinematics, then
the camera pose), each at its own stamp: between events the state is propagated with the
latest IMU sample held, v~d at the step's midpoint from the surface's motion known so far
(histories.py, engine._propagate). Arrivals up to `tolerance_s` out of order are buffered and applied in
order: an event is applied once a measurement at least `tolerance_s` newer has arrived
(so the estimate lags the newest measurement by the tolerance; 0 applies at once). A
measurement older than what was already applied is rejected, counted per stream in
`stats.late_rejected` and reported in `warnings`, never applied out of order.
Without an initial state the filter waits for `init_window_s` of IMU data, checks it against the
setup and the kinematics as a log is checked (log_checks: gravity against the specific force, the
feet in contact below the IMU; a DrsError otherwise) and initialises roll and pitch from it (yaw 0,
v = 0, p = 0), as the log runner does.

The rules run in the compiled event loop (engine.py): the streaming calls hand it the
events released since the last state query (each one at once when a recorder is attached),
and the log runner (`filter.run_filter`, through `run_log`) a whole log's events, so the
command line and the online use share one code path; it runs M trials in lockstep when the
initial state has M rows.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from ..contact_forces import force_trigger
from ..errors import DrsError, SettingError
from ..numba_cache import CompiledCall
from .setup import SensorSetup, sensor_setup
from . import engine
from .config import (FilterConfig, InitialState, attitude_initial_state, estimates_bias, resolve_noise,
                     with_bias_prior)
from .contact_models import CONTACT_MODELS
from . import registers as rg
from .registers import EngineRegisters, FilterOutputs, engine_config
from .registers import I_BASE_IMU, I_BASE_KIN, I_N_IMU, I_N_KIN
from .events import CAMERA_POSE, CONTACTS, FOOT_VELOCITY, IMU, KINEMATICS, SURFACE, EventBatch, EventQueue, log_events
from .front import Front
from .inputs import attitude_from_specific_force, joint_kinematics
from .kinds import REGISTRY
from .kinds.kinematics import KinematicsSample, joints_at_once  # (KinematicsSample re-exported: the streaming API's sample)
from .kinds.validation import vector
from .histories import Growing
from .loop_args import args_type, loop_args
from .state import FilterState, with_flat_foot, world_std
from .stats import FilterStats


# the built-in kinds' codes as plain ints (indexing with them is faster than with the Stream enum's members: every
# add call does)
CAMERA_POSE, CONTACTS, FOOT_VELOCITY, IMU, KINEMATICS, SURFACE = (
    int(s) for s in (CAMERA_POSE, CONTACTS, FOOT_VELOCITY, IMU, KINEMATICS, SURFACE))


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
        std = np.empty(self.P.shape[:2])
        world_std(self.P, self.v, self.p, self.d, std)
        return std


def _not_at_once(f, front, t, *args) -> bool:
    """A kind without an at-once path (front.py): its general one takes every measurement."""
    return False


def _owned(payload):
    """A payload with its own copies of the caller's arrays: a buffered one waits to be released, and a caller may
    fill the same array with its next reading meanwhile (a payload released at once is copied into its history)."""
    if isinstance(payload, (np.ndarray, KinematicsSample)):
        return payload.copy()
    if type(payload) in (tuple, list):
        return type(payload)(_owned(x) for x in payload)
    return payload


class OnlineFilter:
    """The streaming InEKF (module docstring). recorder: an object with imu(i, t, filter) and
    kinematics(j, t, filter) methods, called after each IMU and kinematics event; outputs: a
    FilterOutputs that keeps the state after every IMU and kinematics sample (the log runner's)."""

    def __init__(self, setup: SensorSetup, config: FilterConfig = FilterConfig(), init: InitialState | None = None,
                 robot=None, tolerance_s: float = 0.0, recorder=None, use_sole_orientation: bool = True,
                 outputs: "FilterOutputs | None" = None, kinds=REGISTRY):
        self.kinds = kinds                                   # the measurement kinds (kinds.MeasurementKinds)
        self.events = EventQueue(tolerance_s, kinds)
        self.setup = setup = sensor_setup(setup)           # (a log's Metadata gives its own)
        self.config, self.robot, self.tolerance_s, self.recorder = config, robot, tolerance_s, recorder
        self.noise = resolve_noise(setup, config)
        self.with_bias = estimates_bias(setup, config)
        if init is not None and self.with_bias:
            init = with_bias_prior(init, config)
        if init is not None and (init.P0.shape[-1] == 15) != self.with_bias:
            raise DrsError("initial covariance size does not match the bias setting (9 without biases: "
                           "FilterConfig(estimate_bias=False), --no-bias)")
        self.F = F = len(setup.foot_names)
        if robot is not None and len(robot.foot_names) != F:
            raise DrsError(f"OnlineFilter: the robot model has {len(robot.foot_names)} feet "
                           f"({', '.join(robot.foot_names)}), the setup {F} ({', '.join(setup.foot_names)})")
        self.g = np.asarray(setup.gravity, float)
        self.u_belt = np.asarray(setup.belt_velocity_surface, float)
        self.use_orientation = config.variant == "proposed" and use_sole_orientation
        self.histories = [m.History(self) for m in kinds.modules]     # one per kind, by code
        self.contacts = CONTACT_MODELS[config.contacts](F)
        self._init = init
        self.initial_state: InitialState | None = None     # the one used (after initialisation)
        self._state: FilterState | None = None
        self._registers: EngineRegisters | None = None
        self._batch = EventBatch(len(kinds))     # released events not yet through the loop
        self._args, self._args_epoch = {}, -1     # _loop_args' kept LoopArgs
        self._loop = engine.loop_for(kinds)
        self._loop_entry = CompiledCall(self._loop) if kinds is REGISTRY else None    # the streaming calls' (_run)
        self.outputs = outputs
        # outputs of a batch of events without `outputs`: two, a batch with kinematics takes the other one, so that
        # the latest sample's rows (_kept_step) outlive the next batch with kinematics, whatever becomes of it
        self._scratch: list = [None, None]
        self._scratch_k = 0
        self._imu_span = None                   # (first, last) IMU time stamps before initialisation
        self._last_step = None      # the contact model's step at the latest kinematics sample (None: skipped)
        self._last_p_contact = np.ones(F)   # the measured contacts' probability there (contact_probability)
        self._kept_step = None      # (outputs, row) to read them from (_read_kept_step)
        self._per_batch = [h for h in self.histories if h.per_batch]
        self._staged = [h for h in self.histories if hasattr(h, "stage")]     # (their rows filled before a loop call)
        self.warnings = self.events.warnings
        self._config_array = engine_config(config, self.noise, self.use_orientation, F)
        self._payload = tuple(m.payload for m in kinds.modules)      # (each kind's checks, looked up once)
        self._at_once_of = tuple(getattr(m, "at_once", _not_at_once) for m in kinds.modules)    # (front.py)
        self._front: Front | None = None      # the at-once path: without tolerance and recorder, once all is released
        if config.contact_probability and config.contact_force_on_n is None and setup.contact_force is not None:
            try:                                            # a log's metadata.json "contact_force"
                self._use_trigger(force_trigger(None, setup.contact_force))
            except DrsError as exc:
                raise DrsError(f"SensorSetup.contact_force: {exc}") from None

    @property
    def surface(self):
        """The surface samples so far (histories.SurfaceHistory)."""
        return self.histories[SURFACE]

    @property
    def fv(self):
        """The foot-velocity samples so far (histories.FootVelocityHistory)."""
        return self.histories[FOOT_VELOCITY]

    @property
    def camera(self):
        """The camera base poses so far (histories.CameraPoseHistory)."""
        return self.histories[CAMERA_POSE]

    # ------------------------------------------------------------------ measurements in
    def add(self, kind: str, t: float, *args) -> None:
        """A measurement of any registered kind by its label (kinds/: its module's payload takes args)."""
        code = self.kinds.code(kind)
        front = self._front
        if front is None or not self._at_once_of[code](self, front, t, *args):
            self._push(t, code, self._payload[code](self, *args))

    def add_imu(self, t: float, gyro_base, accel_base) -> None:
        front = self._front
        if front is None or not self._at_once_of[IMU](self, front, t, gyro_base, accel_base):
            self._push(t, IMU, self._payload[IMU](self, gyro_base, accel_base))

    def add_joints(self, t: float, q) -> None:
        """Joint positions in the robot model's (URDF) order; the sole kinematics come from the model."""
        front = self._front
        if front is not None and joints_at_once(self, front, t, q):
            return
        if self.robot is None:
            raise DrsError("add_joints needs the robot model (OnlineFilter(..., robot=log.robot_model()))")
        q = vector(q, (self.robot.nq,), "add_joints: q")
        if self._at_once():             # the reading kept, its kinematics computed with the batch's (stage)
            t = float(t)
            if self.events.accept(t, KINEMATICS):
                self._released(t, KINEMATICS, self.histories[KINEMATICS].append_joints(q.copy()))
            return
        p, n, cov_pos, cov_rot, J_pos, R = joint_kinematics(self.robot, q, self.noise["encoder"])
        # the arrays are this call's own and of the model's shapes (no check; buffered, _push copies them)
        self._push(t, KINEMATICS, KinematicsSample(p, n, cov_pos, cov_rot, J_pos, R))

    def add_feet(self, t: float, p_base_sole, quat_base_sole_wxyz=None, pos_std_m: float | None = None,
                 rot_std_rad: float = 0.01) -> None:
        """Sole positions (F, 3) and optional orientations (F, 4) in the base frame (NaN: foot without)."""
        from ..lie import quat_wxyz_to_rotation
        p = vector(p_base_sole, (self.F, 3), "add_feet: p_base_sole", nan_ok=True)
        s = float(self.noise.get("foot_position", 0.005)) if pos_std_m is None else pos_std_m
        cov = np.broadcast_to(np.eye(3) * s * s, (self.F, 3, 3))
        n = cov_r = R = None
        if quat_base_sole_wxyz is not None:
            q = vector(quat_base_sole_wxyz, (self.F, 4), "add_feet: quat", nan_ok=True)
            norm = np.linalg.norm(q, axis=1)
            bad = np.flatnonzero(np.isfinite(norm) & (np.abs(norm - 1.0) > 1e-3))
            if len(bad):
                raise DrsError(f"add_feet: quat of foot {self.setup.foot_names[bad[0]]}: norm {norm[bad[0]]:.6f} is not 1")
            R = quat_wxyz_to_rotation(q)
            n = R[..., 2]
            cov_r = np.broadcast_to(np.eye(3) * rot_std_rad ** 2, (self.F, 3, 3))
        self.add_kinematics(t, KinematicsSample(p, n, cov, cov_r, None, R))

    def add_kinematics(self, t: float, sample: KinematicsSample) -> None:
        front = self._front
        if front is None or not self._at_once_of[KINEMATICS](self, front, t, sample):
            self._push(t, KINEMATICS, self._payload[KINEMATICS](self, sample))

    def add_contacts(self, t: float, flags) -> None:
        front = self._front
        if front is None or not self._at_once_of[CONTACTS](self, front, t, flags):
            self._push(t, CONTACTS, self._payload[CONTACTS](self, flags))

    def add_foot_velocity(self, t: float, v_world) -> None:
        self._push(t, FOOT_VELOCITY, self._payload[FOOT_VELOCITY](self, v_world))

    def add_camera_pose(self, t: float, R_world_base, p_world_base, cov) -> None:
        """The base's world pose measured by the camera at t (vision.base_pose): cov (6, 6) over
        [rotation error (world, R_meas = Exp(n) R), position]."""
        self._push(t, CAMERA_POSE, self._payload[CAMERA_POSE](self, R_world_base, p_world_base, cov))

    def add_surface(self, t: float, p, q_wxyz, v, w) -> None:
        front = self._front
        if front is None or not self._at_once_of[SURFACE](self, front, t, p, q_wxyz, v, w):
            self._push(t, SURFACE, self._payload[SURFACE](self, p, q_wxyz, v, w))

    def add_foot_force(self, t: float, force_n) -> None:
        """Each foot's normal force (F,) in N (NaN: no reading): the contact probability's prior (with
        FilterConfig.contact_probability; read and unused otherwise). The contact probability needs the force
        thresholds (FilterConfig.contact_force_on_n/off_n, or the setup's "contact_force"): refused without."""
        if self.config.contact_probability and self.config.contact_force_on_n is None:
            raise SettingError("FilterConfig.contact_force_on_n", "add_foot_force with the contact probability needs "
                                                                  "the force thresholds (contact_force_on_n, "
                                                                  "contact_force_off_n, N)")
        self.add("foot_force", t, force_n)

    def flush(self) -> None:
        """Apply everything buffered (the end of a stream)."""
        self._advance(np.inf)

    def run_log(self, log, kin, progress: Callable[[float], None] | None = None, stops=None,
                on_stop: Callable[[int], None] | None = None) -> None:
        """Apply every measurement of a log (the log runner): the same rules as the streaming calls,
        without buffering (a log's streams are already in time order), in 40 slices of events
        (progress(fraction) after each). kin: the log's inputs.Kinematics, or anything with its t,
        has_orientation, n_feet and rows(j0, j1) (inputs.JointsKinematics: computed slice by slice).
        stops: increasing kinematics rows; on_stop(j) is called once row j is applied (the state then
        is the streaming filter's after that sample), e.g. to copy it."""
        if self._state is not None or self.events.pending():
            raise DrsError("run_log: the filter has already received measurements")
        if self.use_orientation and not kin.has_orientation:
            raise DrsError("run_log: the proposed variant needs sole orientations; use the position-only variant")
        if self.config.flat_feet and not getattr(kin, "has_rotation", False):
            raise SettingError("FilterConfig.flat_feet", "needs the soles' orientations (joints.csv with a URDF, or "
                                                         "feet.csv with F_qw..F_qz)")
        if kin.n_feet != self.F:
            raise DrsError(f"run_log: kinematics for {kin.n_feet} feet, the metadata names {self.F}")
        self.start_log(log)
        for h in self.histories:
            h.begin_log(log, kin)
        stamps = [t for m in self.kinds.modules if (t := m.log_times(log, kin.t)) is not None and len(t)]
        t_first, t_last = min(float(t[0]) for t in stamps), max(float(t[-1]) for t in stamps)
        edges = np.linspace(t_first, t_last, 41)
        edges[-1] = np.inf
        kinematics = self.histories[KINEMATICS]
        for w, (t_from, t_to) in enumerate(zip(edges[:-1], edges[1:])):       # 40 windows of time
            times, kinds, rows = log_events(log, kin.t, t_from, t_to, self.kinds)
            at_kin = kinds == int(KINEMATICS)
            j0, j1 = (int(rows[at_kin].min()), int(rows[at_kin].max()) + 1) if at_kin.any() else (0, 1)
            kinematics.use_rows(kin.rows(j0, j1))
            cuts, stop_rows = [], []
            if stops is not None:
                stop_at = at_kin & np.isin(rows, stops)
                cuts, stop_rows = list(np.flatnonzero(stop_at) + 1), rows[stop_at].tolist()
            rows = np.where(at_kin, rows - j0, rows)           # into this window's kinematics
            a = 0
            for b, j in zip(cuts + [len(times)], stop_rows + [None]):
                if b > a:
                    self._run(b - a, times[a:b], kinds[a:b], rows[a:b], self.outputs)
                if j is not None:
                    on_stop(j)
                a = b
            if progress is not None:
                progress((w + 1) / 40)
        kinematics.use_rows(None)
        self.events.done = (t_last, 2)

    def start_log(self, log) -> None:
        """Initialise as the log runner does at a log's first IMU sample (run_log; also a caller that takes the
        states of a run of this filter over the log from elsewhere: OnlineFixedLag.run_log)."""
        self.use_force_thresholds_of(log)
        imu = log.imu
        self._imu_span = (float(imu.t[0]), float(imu.t[-1]))
        self._start(self._init if self._init is not None else self._attitude_init(
            imu.accel_base[imu.t <= imu.t[0] + self.config.init_window_s],
            log.camera_pose is not None and len(log.camera_pose.t) > 0), float(imu.t[0]))

    def use_force_thresholds_of(self, log) -> None:
        """The contact probability's force thresholds, when the config leaves them to the log: its contact
        trigger's (contact_forces.force_trigger: metadata.json's "contact_force", else the standing weight's).
        The log runner takes them so; a caller streaming a log calls it before the filter initialises."""
        if not self.config.contact_probability or self.config.contact_force_on_n is not None or log.foot_force is None:
            return
        if self._registers is not None:
            raise DrsError("use_force_thresholds_of: before the filter initialises only")
        try:
            trigger = log.contact_trigger or force_trigger(log.foot_force, log.metadata.extra.get("contact_force"))
        except DrsError as exc:
            raise SettingError("FilterConfig.contact_probability", f"its force thresholds: {exc}") from None
        self._use_trigger(trigger)

    def _use_trigger(self, trigger) -> None:
        """The contact probability's force thresholds from a contact_forces.ForceTrigger (the config and the
        loop's configuration array)."""
        self.config = replace(self.config, contact_force_on_n=trigger.on_n, contact_force_off_n=trigger.off_n)
        self._config_array = engine_config(self.config, self.noise, self.use_orientation, self.F)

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
        return self.histories[KINEMATICS].last

    @property
    def last_step(self):
        """The contact model's step (support.SupportStep / contacts.ColumnsStep) at the latest applied
        kinematics sample (None: skipped, before the first IMU sample)."""
        self._process_pending()
        self._read_kept_step()
        return self._last_step

    @property
    def last_p_contact(self) -> np.ndarray:
        """(F,) the measured contacts' probability at the latest applied kinematics sample (1: not computed,
        FilterConfig.contact_probability off, or the foot not measured)."""
        self._process_pending()
        self._read_kept_step()
        return self._last_p_contact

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
        self._process_pending()                 # once: the state and registers below are then current
        st, registers = self._state, self._registers
        if st is None:
            return None
        t_est = registers.sf.item(rg.F_T_CUR)
        if t is not None and t > t_est and registers.si[rg.I_HELD]:
            held = self.histories[IMU].sample(int(registers.si[rg.I_HELD_ROW]))
            st = st.copy()
            reg = registers.copy()
            engine.predict(st.d, st.P, (st.R, st.v, st.p, st.bias_array, st.Rf),
                           reg.loop(self._config_array, self.g, self.u_belt, self.surface.up), self._streams(),
                           held[0], held[1], t - t_est)
            t_est = t
        d, foot = self.contacts.reported(st, registers)
        return OnlineEstimate(t_est, st.R.copy(), st.v.copy(), st.p.copy(), d.copy(),
                              None if st.bias is None else st.bias.copy(),
                              self.contacts.reported_covariance(st, 18 if self.with_bias else 12), foot)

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
        return self.histories[IMU].sample(int(reg.si[rg.I_HELD_ROW]))

    @property
    def stats(self) -> FilterStats:
        """What the run counted so far (stats.FilterStats)."""
        reg = self.registers
        if reg is None:
            return FilterStats(late_rejected=dict(self.events.late_rejected))
        fields, innovations, extra = {}, {}, {}
        for m in self.kinds.modules:
            for i, name in enumerate(m.COUNTERS):
                fields[name] = int(reg.counts[m.CODE, i])
            for i, name in enumerate(m.FLOAT_COUNTERS):
                fields[name] = float(reg.fcounts[m.CODE, i])
            for i, name in enumerate(m.INNOVATIONS):
                nis, logdet, rows = reg.innovations[m.CODE, i]
                innovations[name] = (float(nis), float(logdet), int(rows))
        for name in [k for k in fields if k not in FilterStats.__dataclass_fields__]:
            extra[name] = fields.pop(name)          # a kind's counters that FilterStats has no field for
        si, sf = reg.si, reg.sf
        return FilterStats(**fields, fallback_steps=int(si[rg.I_FALLBACK]), nis_sum=float(sf[rg.F_NIS_SUM]),
                           nis_dof=int(si[rg.I_NIS_DOF]), late_rejected=dict(self.events.late_rejected),
                           contacts=self.contacts.counts(reg), innovations=innovations, extra=extra)

    @property
    def nis_per_dof(self) -> float:
        """Normalised innovation squared per innovation dimension (about 1 when the noise model fits)."""
        return self.stats.nis_per_dof

    # ------------------------------------------------------------------ internals
    def _at_once(self) -> bool:
        """Whether a measurement arriving now is released at once (no tolerance, initialised, nothing buffered)."""
        return self.tolerance_s == 0.0 and self._state is not None and not self.events.pending()

    def _push(self, t: float, kind: int, payload) -> None:
        t = float(t)
        if self._at_once():
            if self.events.accept(t, kind):      # released at once, nothing buffered to order it against
                self._released(t, kind, self.histories[kind].append(t, payload))
            return
        newer = t > self.events.newest
        if not self.events.push(t, kind, _owned(payload)):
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
        if self._front is None and self.tolerance_s == 0.0 and self.recorder is None:
            # everything buffered is released (a failed release leaves the rest buffered: no front until it is
            # released); from now on nothing is buffered (front.py)
            self._front = Front(self.events, self._batch)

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
            pending = sorted(self.events.pending(), key=lambda e: e[0])
            accel = np.array([e[4][1] for e in pending if e[3] == IMU and e[0] <= t0 + window])
            self._check_start(pending, accel, t0 + window)
            init = self._attitude_init(accel, any(e[3] == CAMERA_POSE for e in pending))
        self._start(init, t0)
        return True

    def _check_start(self, pending: list, accel_base: np.ndarray, t_end: float) -> None:
        """The first init_window_s of the streams against each other and the setup, as a log is checked
        before estimating (log_checks): gravity against the specific force, the feet in contact below the
        IMU. A DrsError naming what disagrees (the streaming filter would run on, wrong)."""
        from ..log_checks import feet_above_imu_problem, gravity_problem
        if len(accel_base) == 0:
            return
        problem = gravity_problem(self.g, float(np.linalg.norm(accel_base, axis=1).mean()), "add_imu")
        if problem:
            raise DrsError(f"SensorSetup: {problem}")
        flags, p, down = None, [], []
        for e in pending:
            if e[0] > t_end:
                break
            if e[3] == CONTACTS:
                flags = e[4]
            elif e[3] == KINEMATICS and flags is not None:
                p.append(e[4].p_base_sole)
                down.append(flags)
        problem = feet_above_imu_problem(accel_base.mean(axis=0), np.array(p), np.array(down)) if p else None
        if problem:
            raise DrsError(f"add_imu against add_kinematics: {problem}")

    def _attitude_init(self, accel_base: np.ndarray, camera: bool) -> InitialState:
        """The initial state without one given: roll and pitch from the mean specific force of the first
        init_window_s of IMU samples (N, 3); with camera base poses coming (camera), the position prior
        of not knowing where the robot stands (config.unknown_position_std_m; config.position_is_observed)."""
        return attitude_initial_state(attitude_from_specific_force(accel_base.mean(axis=0), self.g), self.config,
                                      self.with_bias, self.config.unknown_position_std_m if camera else None)

    def _start(self, init: InitialState, t0: float) -> None:
        M = init.R.shape[0]
        if self.with_bias and init.bias is None:          # biases estimated from zero
            init = InitialState(init.R, init.v, init.p, init.P0, np.zeros((M, 6)))
        elif not self.with_bias and init.bias is not None:
            raise DrsError("initial state: biases given but not estimated (FilterConfig.estimate_bias or the "
                           "metadata's bias noise)")
        self.initial_state = init
        self._state = st = self.contacts.initial_state(init, self.with_bias)
        if self.config.flat_feet:
            self._state = st = with_flat_foot(st)
        self._registers = reg = EngineRegisters.start(self.F, t0, len(self.kinds), M)
        # as the compiled loop takes them (the arrays are updated in place; d and P go apart: they change size)
        self._grouped_state = (st.R, st.v, st.p, st.bias_array, st.Rf)     # registers.LoopState's fields
        self._grouped_registers = reg.loop(self._config_array, self.g, self.u_belt, self.surface.up)
        self._args.clear()

    def _streams(self) -> tuple:
        """Each kind's arrays as the compiled functions read them (streams[code]); the loop's are kept in its LoopArgs
        (_loop_args)."""
        return tuple(h.arrays() for h in self.histories)

    def _run(self, n_events, times, kinds, rows, outputs, n_imu=0, n_kin=0) -> "FilterOutputs":
        """The compiled loop over the first n_events events; outputs: rows from the run's start, else
        (None) rows of this batch of n_imu IMU and n_kin kinematics samples in scratch outputs; returns the
        outputs written."""
        st, reg = self._state, self._registers
        si = reg.si
        if outputs is not None:
            si[I_BASE_IMU] = si[I_BASE_KIN] = 0
            out = outputs
        else:
            si[I_BASE_IMU], si[I_BASE_KIN] = si[I_N_IMU], si[I_N_KIN]
            out = self._scratch_outputs(n_imu, n_kin)
        args, args_key = self._loop_args(out)
        try:
            if self._loop_entry is not None and times is self._batch.t:
                # (the batch's arrays never change type: the key is the LoopArgs' numba type)
                replaced = self._loop_entry(args_key, (n_events, times, kinds, rows, args))
            else:
                replaced = self._loop(n_events, times, kinds, rows, args)
            if replaced:                # (a contact column added or removed)
                st.d, st.P = args.d_and_P()
        except ValueError as exc:      # the kernel's numerical failures (kernel.update: S not positive definite)
            raise DrsError(f"filter: {exc} between t = {times[0]:.6f} s and {times[n_events - 1]:.6f} s") from None
        return out

    def _loop_args(self, out: "FilterOutputs") -> tuple:
        """(the loop's LoopArgs of the state, the registers, the streams and these outputs, its numba type: the key
        of its compiled call). Kept, one per outputs object, while none of their arrays is replaced (a history's
        buffer: Growing.epoch; d or P: new ones after a contact change, made again from the state's so that numba's
        arrays have their Python owners); another registry's streams are built at every call (_streams), so are its
        LoopArgs."""
        st = self._state
        kept = self._args.get(id(out)) if self._args_epoch == Growing.epoch and self.kinds is REGISTRY else None
        if kept is not None and kept[2] is st.d and kept[3] is st.P:
            return kept[0], kept[1]
        if self._args_epoch != Growing.epoch:
            self._args.clear()
            self._args_epoch = Growing.epoch
        args = loop_args(st.d, st.P, self._grouped_state, self._grouped_registers, self._streams(), out.loop())
        self._args[id(out)] = kept = (args, args_type(args), st.d, st.P, out)     # (out kept: its id stays its own)
        return kept[0], kept[1]

    def _scratch_outputs(self, n_imu: int, n_kin: int) -> "FilterOutputs":
        """Outputs for a batch of released events (without `outputs`): grown as needed, reused; a batch with
        kinematics takes the other of the two."""
        if n_kin:
            self._scratch_k ^= 1
        sc = self._scratch[self._scratch_k]
        if sc is None or len(sc.support) < max(n_imu, 1) or len(sc.st_foot) < max(n_kin, 1):
            size = max(8, n_imu, n_kin)
            self._args.pop(id(sc), None)                     # (the LoopArgs of the outputs replaced)
            sc = self._scratch[self._scratch_k] = FilterOutputs(size, size, self._state.n_trials, self.with_bias,
                                                                10 ** 9, True, self.F, 10 ** 9)
            sc.cov_slot[:] = sc.std_slot[:] = -1        # no covariance kept: estimate() reads the state's
        return sc

    def _apply(self, t: float, kind: int, payload) -> None:
        """A released measurement: into its kind's history (contacts and kinematics: the batch's rows),
        then through the loop, at once with a recorder (it is called after each IMU and kinematics
        sample), else with the next state query."""
        self._released(t, int(kind), self.histories[kind].append(t, payload))

    def _released(self, t: float, kind: int, row: int) -> None:
        """A released measurement in its history's row: into the batch (through the loop at once with a recorder)."""
        self._batch.add(t, kind, row)
        if self.recorder is not None:
            self._process_pending()

    def _compact_imu(self) -> None:
        """Streaming: keep only the held IMU sample once every released event went through the loop."""
        reg, imu = self._registers, self.histories[IMU]
        if self.outputs is None and imu.gyro.n > 1024 and reg.si[rg.I_HELD]:
            reg.si[rg.I_HELD_ROW] = imu.compact(int(reg.si[rg.I_HELD_ROW]))

    def _process_pending(self) -> None:
        """The batch of released events through the loop in one call."""
        batch = self._batch
        sizes = batch.sizes.tolist()            # (the number of events, then of each kind's: EventBatch)
        n = sizes[0]
        if n == 0:
            return
        si = self._registers.si
        out, recorder = self.outputs, self.recorder
        n_imu, n_kin = si.item(I_N_IMU), si.item(I_N_KIN)
        n_kin_batch = sizes[1 + KINEMATICS]
        if recorder is not None:
            first_t, first_kind = float(batch.t[0]), int(batch.kind[0])
        try:
            for h in self._staged:
                h.stage()
            written = self._run(n, batch.t, batch.kind, batch.row, out, sizes[1 + IMU], n_kin_batch)
        except BaseException:
            self._read_kept_step()          # the latest applied sample's rows, in the outputs this batch did not take
            raise
        finally:
            batch.clear()
            for h in self._per_batch:
                h.clear()
        if n_kin_batch:     # the contact model's step and probability of the latest sample, read when asked
            self._kept_step = (written, n_kin + n_kin_batch - 1 if out is not None else n_kin_batch - 1)
        self._compact_imu()
        if recorder is not None:                # one event
            if first_kind == IMU and si[I_N_IMU] > n_imu:
                self.recorder.imu(n_imu, first_t, self)
            elif first_kind == KINEMATICS and si[I_N_KIN] > n_kin:
                self.recorder.kinematics(n_kin, first_t, self)

    def _read_kept_step(self) -> None:
        """last_step and last_p_contact from the outputs' rows of the latest kinematics sample (kept until asked: the
        next batch with kinematics writes the other scratch outputs)."""
        if self._kept_step is not None:
            kept, j = self._kept_step
            self._last_step = self.contacts.recorded_step(kept, j)
            self._last_p_contact = kept.st_p_contact[j].copy()
            self._kept_step = None
