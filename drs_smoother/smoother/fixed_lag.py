"""Fixed-lag smoothing online: GTSAM's IncrementalFixedLagSmoother (iSAM2) fed keyframe by keyframe as the data arrive.

`OnlineFixedLag` takes the same measurements as the online filter (it runs one as its
front end): as the front end applies each kinematics sample, the KeyframeSelector decides
keyframes and the GraphBuilder adds each keyframe's factors and variables (initial values
from the front end) once the IMU sample after it is in; the smoother marginalises
whatever is older than the lag. Two outputs: `online`, the estimate of X_k when it is the
newest (at t_k, what a robot has at that time), and `lagged`, the estimate of X_k when it
leaves the window (smoothed by lag_s of later data, available lag_s later). The constant
bias B is kept in the window by refreshing its time stamp at every update.
`smooth_fixed_lag` streams a log through it (one code path for the command line and
online use).

Why iSAM2, and with QR: an update relinearises only the factors of variables that moved more
than SmootherConfig.isam2_relinearize_threshold; at 50 Hz keyframes the update costs 3.6 ms on
average (p99 7.6 ms) where the BatchFixedLagSmoother re-solved the whole window (6.9 / 11.2 ms).
A looser threshold (0.05, checked every 5th update) costs 2.2-2.5 ms but leaves the transient
from a poor initial state at stale linearisations: whole-log velocity error 2.6x the filter's.
The Cholesky variant stops on this graph as "indeterminate" (a 30 s rocking-treadmill log,
about 27 s in: the reported IncrementalFixedLagSmoother failures apply); QR elimination of the
same factors runs every test log. Covariances: the marginal of X_k
from the smoother's current factors (its marginal factors included), eliminated with X_k
last, since the batch smoother offers no marginalCovariance (tested against
gtsam.Marginals). Online delays: an event keyframe is added one IMU sample after its
time, a grid keyframe half a keyframe period after it (KeyframeSelector).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import gtsam
import numpy as np

from ..errors import DrsError
from ..inekf.config import InitialState, estimates_bias, resolve_noise
from ..inekf.contacts import STEP_TYPES
from ..inekf.registers import FilterOutputs
from ..inekf.filter import feed_log, filter_result
from ..inekf.inputs import kinematics_from_log, require_contact_velocity_source
from ..inekf.online import OnlineFilter
from ..logs import Metadata, WalkingLog
from .batch import SmootherResult, world_std
from .graph import B, D, X, GraphBuilder, GraphData, KeyframeSelector, SmootherConfig, is_event


def _value_of(values: gtsam.Values, key: int):
    ch = gtsam.Symbol(key).chr()
    if ch == ord("x"):
        return values.atNavState(key)
    if ch == ord("d"):
        return values.atPoint3(key)
    return values.atConstantBias(key)


def newest_covariance(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, key: int) -> np.ndarray:
    """Marginal covariance of one key: eliminate it last (COLAMD for the rest); its conditional's
    R gives cov = (R^T R)^-1. Cheaper than gtsam.Marginals for one key (no Bayes tree queries)."""
    lin = graph.linearize(values)
    order = gtsam.Ordering.ColamdConstrainedLastGaussianFactorGraph(lin, gtsam.KeyVector([key]))
    cond = lin.eliminateSequential(order).back()
    if cond.firstFrontalKey() != key:
        raise RuntimeError("elimination did not end with the requested key")
    R_inv = np.linalg.inv(cond.R())
    return R_inv @ R_inv.T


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

    def __init__(self, metadata: Metadata, config: SmootherConfig = SmootherConfig(), lag_s: float = 1.0,
                 init: InitialState | None = None, robot=None, tolerance_s: float = 0.0, covariances: bool = True,
                 cov_every: int = 10, front_outputs: FilterOutputs | None = None):
        if init is not None and init.R.shape[0] != 1:
            raise DrsError("the smoother runs one trial at a time")
        self.config, self.lag_s, self.covariances, self.cov_every = config, lag_s, covariances, cov_every
        self.filter = f = OnlineFilter(metadata, config.filter, init, robot, tolerance_s, recorder=self,
                                       outputs=front_outputs)
        self.noise = resolve_noise(metadata, config.filter)
        self.data = GraphData(f.F, metadata.gravity, config.filter.foot_velocity_max_gap_s)
        self.data.surface, self.data.fv = f.surface, f.fv        # the front end's histories
        self.selector = KeyframeSelector(config.keyframe_hz)
        self.builder: GraphBuilder | None = None
        params = gtsam.ISAM2Params()
        params.setFactorization("QR")                     # Cholesky of the window fails as indeterminate (docstring)
        params.setRelinearizeThreshold(config.isam2_relinearize_threshold)
        params.relinearizeSkip = config.isam2_relinearize_skip
        self.smoother = gtsam.IncrementalFixedLagSmoother(lag_s, params)
        self._ready: list[int] = []                      # keyframes waiting for the IMU sample after them
        self.keyframes: list[KeyframeEstimate] = []      # online: each keyframe when it was the newest
        self.lagged: list[KeyframeEstimate] = []         # lagged: each keyframe when it left the window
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

    def add_surface(self, t: float, p, q_wxyz, v, w) -> None:
        self.filter.add_surface(t, p, q_wxyz, v, w)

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
            self.data.add_schedule(STEP_TYPES[f.config.contacts].skipped(f.F))
            self.data.add_front(np.full((3, 3), np.nan), np.full(3, np.nan), np.full(3, np.nan))
            return
        self.data.add_schedule(step)
        st = f.state
        self.data.add_front(st.R[0], st.v[0], st.p[0])
        self._ready += self.selector.push(j, t, is_event(step))

    # -------------------------------------------------------------------------
    def flush(self) -> None:
        """The end of the stream: apply everything buffered and add the last keyframes."""
        self.filter.flush()
        n = self.data.kin_t.n
        if n:
            self._ready += [j for j in self.selector.flush(n - 1, float(self.data.kin_t.a[-1]))
                            if self.data.front_R.a[j, 0, 0] == self.data.front_R.a[j, 0, 0]]
        while self._ready:
            self._keyframe(self._ready.pop(0))
        for k in range(len(self.lagged), len(self.keyframes)):   # the window's keyframes, in their final state
            self.lagged.append(self._estimate_of(k, 0.0, 0))

    def estimate(self) -> KeyframeEstimate | None:
        """The newest keyframe's online estimate (None before the first keyframe)."""
        return self.keyframes[-1] if self.keyframes else None

    def lagged_estimate(self) -> KeyframeEstimate | None:
        """The newest lagged estimate: of the latest keyframe that left the window (None before one has)."""
        return self.lagged[-1] if self.lagged else None

    def _estimate_of(self, k: int, update_s: float, iterations: int) -> KeyframeEstimate:
        """The smoother's current estimate of keyframe k (in the window), its covariance on every
        cov_every-th keyframe."""
        b, sm = self.builder, self.smoother
        nav = sm.calculateEstimateNavState(X(k))
        d_key = b.d_key_of[k]
        d = sm.calculateEstimatePoint3(int(d_key)) if d_key >= 0 else np.full(3, np.nan)
        bias = None
        if b.with_bias:
            bb = sm.calculateEstimateConstantBias(B)
            bias = np.concatenate([bb.gyroscope(), bb.accelerometer()])
        cov = None
        if self.covariances and k % self.cov_every == 0:
            cov = newest_covariance(sm.getFactors(), sm.calculateEstimate(), X(k))
        return KeyframeEstimate(b.t_kf[k], nav.attitude().matrix(), nav.velocity(), nav.position(), np.asarray(d),
                                bias, cov, update_s, iterations)

    def _leaving(self, t_new: float) -> None:
        """Keep the lagged estimates of the keyframes the update at t_new will marginalise (older than
        t_new - lag_s), before it does."""
        t_kf = self.builder.t_kf if self.builder is not None else []
        k = len(self.lagged)
        while k < len(self.keyframes) and t_kf[k] < t_new - self.lag_s:
            self.lagged.append(self._estimate_of(k, 0.0, 0))
            k += 1

    def _keyframe(self, j: int) -> None:
        f = self.filter
        if self.builder is None:
            P0 = f.initial_state.P0[0][:9, :9]
            b0 = None if f.initial_state.bias is None else f.initial_state.bias[0]
            self.builder = GraphBuilder(self.data, self.config, self.noise, f.g, f.u_belt, f.config.contacts == "all", f.with_bias,
                                        P0, b0)
        b = self.builder
        start, n_d = (b.graph.size() if b.kf else 0), b.n_d
        k = b.add_keyframe(j)
        t_k = b.t_kf[k]
        self._leaving(t_k)
        factors = b.factors_since(start)
        new = gtsam.Values()
        stamps = {}
        for key in [X(k)] + [D(n) for n in range(n_d, b.n_d)] + ([B] if k == 0 else []):
            new.insert(key, _value_of(b.values, key))
            stamps[key] = t_k
        stamps[B] = t_k
        t0 = time.perf_counter()
        self.smoother.update(factors, new, stamps)
        nav = self.smoother.calculateEstimateNavState(X(k))
        moved = new.atNavState(X(k)).localCoordinates(nav)
        iterations = 1
        for _ in range(self.config.fixed_lag_iterations - 1):
            # another linearisation while the newest attitude still moves (far from the front end's)
            if np.linalg.norm(moved[:3]) < self.config.fixed_lag_relinearize_rad:
                break
            self.smoother.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), {B: t_k})
            nav_new = self.smoother.calculateEstimateNavState(X(k))
            moved = nav.localCoordinates(nav_new)
            nav = nav_new
            iterations += 1
        update_s = time.perf_counter() - t0
        out = self._estimate_of(k, update_s, iterations)
        self.keyframes.append(out)
        if self.on_keyframe is not None:
            self.on_keyframe(out)


