"""Fixed-lag smoothing online: a window of the last lag_s seconds of keyframes solved by iSAM2,
fed keyframe by keyframe as the data arrive, with the InEKF front end's estimate as the window's prior.

`OnlineFixedLag` takes the same measurements as the online filter (it runs one as its
front end): as the front end applies each kinematics sample, the KeyframeSelector decides
keyframes and the GraphBuilder adds each keyframe's factors and variables (initial values
from the front end) once the IMU sample after it is in. Two outputs: `online`, the estimate
of X_k when it is the newest (at t_k, what a robot has at that time), and `lagged`, the
estimate of X_k once it is lag_s old (smoothed by lag_s of later data).
`smooth_fixed_lag` runs a log through it offline (`run_log`: the same keyframes, factors and updates
as streaming the log, tested, without the per-sample streaming calls).

The window: new keyframes are added to a gtsam.ISAM2 incrementally (only the top of its
Bayes tree is re-eliminated). Once the window spans lag_s + restart_every_s, the next window
starts at the first keyframe k0 no older than lag_s (a new ISAM2, filled with the factors among
the kept keyframes restart_chunk keyframes per update, ordered in time so that each update
re-eliminates less of its tree, then swapped in) and holds, as the
prior of X_k0 (and of the bias B when it is estimated) and of its support points, the front
end's estimate and covariance at t_k0, which summarise every measurement up to t_k0 (so
keyframe k0's own leg-kinematics and normal factors are left out); with flat feet the sole
orientation in force at k0 stays in the window without a prior (the front end has none), held by
the flat-foot factors from k0 on. Why not GTSAM's
IncrementalFixedLagSmoother: it marginalises one keyframe per update, which re-eliminates the
whole window every time (3.6 ms an update at 50 Hz keyframes), and its marginal factors stay
linearised at the estimates of the moment they were made, in NavState's body-frame chart,
so that a yaw corrected later leaves them wrong (the online yaw was 1.1-1.2x the filter's).
The filter's right-invariant error is the chart its covariance is valid in whatever the yaw: the
window's prior is that Gaussian in that chart (factors/invariant_prior.py, window_prior).
QR factorisation: GTSAM's Cholesky stops as "indeterminate" on short IMU factors here.
Covariances: ISAM2's marginal of X_k, for the output that is written.
"""
from __future__ import annotations

import bisect
import time
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Callable

import gtsam
import numpy as np

from ..errors import DrsError, SettingError
from ..inekf.config import InitialState, estimates_bias, resolve_noise
from ..inekf.contact_models.columns import STEP_TYPES
from ..inekf.registers import FilterOutputs, ring_row_bytes
from ..inekf.inputs import require_contact_velocity_source
from ..inekf.online import OnlineFilter
from ..inekf.setup import SensorSetup
from ..streams import WalkingLog
from ..options import Covariances, EstimatesOutput
from ..factors.invariant_prior import invariant_prior_factor
from .batch import SmootherResult, check_imu_noise, front_end_kinematics, front_end_run, world_std
from ..inekf.state import FilterState, sl_d
from .graph import B, D, O, X, GraphBuilder, GraphData, KeyframeSelector, SmootherConfig, is_event
from .stats import FixedLagStats


@dataclass
class KeyframeEstimate:
    """The fixed-lag smoother's online estimate of one keyframe."""

    t: float
    R: np.ndarray            # (3, 3)
    v: np.ndarray            # (3,)
    p: np.ndarray            # (3,)
    d: np.ndarray            # (3,) support point (NaN: none)
    bias: np.ndarray | None  # (6,)
    cov_nav: np.ndarray | None   # (9, 9) NavState [dR, dp, dv] (body), when computed
    update_s: float          # wall time of the smoother update
    iterations: int


class OnlineFixedLag:
    """The streaming fixed-lag smoother (module docstring); the add_* methods are the online filter's."""

    def __init__(self, setup: SensorSetup, config: SmootherConfig = SmootherConfig(), lag_s: float = 1.0,
                 init: InitialState | None = None, robot=None, tolerance_s: float = 0.0,
                 covariances: EstimatesOutput | str | None = EstimatesOutput.ONLINE,
                 cov_every: int = 10, front_outputs: FilterOutputs | None = None, keep_lagged: bool = True):
        if init is not None and init.R.shape[0] != 1:
            raise DrsError("the smoother runs one trial at a time")
        if not (config.fixed_lag_heading_std_rad == 0 or config.fixed_lag_heading_std_rad >= 1e-4):
            raise DrsError(f"fixed-lag: heading_std_rad must be 0 (the filter's heading std alone) or at least "
                           f"1e-4 rad, got {config.fixed_lag_heading_std_rad}")
        if config.fixed_lag_restart_chunk < 2 or not config.fixed_lag_restart_every_s >= 0:
            raise DrsError("fixed-lag: restart_chunk must be at least 2 keyframes (else the next window never "
                           f"catches up) and restart_every_s >= 0, got {config.fixed_lag_restart_chunk} and "
                           f"{config.fixed_lag_restart_every_s}")
        if covariances is not None:             # the output whose keyframes get marginal covariances
            covariances = EstimatesOutput.of(covariances, "OnlineFixedLag.covariances")
        self.config, self.lag_s, self.covariances, self.cov_every = config, lag_s, covariances, cov_every
        self.filter = f = OnlineFilter(setup, config.filter, init, robot, tolerance_s, recorder=self,
                                       outputs=front_outputs)
        self.noise = resolve_noise(f.setup, config.filter)
        check_imu_noise(self.noise)
        self.data = GraphData(f.F, f.setup.gravity, config.filter.foot_velocity_max_gap_s)
        self.data.surface, self.data.fv, self.data.camera = f.surface, f.fv, f.camera   # the front end's histories
        self.selector = KeyframeSelector(config.keyframe_hz)
        self.builder: GraphBuilder | None = None
        self.params = gtsam.ISAM2Params()
        self.params.setFactorization("QR")              # Cholesky stops as indeterminate (docstring)
        self.params.setRelinearizeThreshold(config.isam2_relinearize_threshold)
        self.params.relinearizeSkip = config.isam2_relinearize_skip
        self.isam = gtsam.ISAM2(self.params)
        self.k0 = 0                                      # the window's first keyframe
        self.restarts = 0
        self.shadow: _Shadow | None = None               # the next window while it is built
        self._front_state: dict[int, tuple] = {}          # undecided kinematics sample -> (front end's state, feet)
        self._prior_of: dict[int, tuple] = {}             # keyframe in the window -> the same (window_prior's input)
        self._d_in_force: dict[int, dict[int, int]] = {}  # keyframe in the window -> {foot: its D key}
        self._new_factors: dict[int, gtsam.NonlinearFactorGraph] = {}   # keyframe in the window -> its own factors
        self._d_start: list[int] = []                     # keyframe -> its first D index
        self._o_start: list[int] = []                     # flat feet: keyframe -> its first O index
        self._o_in_force: dict[int, int] = {}              # flat feet: keyframe in the window -> its O key (-1)
        self._sole_rotation = None                        # flat feet: (j, foot) -> bR_f (run_log)
        self._ready: list[int] = []                      # keyframes waiting for the IMU sample after them
        self.keyframes: list[KeyframeEstimate] = []      # online: each keyframe when it was the newest
        self.lagged: list[KeyframeEstimate] = []         # lagged: each keyframe once it is lag_s old
        self.keep_lagged = keep_lagged                   # False: the lagged output is not read (none kept)
        self.on_keyframe = None                          # optional callback(KeyframeEstimate)
        self.progress = None                             # (callback(stage, fraction), n_imu, every)

    # measurements in: the front end's streaming API ---------------------------
    def add_imu(self, t: float, gyro_base, accel_base) -> None:
        self.filter.add_imu(t, gyro_base, accel_base)

    def add_joints(self, t: float, q) -> None:
        self.filter.add_joints(t, q)

    def add_feet(self, t: float, p_base_sole, quat_base_sole_wxyz=None, **kwargs) -> None:
        self.filter.add_feet(t, p_base_sole, quat_base_sole_wxyz, **kwargs)

    def add_kinematics(self, t: float, sample) -> None:
        self.filter.add_kinematics(t, sample)

    def add_contacts(self, t: float, flags) -> None:
        self.filter.add_contacts(t, flags)

    def add_foot_velocity(self, t: float, v_world) -> None:
        self.filter.add_foot_velocity(t, v_world)

    @property
    def kinds(self):
        """The measurement kinds its front end takes (inekf.kinds.MeasurementKinds)."""
        return self.filter.kinds

    def add_surface(self, t: float, p, q_wxyz, v, w) -> None:
        self.filter.add_surface(t, p, q_wxyz, v, w)

    def add_camera_pose(self, t: float, R_world_base, p_world_base, cov) -> None:
        self.filter.add_camera_pose(t, R_world_base, p_world_base, cov)

    def add_foot_force(self, t: float, force_n) -> None:
        self.filter.add_foot_force(t, force_n)

    # the front end's recorder ------------------------------------------------
    def imu(self, i: int, t: float, f: OnlineFilter) -> None:
        g, a = f.held_imu
        self.data.imu_t.append(t)
        self.data.gyro.append(g)
        self.data.accel.append(a)
        self.data.has_fv = len(f.fv) > 0
        while self._ready and self.data.kin_t.a[self._ready[0]] < t:
            self._keyframe(self._ready.pop(0))
        if self.progress is not None and i % self.progress[2] == 0:
            self.progress[0]("fixed-lag", i / self.progress[1])

    def kinematics(self, j: int, t: float, f: OnlineFilter) -> None:
        kin = f.last_kinematics
        self.data.add_kinematics(t, kin.p_base_sole, kin.cov_pos, kin.n_base_sole, kin.cov_rot, kin.J_pos)
        step = f.last_step
        if step is None:                                  # before the first IMU sample: not a keyframe
            self.data.add_schedule(STEP_TYPES[f.config.contacts].skipped(f.F), np.ones(f.F))
            self.data.add_front(np.full((3, 3), np.nan), np.full(3, np.nan), np.full(3, np.nan))
            return
        self.data.add_schedule(step, f.last_p_contact)
        st = f.state
        self.data.add_front(st.R[0], st.v[0], st.p[0])
        self._front_state[j] = (_snapshot(st), f.contacts.column_feet(st, f.registers))   # mapped if a keyframe
        self._ready += self.selector.push(j, t, is_event(step))
        undecided = min([j] + self._ready + ([self.selector.pending[0]] if self.selector.pending else []))
        while next(iter(self._front_state)) < undecided:        # samples that will never be keyframes
            del self._front_state[next(iter(self._front_state))]

    # -------------------------------------------------------------------------
    def run_log(self, log: WalkingLog, kin, front) -> None:
        """A whole log offline: the keyframes, factors and updates of streaming it (each keyframe's
        update reads data only up to the IMU sample after it), without the per-sample streaming calls.
        front: run_filter over the log with states_at_kinematics (the contact schedule and states at
        the kinematics samples); the front end's whole state where a window starts comes from that run when it
        kept them (its keeper a WindowStates of this config and lag, as smooth_fixed_lag runs it), else from a run
        of this smoother's own front end that stops there. (In the first case that front end, self.filter, is only
        initialised: its state and stats are the start's; the run's are front's.)"""
        from .batch import front_keyframe_decisions, graph_data, sole_rotations_of
        if self.builder is not None or self.data.kin_t.n:
            raise DrsError("run_log: the fixed-lag smoother has already received measurements")
        if self.config.flat_feet:
            self._sole_rotation = sole_rotations_of(log, self.config)
        self.data = data = graph_data(log, kin, front, self.config.filter)
        kept = front.kept if isinstance(front.kept, WindowStates) and front.kept.holds(self.config, self.lag_s) else None
        decisions = front_keyframe_decisions(kin.t, log.imu.t[0], front, self.config.keyframe_hz)
        keyframes = [j for j, _ in decisions]
        # what streaming has received when it adds each keyframe: the IMU sample after the sample that
        # decided it, and every surface, foot-velocity and camera sample up to that time (the end: all)
        imu_t = log.imu.t
        n_imu = np.array([np.searchsorted(imu_t, kin.t[jd], side="right") + 1 if jd >= 0 else len(imu_t) + 1
                          for _, jd in decisions])
        t_in = np.where(n_imu <= len(imu_t), imu_t[np.minimum(n_imu, len(imu_t)) - 1], np.inf)
        n_surface = np.searchsorted(log.surface.t, t_in, side="right")
        n_fv = (np.searchsorted(log.foot_velocity.t, t_in, side="right") if log.foot_velocity is not None
                else np.zeros(len(decisions), int))
        n_cam = (np.searchsorted(log.camera_pose.t, t_in, side="right") if log.camera_pose is not None
                 else np.zeros(len(decisions), int))
        camera_arrays = (data.camera.t, data.camera.R, data.camera.p, data.camera.cov)
        n_imu = np.minimum(n_imu, len(imu_t))
        imu_arrays = (data.imu_t, data.gyro, data.accel)
        surface_arrays = (data.surface.t, data.surface.p, data.surface.v, data.surface.w, data.surface.R,
                          data.surface.n_sum)
        f, states = self.filter, {}

        def keep(j: int) -> None:
            st = f.state
            states[j] = (_snapshot(st), f.contacts.column_feet(st, f.registers))

        # the front end's full state is read only where a window starts (its prior): copied while the front end ran
        # (WindowStates), else from a run of this smoother's own front end that stops there only
        starts = window_starts(kin.t[keyframes], self.lag_s, self.config.fixed_lag_restart_every_s,
                               self.config.fixed_lag_restart_chunk)
        stops = np.asarray(keyframes, dtype=int)[starts]
        if kept is not None:
            states = {int(j): kept.states[int(j)] for j in stops}
            f.start_log(log)
        else:
            f.run_log(log, kin, stops=stops, on_stop=keep)
        every = max(1, len(keyframes) // 40)
        for n, j in enumerate(keyframes):
            _set_counts(imu_arrays, n_imu[n])
            _set_counts(surface_arrays, n_surface[n])
            _set_counts((data.fv.t, data.fv.v), n_fv[n])
            _set_counts(camera_arrays, n_cam[n])
            data.has_fv = bool(n_fv[n])
            has_state = j in states
            if has_state:
                self._front_state[j] = states.pop(j)
            self._keyframe(j, state_kept=has_state)
            if self.progress is not None and n % every == 0:
                self.progress[0]("fixed-lag", n / len(keyframes))
        self._lag_out_window()

    def flush(self) -> None:
        """The end of the stream: apply everything buffered and add the last keyframes."""
        self.filter.flush()
        n = self.data.kin_t.n
        if n:
            self._ready += [j for j in self.selector.flush(n - 1, float(self.data.kin_t.a[-1]))
                            if self.data.front_R.a[j, 0, 0] == self.data.front_R.a[j, 0, 0]]
        while self._ready:
            self._keyframe(self._ready.pop(0))
        self._lag_out_window()

    def _lag_out_window(self) -> None:
        """At the end: the window's keyframes, in their final state, as lagged estimates."""
        if not self.keep_lagged:
            return
        for k in range(len(self.lagged), len(self.keyframes)):
            self.lagged.append(self._estimate_of(k, 0, EstimatesOutput.LAGGED))

    def estimate(self) -> KeyframeEstimate | None:
        """The newest keyframe's online estimate (None before the first keyframe)."""
        return self.keyframes[-1] if self.keyframes else None

    def lagged_estimate(self) -> KeyframeEstimate | None:
        """The newest lagged estimate: of the latest keyframe that is lag_s old (None before one is, or without
        keep_lagged)."""
        return self.lagged[-1] if self.lagged else None

    def _estimate_of(self, k: int, iterations: int, output: str, nav: gtsam.NavState | None = None) -> KeyframeEstimate:
        """The smoother's current estimate of keyframe k (in the window) for one output ("online" or
        "lagged"), with its covariance on every cov_every-th keyframe when that output carries them
        (nav: X_k's, when the caller has just computed it)."""
        b, sm = self.builder, self.isam
        nav = sm.calculateEstimateNavState(X(k)) if nav is None else nav
        d_key = b.d_key_of[k]
        d = sm.calculateEstimatePoint3(int(d_key)) if d_key >= 0 else np.full(3, np.nan)
        bias = None
        if b.with_bias:
            bb = sm.calculateEstimateConstantBias(B)
            bias = np.concatenate([bb.gyroscope(), bb.accelerometer()])
        cov = sm.marginalCovariance(X(k)) if self.covariances == output and k % self.cov_every == 0 else None
        return KeyframeEstimate(b.t_kf[k], nav.attitude().matrix(), nav.velocity(), nav.position(), np.asarray(d),
                                bias, cov, 0.0, iterations)

    def _keyframe(self, j: int, state_kept: bool = True) -> None:
        """Keyframe j's factors, update and estimates (state_kept: the front end's state at j was kept, as
        streaming keeps it at every keyframe and run_log where a window starts)."""
        f = self.filter
        if self.builder is None:
            if self.config.flat_feet and self._sole_rotation is None:
                raise SettingError("SmootherConfig.flat_feet", "a whole log only (smooth_fixed_lag, run_log): its "
                                                               "factors read the log's soles' rotations")
            P0 = f.initial_state.P0[0]
            b0 = None if f.initial_state.bias is None else f.initial_state.bias[0]
            self.builder = GraphBuilder(self.data, self.config, self.noise, f.g, f.u_belt, f.config.contacts == "all",
                                        f.with_bias, P0, b0)
            self.builder.sole_rotation = self._sole_rotation
        b = self.builder
        self._d_start.append(b.n_d)
        self._o_start.append(b.n_o)
        k = b.add_keyframe(j)
        if state_kept:
            self._prior_of[k] = self._front_state.pop(j)  # a window's prior if one starts there
        self._d_in_force[k] = dict(b.chains) if b.multi else ({b.cur_foot: b.cur_key} if b.cur_key >= 0 else {})
        self._o_in_force[k] = b.cur_o
        self._new_factors[k] = b.new_factors               # (the next window takes them from here)
        t0 = time.perf_counter()
        _update(self.isam, b.t_kf[k], b.new_factors, b.new_values)
        nav = self.isam.calculateEstimateNavState(X(k))
        moved = b.new_values.atNavState(X(k)).localCoordinates(nav)
        iterations = 1
        for _ in range(self.config.fixed_lag_iterations - 1):
            # another linearisation while the newest attitude still moves (far from the front end's)
            if np.linalg.norm(moved[:3]) < self.config.fixed_lag_relinearize_rad:
                break
            _update(self.isam, b.t_kf[k])
            nav_new = self.isam.calculateEstimateNavState(X(k))
            moved = nav.localCoordinates(nav_new)
            nav = nav_new
            iterations += 1
        t_kf = b.t_kf
        while self.keep_lagged and len(self.lagged) < k and t_kf[len(self.lagged)] <= t_kf[k] - self.lag_s:
            self.lagged.append(self._estimate_of(len(self.lagged), 0, EstimatesOutput.LAGGED))
        out = self._estimate_of(k, iterations, EstimatesOutput.ONLINE, nav)
        if self.shadow is None and _restart_due(t_kf, k, self.k0, self.lag_s, self.config.fixed_lag_restart_every_s):
            self.shadow = self._start_shadow(k)
        if self.shadow is not None:
            self._grow_shadow(k)
        out.update_s = time.perf_counter() - t0
        self.keyframes.append(out)
        if self.on_keyframe is not None:
            self.on_keyframe(out)

    def _d_range(self, m: int, end: int, k: int) -> range:
        """The D indices created at keyframes m .. end - 1 (k: the newest keyframe)."""
        return range(self._d_start[m], self._d_start[end] if end <= k else self.builder.n_d)

    def _o_range(self, first: int, end: int, k: int) -> range:
        """The O indices from first to those created before keyframe end (k: the newest keyframe)."""
        return range(first, self._o_start[end] if end <= k else self.builder.n_o)

    def _start_shadow(self, k: int) -> "_Shadow":
        """The next window, from the first keyframe no older than lag_s at keyframe k: a new ISAM2 with
        the front end's prior on that keyframe (module docstring), its keyframes added by _grow_shadow."""
        b = self.builder
        k0 = _window_start(b.t_kf, k, self.k0, self.lag_s)
        graph = gtsam.NonlinearFactorGraph()
        st, feet = self._prior_of[k0]
        graph.add(window_prior(st, feet, X(k0), B if b.with_bias else None, self._d_in_force[k0],
                               self.config.fixed_lag_heading_std_rad, -np.asarray(self.filter.g, float)))
        if not b.with_bias:
            graph.add(b.graph.at(0))                     # the fixed bias's prior
        d_min = self._d_start[k0]
        o_key_in_force = self._o_in_force[k0]      # flat feet: the sole orientation in force stays, without prior
        o_min = gtsam.Symbol(o_key_in_force).index() if o_key_in_force >= 0 else self._o_start[k0]
        in_force = self._d_in_force[k0]
        prior_keys = {X(k0)} | {in_force[f] for f in feet if f in in_force}
        # support points created at k0 that no later factor uses (the old foot's at a switch, a foot
        # lifting off): their readings, too, are in the front end's estimate at k0
        created = {D(n) for n in self._d_range(k0, k0 + 1, k)}
        dead = created - set(in_force.values())
        used = set()
        own = self._new_factors[k0]
        for i in range(own.size()):
            factor = own.at(i)                           # keyframe k0's factors that stay in the window
            keys = set(factor.keys())
            if keys <= prior_keys | dead:
                continue                                 # its readings are in the front end's prior
            if all(_kept(key, k0, d_min, o_min) for key in keys):
                graph.add(factor)
                used |= keys
        return _Shadow(gtsam.ISAM2(self.params), k0, k0, graph, dead - used, o_min)

    def _grow_shadow(self, k: int) -> None:
        """Add the next keyframes (at most restart_chunk per update) to the shadow window, from the
        current window's estimates; once it holds keyframe k it becomes the window."""
        b, sh = self.builder, self.shadow
        last = _chunk_end(sh.next_k, k, self.config.fixed_lag_restart_chunk)
        for m in range(max(sh.next_k, sh.k0 + 1), last):
            sh.pending.push_back(self._new_factors[m])
        navs = [X(m) for m in range(sh.next_k, last)]
        points = [D(n) for n in self._d_range(sh.next_k, last, k) if D(n) not in sh.unused]
        rotations = [O(n) for n in self._o_range(sh.o_min if sh.next_k == sh.k0 else self._o_start[sh.next_k], last, k)]
        # the current window's estimates of the chunk's variables (B with the first chunk)
        values = self.isam.calculateEstimate().extract(navs + points + rotations + ([B] if sh.next_k == sh.k0 else []))
        order = gtsam.ISAM2UpdateParams()
        order.constrainedKeys = self._chunk_groups(sh.next_k, last, navs, points, rotations)
        _update(sh.isam, b.t_kf[k], sh.pending, values, order)
        sh.pending = gtsam.NonlinearFactorGraph()
        sh.next_k = last
        if last == k + 1:
            for m in range(self.k0, sh.k0):
                self._new_factors.pop(m, None)
                self._prior_of.pop(m, None)
                self._d_in_force.pop(m, None)
                self._o_in_force.pop(m, None)
            self.isam, self.k0, self.shadow = sh.isam, sh.k0, None
            self.restarts += 1

    def _chunk_groups(self, first: int, last: int, navs, points, rotations) -> gtsam.KeyGroupMap:
        """iSAM2's elimination order of the next window's keyframes first .. last - 1 (their keys navs, points,
        rotations): keyframe by keyframe in time, then B and the sole orientations (which span many keyframes),
        so that the newest keyframe's variables end at the Bayes tree's root and the next update re-eliminates
        less (iSAM2 orders all of an update's keys as one group otherwise: 24 variables re-eliminated per update
        instead of 41 on a 30 s log, the same factors). Groups are 0 .. last - first, each holding a keyframe's X
        (B the last): every X and B of the chunk are among the variables ordered (their IMU factors are new), so
        each group is below their number, as CCOLAMD requires; iSAM2 drops the keys it does not reorder."""
        groups = gtsam.KeyGroupMap()
        for g, key in enumerate(navs):   # X(first), X(first + 1), ...
            groups.insert2(key, g)
        for key in points:               # created at the keyframe whose first D index it is at or after
            groups.insert2(key, bisect.bisect_right(self._d_start, gtsam.Symbol(key).index()) - 1 - first)
        in_force = {self._o_in_force[m] for m in range(first, last)} - {-1}     # (some from an earlier chunk)
        for key in {*rotations, *in_force, B}:   # a support phase's sole orientation spans its keyframes, as B all
            groups.insert2(key, last - first)
        return groups


def _restart_due(t_kf, k: int, k0: int, lag_s: float, every_s: float) -> bool:
    """Whether the next window starts at keyframe k (the window starting at k0 spans lag_s + every_s)."""
    return t_kf[k] - t_kf[k0] > lag_s + every_s


def _window_start(t_kf, k: int, k0: int, lag_s: float) -> int:
    """The next window's first keyframe, started at keyframe k: the first no older than lag_s."""
    while t_kf[k0] < t_kf[k] - lag_s:
        k0 += 1
    return k0


def _chunk_end(next_k: int, k: int, chunk: int) -> int:
    """The keyframe after the last one the next window takes in at keyframe k (k + 1: it is complete)."""
    return min(next_k + chunk, k + 1)


def window_starts(t_kf: np.ndarray, lag_s: float, every_s: float, chunk: int) -> list[int]:
    """The first keyframes of the windows that start while keyframes at times t_kf are added: the schedule
    OnlineFixedLag._keyframe follows (it depends on the keyframes' times only)."""
    restarts = _Restarts(lag_s, every_s, chunk)
    return [k0 for t in t_kf if (k0 := restarts.push(float(t))) is not None]


class _Restarts:
    """window_starts one keyframe at a time."""

    def __init__(self, lag_s: float, every_s: float, chunk: int):
        self.lag_s, self.every_s, self.chunk = lag_s, every_s, chunk
        self.t_kf: list[float] = []
        self.k0, self.shadow = 0, None           # shadow: [its first keyframe, the next keyframe it takes]

    def push(self, t: float) -> int | None:
        """The next keyframe's time; the first keyframe of the window that starts at it (None: none starts)."""
        self.t_kf.append(t)
        k, out = len(self.t_kf) - 1, None
        if self.shadow is None and _restart_due(self.t_kf, k, self.k0, self.lag_s, self.every_s):
            self.shadow = [_window_start(self.t_kf, k, self.k0, self.lag_s)] * 2
            out = self.shadow[0]
        if self.shadow is not None:
            self.shadow[1] = _chunk_end(self.shadow[1], k, self.chunk)
            if self.shadow[1] == k + 1:
                self.k0, self.shadow = self.shadow[0], None
        return out


STOP_EVERY_S = 0.5       # WindowStates: the front end's run stops this often (its ring spans the lag and this)
RING_MAX_BYTES = 64 * 2 ** 20     # ... and its ring takes at most this


class WindowStates:
    """The front end's whole state at the first keyframe of each fixed-lag window, copied while the front end
    runs (front_end_run's keeper), so that the fixed-lag smoother need not run its front end a second time,
    stopping there, to read them (OnlineFixedLag.run_log). The run keeps its latest states in a ring that spans
    the lag and STOP_EVERY_S (registers.FilterOutputs) and stops every STOP_EVERY_S; at each stop the contact
    schedule so far decides the keyframes (batch.keyframe_decisions' rule) and the windows' starts
    (window_starts'), whose states are read from the ring. complete: each was still there."""

    def __init__(self, config: SmootherConfig, lag_s: float):
        self.schedule = (config.keyframe_hz, lag_s, config.fixed_lag_restart_every_s, config.fixed_lag_restart_chunk)
        self._selector = KeyframeSelector(config.keyframe_hz)
        self._restarts = _Restarts(*self.schedule[1:])
        self.decisions: list[tuple[int, int]] = []   # batch.keyframe_decisions' of the run (keyframe_decisions)
        self.states: dict[int, tuple] = {}    # a window's first keyframe's row -> (its FilterState, its columns' feet)
        self.complete = True
        self._kin_t, self._t_imu0, self._next, self._ended = None, 0.0, 0, False

    def start(self, log: WalkingLog, kin_t: np.ndarray) -> tuple[int, np.ndarray]:
        """(the ring's length, the kinematics rows to stop after) for a run over the log (run_filter's call)."""
        self._kin_t, self._t_imu0 = kin_t, float(log.imu.t[0])
        hz, lag_s = self.schedule[0], self.schedule[1]
        # a window's start is read at the stop after the keyframe lag_s later is decided (half a keyframe period
        # and a sample after it): the rows within that span of any row, and a margin (the rows, not the time,
        # count: a hole in the kinematics delays the decision but holds no row); at most RING_MAX_BYTES (a
        # start the ring no longer holds leaves the smoother to run its front end again)
        span = lag_s + STOP_EVERY_S + 1.0 / hz
        J = len(kin_t)
        ring = int(np.max(np.searchsorted(kin_t, kin_t + span, side="right") - np.arange(J))) + 4 if J else 0
        grid = np.arange(kin_t[0] + STOP_EVERY_S, kin_t[-1], STOP_EVERY_S) if J else np.zeros(0)
        return (min(ring, J, RING_MAX_BYTES // ring_row_bytes(len(log.foot_names))),
                np.unique(np.minimum(np.searchsorted(kin_t, grid), max(J - 1, 0))))

    def at_stop(self, j: int, outputs, f) -> None:
        """Rows up to j are applied: the keyframes and window starts they decide."""
        self._decide(j + 1, outputs, f)

    def at_end(self, outputs, f) -> None:
        """The run is over: the rest, and the keyframes the end of the data decides."""
        J = len(self._kin_t)
        self._decide(J, outputs, f)
        if J:
            self._add([(jk, -1) for jk in self._selector.flush(J - 1, float(self._kin_t[-1]))], outputs, f)
        self._ended = True

    def keyframe_decisions(self, keyframe_hz: float) -> list[tuple[int, int]] | None:
        """batch.keyframe_decisions of the run at this keyframe rate (None: another rate, or the run not over)."""
        return self.decisions if self._ended and keyframe_hz == self.schedule[0] else None

    def holds(self, config: SmootherConfig, lag_s: float) -> bool:
        """Whether the run is over and these are the states a fixed-lag smoother with this config and lag needs
        (else it runs its front end again)."""
        return self.complete and self._ended and self.schedule == (
            config.keyframe_hz, lag_s, config.fixed_lag_restart_every_s, config.fixed_lag_restart_chunk)

    def _decide(self, j1: int, outputs, f) -> None:
        j0, self._next = self._next, j1
        skipped, event = f.contacts.recorded_events(outputs, j0, j1)
        self._add(self._selector.push_rows(self._kin_t, self._t_imu0, skipped, event, j0, j1), outputs, f)

    def _add(self, decided: list[tuple[int, int]], outputs, f) -> None:
        self.decisions += decided
        for j, _ in decided:
            k0 = self._restarts.push(float(self._kin_t[j]))
            if k0 is None:
                continue
            row = self.decisions[k0][0]            # (the decisions are in keyframe order)
            kept = outputs.ring_state(row)
            if kept is None:
                self.complete = False
                continue
            st, si, columns = kept
            self.states[row] = (_snapshot(st), f.contacts.column_feet(st, SimpleNamespace(si=si, columns=columns)))


def _set_counts(arrays, n: int) -> None:
    """Show only the first n rows of preloaded histories (Growing arrays of one stream)."""
    for g in arrays:
        g.n = int(n)


@dataclass
class _Shadow:
    """The next window while it is built: keyframes k0 .. next_k - 1 are in it."""

    isam: gtsam.ISAM2
    k0: int
    next_k: int
    pending: gtsam.NonlinearFactorGraph
    unused: set            # D keys of keyframe k0 without a factor in the window (not inserted)
    o_min: int             # flat feet: the first O index in the window (the one in force at k0)


def _update(isam: gtsam.ISAM2, t_s: float, *args) -> gtsam.ISAM2Result:
    """isam.update(*args) and its result, GTSAM's failure as one line naming the keyframe's time (its ordering's
    errors come as IndexError or ValueError)."""
    try:
        return isam.update(*args)
    except (RuntimeError, IndexError, ValueError) as exc:
        raise DrsError(f"fixed-lag smoother: iSAM2 failed at the keyframe at t = {t_s:.3f} s "
                       f"({str(exc).strip().splitlines()[0]})") from None


def _kept(key: int, k0: int, d_min: int, o_min: int) -> bool:
    """Whether a variable is in a window that starts at keyframe k0 (and D index d_min, O index o_min)."""
    sym = gtsam.Symbol(key)
    first = {ord("x"): k0, ord("d"): d_min, ord("o"): o_min}.get(sym.chr())
    return key == B or (first is not None and sym.index() >= first)


def _snapshot(st):
    """A copy of trial 0 of a FilterState (the loop updates the state in place)."""
    return FilterState(st.R[:1].copy(), st.v[:1].copy(), st.p[:1].copy(), st.d[:1].copy(),
                       None if st.bias is None else st.bias[:1].copy(), st.P[:1].copy())


def window_prior(st, feet: list[int], key_x: int, key_b: int | None, d_keys: dict[int, int],
                 heading_std_rad: float = 0.0, up_world=(0.0, 0.0, 1.0)) -> gtsam.CustomFactor:
    """The window's prior from the front end's state st (trial 0 of a FilterState) at its first keyframe: X, the
    support points in force there (d_keys: foot -> D key; feet: the foot of each of st's contact columns) and B
    when it is estimated, jointly, by the filter's own Gaussian (factors.invariant_prior: its right-invariant
    error and covariance, exact at any distance, whatever is unobservable). heading_std_rad > 0: where the
    filter's heading (its rotation error about up_world, against gravity; z without gravity: the relative
    variant's surface normal) is less certain than that, the prior holds it to the filter's within
    heading_std_rad, by the information that takes (the rest conditioned accordingly): a window whose data
    carry no heading (a level floor) would move it by their noise and model errors alone."""
    cols = [c for c, foot in enumerate(feet) if foot in d_keys]
    rows = list(range(9)) + [i for c in cols for i in range(sl_d(c).start, sl_d(c).stop)]
    if key_b is not None:
        rows += list(range(st.sl_bias.start, st.sl_bias.start + 6))
    P = st.P[0][np.ix_(rows, rows)] + 1e-12 * np.eye(len(rows))
    u = np.zeros(len(rows))
    up = np.asarray(up_world, float)
    norm = np.linalg.norm(up)
    u[:3] = up / norm if norm > 0 else (0.0, 0.0, 1.0)              # the heading: turning about up
    Pu = P @ u
    s_uu = float(u @ Pu)
    if heading_std_rad > 0 and s_uu > heading_std_rad ** 2:
        # information delta on u^T xi: its marginal variance becomes heading_std_rad^2 (Sherman-Morrison, without
        # inverting P: P - (P u)(P u)^T delta / (1 + delta u^T P u); the factor symmetrises it)
        delta = 1.0 / heading_std_rad ** 2 - 1.0 / s_uu
        P = P - np.outer(Pu, Pu) * (delta / (1.0 + delta * s_uu))
    est = (st.R[0], st.v[0], st.p[0], st.d[0, cols], None if key_b is None else st.bias[0])
    return invariant_prior_factor(key_x, [d_keys[feet[c]] for c in cols], key_b, est, P)


def smooth_fixed_lag(log: WalkingLog, config: SmootherConfig = SmootherConfig(), lag_s: float = 1.0,
                     init: InitialState | None = None, covariances: Covariances | bool = Covariances.MARGINALS,
                     progress: Callable[[str, float], None] | None = None, cov_every: int = 10,
                     estimates: EstimatesOutput | str = EstimatesOutput.ONLINE, front=None) -> SmootherResult:
    """The fixed-lag smoother's estimates at every keyframe (estimates: "online", each when it was the
    newest, or "lagged", each when it left the window), the log streamed through OnlineFixedLag with
    window lag_s; the marginal covariance of every cov_every-th keyframe's X (NaN between).
    front: the front end's run of this log from init (batch.front_end_run), else it is run here."""
    estimates = EstimatesOutput.of(estimates, "smooth_fixed_lag.estimates")
    covariances = Covariances.of(covariances) == Covariances.MARGINALS
    t_start = time.perf_counter()
    require_contact_velocity_source(log)
    noise = resolve_noise(log, config.filter)
    kin = front_end_kinematics(log, noise, front)
    if len(kin.t) < 2:
        raise DrsError("joints.csv/feet.csv: at least two kinematics samples are needed to smooth")
    with_bias = estimates_bias(log.metadata, config.filter)
    if init is None:
        from ..inekf.config import default_initial_state
        init = default_initial_state(log, config.filter, with_bias)
    front_end_given = front is not None
    front = front_end_run(log, config.filter, init, kin, given=front,
                          keeper=None if front_end_given else WindowStates(config, lag_s))
    fl = OnlineFixedLag(log.metadata.setup(), config, lag_s, init, covariances=estimates if covariances else None,
                        cov_every=cov_every, front_outputs=FilterOutputs(len(log.imu.t), len(kin.t), 1, with_bias,
                                                                         10 ** 9, False, len(log.foot_names), 10 ** 9),
                        keep_lagged=estimates == EstimatesOutput.LAGGED)
    if progress:
        fl.progress = (progress, len(log.imu.t), max(1, len(log.imu.t) // 40))
    fl.run_log(log, kin, front)
    timed = fl.keyframes
    ks = fl.keyframes if estimates == EstimatesOutput.ONLINE else fl.lagged
    K = len(ks)
    R = np.array([e.R for e in ks])
    v, p, d = np.array([e.v for e in ks]), np.array([e.p for e in ks]), np.array([e.d for e in ks])
    cov_nav = np.array([e.cov_nav if e.cov_nav is not None else np.full((9, 9), np.nan) for e in ks]) \
        if covariances else None
    update_s = np.array([e.update_s for e in timed])
    iterations = np.array([e.iterations for e in timed])
    std = world_std(R, cov_nav) if covariances else None
    total = time.perf_counter() - t_start
    stats = FixedLagStats(**vars(fl.builder.counts), fixed_lag_s=float(update_s.sum()), total_s=total, lag_s=lag_s,
                          estimates=estimates, update_mean_s=float(update_s.mean()),
                          update_p99_s=float(np.percentile(update_s, 99)), update_max_s=float(update_s.max()),
                          iterations_mean=float(iterations.mean()), iterations_max=int(iterations.max()),
                          front_end_s=total - float(update_s.sum()), graph_s=0.0, front_end=front.stats,
                          front_end_given=front_end_given, restarts=fl.restarts)
    return SmootherResult(np.array([e.t for e in ks]), R, v, p, d, ks[-1].bias if K else None, cov_nav, std, stats,
                          front)