def smooth_fixed_lag(log: WalkingLog, config: SmootherConfig = SmootherConfig(), lag_s: float = 1.0,
                     init: InitialState | None = None, covariances: bool = True,
                     progress: Callable[[str, float], None] | None = None, cov_every: int = 10,
                     estimates: str = "online") -> SmootherResult:
    """The fixed-lag smoother's estimates at every keyframe (estimates: "online", each when it was the
    newest, or "lagged", each when it left the window), the log streamed through OnlineFixedLag with
    window lag_s; the marginal covariance of every cov_every-th keyframe's X (NaN between)."""
    if estimates not in ("online", "lagged"):
        raise DrsError(f"--estimates: 'online' or 'lagged', got '{estimates}'")
    t_start = time.perf_counter()
    require_contact_velocity_source(log)
    noise = resolve_noise(log, config.filter)
    kin = kinematics_from_log(log, noise["encoder"])
    if len(kin.t) < 2:
        raise DrsError("joints.csv/feet.csv: at least two kinematics samples are needed to smooth")
    with_bias = estimates_bias(log.metadata, config.filter)
    if init is None:
        from ..inekf.config import default_initial_state
        init = default_initial_state(log, config.filter, with_bias)
    front_outputs = FilterOutputs(len(log.imu.t), len(kin.t), 1, with_bias, 10 ** 9, False, len(log.foot_names),
                                  10 ** 9)
    fl = OnlineFixedLag(log.metadata, config, lag_s, init, covariances=covariances, cov_every=cov_every,
                        front_outputs=front_outputs)
    if progress:
        fl.progress = (progress, len(log.imu.t), max(1, len(log.imu.t) // 40))
    feed_log(fl.filter, log, kin)
    fl.flush()
    front = filter_result(log, front_outputs, fl.filter, init)
    timed = fl.keyframes
    ks = fl.keyframes if estimates == "online" else fl.lagged
    K = len(ks)
    R = np.array([e.R for e in ks])
    v, p, d = np.array([e.v for e in ks]), np.array([e.p for e in ks]), np.array([e.d for e in ks])
    cov_nav = np.array([e.cov_nav if e.cov_nav is not None else np.full((9, 9), np.nan) for e in ks]) \
        if covariances else None
    update_s = np.array([e.update_s for e in timed])
    iterations = np.array([e.iterations for e in timed])
    std = world_std(R, cov_nav) if covariances else None
    total = time.perf_counter() - t_start
    stats = {**fl.builder.counts, "fixed_lag_s": float(update_s.sum()), "total_s": total, "lag_s": lag_s,
             "estimates": estimates,
             "update_mean_s": float(update_s.mean()), "update_p99_s": float(np.percentile(update_s, 99)),
             "update_max_s": float(update_s.max()), "iterations_mean": float(iterations.mean()),
             "iterations_max": int(iterations.max()), "front_end_s": total - float(update_s.sum()),
             "graph_s": 0.0, "front_end": fl.filter.stats}
    return SmootherResult(np.array([e.t for e in ks]), R, v, p, d, ks[-1].bias if K else None, cov_nav, std, stats,
                          front)
