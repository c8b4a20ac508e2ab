"""Batch smoothing of a whole log: Levenberg-Marquardt driven from Python, marginals from GTSAM.

Why not GTSAM's own optimisers: with Python CustomFactors they cost time proportional
to the whole Values per factor (quadratic in the log length); `graph.linearize` +
a sequential Cholesky solve of the linearised graph (`_solve`) + `retract` from Python stays linear. The damping is
GTSAM's (a sqrt(lambda) I prior on every variable added to the linearised graph).
"""
from __future__ import annotations

import re

import time
from dataclasses import dataclass, replace
from typing import Callable

import gtsam
import numpy as np

from ..errors import DrsError, SettingError
from ..estimates import TrajectoryResult
from ..inekf.config import FilterConfig, default_initial_state, estimates_bias, with_bias_prior
from ..inekf.contact_models.columns import STEP_TYPES
from ..inekf.filter import InitialState, resolve_noise, run_filter
from ..inekf.inputs import Kinematics, belt_velocity_surface, kinematics_from_log, require_contact_velocity_source
from ..lie import quat_wxyz_to_rotation
from ..streams import WalkingLog
from ..options import Covariances
from .stats import BatchStats, SmootherStats
from .graph import B, X, GraphBuilder, GraphData, KeyframeGraph, KeyframeSelector, SmootherConfig, is_event


@dataclass
class SmootherResult(TrajectoryResult):
    """Smoothed keyframes (world frame) and their marginal covariances (`estimate()`: as an Estimate, the
    std columns from the marginals, held between the keyframes that have them)."""

    t: np.ndarray               # (K,)
    R: np.ndarray               # (K, 3, 3)
    v: np.ndarray               # (K, 3)
    p: np.ndarray               # (K, 3)
    d: np.ndarray               # (K, 3) support point after each keyframe (NaN: none)
    bias: np.ndarray | None     # (6,) [bg, ba] constant bias
    cov_nav: np.ndarray | None  # (K, 9, 9) NavState tangent [dR, dp, dv] (body)
    std_world: np.ndarray | None  # (K, 12) std of [dtheta, dv, dp, dd] in world axes
    stats: SmootherStats        # BatchStats or FixedLagStats
    front: object = None        # the front-end FilterResult


def levenberg_marquardt(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, max_iterations: int,
                        relative_tolerance: float) -> tuple[gtsam.Values, dict]:
    """Levenberg-Marquardt on the graph's own linearisation, driven from Python: each iteration
    solves (J^T J + lambda I) delta = -J^T e (the linearised graph plus a prior sqrt(lambda) I on
    every variable's tangent), accepts the step when the nonlinear error does not grow (lambda / 10,
    down to 0: a plain Gauss-Newton step while those succeed) and otherwise retries from the same
    linearisation with lambda x 10 (from 1e-5). Converged when an accepted step lowers the error by
    less than relative_tolerance of it; when no step lowers it (damping up to 1e10) it stops, not
    converged; returns the values and the iteration figures."""
    err = graph.error(values)
    if not np.isfinite(err):
        raise DrsError(f"smoother: the graph's error at the initial values is {err} (a non-finite input?)")
    info = {"initial_error": err, "iterations": 0, "converged": False}
    zero = values.zeroVectors()
    dims = {k: zero.at(k).shape[0] for k in values.keys()}        # tangent sizes
    lam = 0.0
    ordering = None           # the undamped systems' COLAMD ordering: their structure is the graph's, every iteration
    for it in range(max_iterations):
        lin = graph.linearize(values)
        if ordering is None:
            ordering = gtsam.Ordering.ColamdGaussianFactorGraph(lin)
        accepted = False
        while lam < 1e10:
            delta = _solve(_damped(lin, dims, lam)) if lam > 0 else _solve(lin, ordering)
            trial = values.retract(delta)
            new_err = graph.error(trial)
            if new_err <= err:
                accepted = True
                break
            lam = max(10.0 * lam, LAMBDA_MIN)
        info["iterations"] = it + 1
        if not accepted:                        # even a tiny damped step raises the error: stuck, not converged
            break
        decrease = (err - new_err) / err if err > 0 else 0.0
        values, err = trial, new_err
        lam = lam / 10.0 if lam > LAMBDA_MIN else 0.0
        if decrease < relative_tolerance:
            info["converged"] = True
            break
    info["final_error"] = err
    info["final_lambda"] = lam
    return values, info


LAMBDA_MIN = 1e-5           # the first damping after a rejected Gauss-Newton step


def _damped(lin: gtsam.GaussianFactorGraph, dims: dict, lam: float) -> gtsam.GaussianFactorGraph:
    """The linearised graph with sqrt(lam) I on every variable (GTSAM's own LM damping)."""
    damped = lin.clone()
    s = np.sqrt(lam)
    for key, n in dims.items():
        damped.add(gtsam.JacobianFactor(key, s * np.eye(n), np.zeros(n), gtsam.noiseModel.Unit.Create(n)))
    return damped


def _solve(lin: gtsam.GaussianFactorGraph, ordering: gtsam.Ordering | None = None) -> gtsam.VectorValues:
    """Sequential Cholesky elimination (COLAMD, or the given ordering: GTSAM's own COLAMD of the same structure,
    kept between iterations; on the keyframe chain 0.7-0.85x the multifrontal solve's time, the same estimates
    within 3e-9 m where both solve, and numerically indeterminate less often: never on 25 logs from the smoother's own start where
    the multifrontal solve was, 7-12 times each, on the three without foot_velocity.csv); on a numerically
    indeterminate elimination (a weakly anchored graph: large position priors) the multifrontal solve on the same
    ordering (its pivots are checked per clique, the sequential ones per variable), then a METIS ordering, then QR
    (slower, but it does not square the condition number: the flat feet's 1 mrad factors beside a 30 m position
    prior)."""
    try:
        return (lin.eliminateSequential() if ordering is None else lin.eliminateSequential(ordering)).optimize()
    except RuntimeError:
        pass
    try:
        return lin.optimize() if ordering is None else lin.optimize(ordering)
    except RuntimeError:
        pass
    try:
        return lin.optimize(gtsam.Ordering.MetisGaussianFactorGraph(lin))
    except RuntimeError:
        pass
    try:
        return lin.eliminateMultifrontal(function=gtsam.EliminateQR).optimize()
    except RuntimeError as exc:
        near = _near(exc)
        raise DrsError("smoother: the linearised graph is indeterminate (some variables are not constrained by any "
                       "measurement" + (f"; GTSAM: near {near}" if near else "") + ")") from None


def _near(exc: RuntimeError) -> str | None:
    """The variable GTSAM's indeterminate-system message names ("Symbol: x5"), None when it names none."""
    near = re.search(r"Symbol: (\w+)", str(exc))
    return near.group(1) if near else None


def prepare(log: WalkingLog, config: SmootherConfig, init: InitialState | None,
            progress: Callable[[str, float], None] | None = None, prior_P0: np.ndarray | None = None,
            front=None):
    """Kinematics, the InEKF front end (its contact schedule and states at the kinematics samples)
    and the whole-log graph, built keyframe by keyframe by the online builder. prior_P0: the first
    keyframe's prior covariance (init's form) when it is not the front end's (restart_start); front:
    the front end's run when the caller has it (front_end_run), else it is run here."""
    if init is not None and init.R.shape[0] != 1:
        raise DrsError("the smoother runs one trial at a time")
    timing = {}
    t0 = time.perf_counter()
    require_contact_velocity_source(log)
    noise = resolve_noise(log, config.filter)
    kin = front_end_kinematics(log, noise, front)
    if init is None:
        init = default_initial_state(log, config.filter, estimates_bias(log.metadata, config.filter))
    timing["kinematics_s"] = time.perf_counter() - t0
    timing["front_end_given"] = front is not None
    front = front_end_run(log, config.filter, init, kin, progress, given=front)
    timing["front_end_s"] = time.perf_counter() - t0 - timing["kinematics_s"]
    t1 = time.perf_counter()
    kg = build_graph(log, kin, front, config, noise, prior_P0)
    timing["graph_s"] = time.perf_counter() - t1
    return kg, front, timing


def front_end_run(log: WalkingLog, config: FilterConfig, init: InitialState | None, kinematics=None,
                  progress: Callable[[str, float], None] | None = None, given=None, keeper=None):
    """The smoothers' InEKF front end over a log: without covariance outputs, with the states and the
    contact schedule at the kinematics samples. given: the caller's run of it (bias_choice runs its two
    models so, and the smoother takes the kept one's run instead of running it again), checked.
    keeper: run_filter's (fixed_lag.WindowStates: the fixed-lag windows' first states, copied during the run)."""
    if given is not None:
        problem = _front_end_mismatch(given, log, config, init, kinematics)
        if problem:
            raise DrsError(f"smoother: the given front end {problem} (front_end_run of this log, configuration and "
                           "start)")
        return given
    if kinematics is None:
        kinematics = kinematics_from_log(log, resolve_noise(log, config)["encoder"])
    return run_filter(log, front_end_config(config), init, kinematics=kinematics, states_at_kinematics=True,
                      progress=(lambda s, f: progress("front end", f)) if progress else None, keeper=keeper)


def front_end_kinematics(log: WalkingLog, noise: dict, front=None):
    """The log's kinematics for a smoother: those its given front end ran on (FilterResult.kinematics: front_end_run
    and the bias choice's runs keep them) when their time stamps are this log's, else computed
    (inputs.kinematics_from_log with noise's encoder std; a front end of another log is then told by
    front_end_run's check)."""
    kin = None if front is None else front.kinematics
    stream = log.joints if log.joints is not None else log.feet
    if isinstance(kin, Kinematics) and stream is not None and np.array_equal(kin.t, stream.t):
        return kin
    return kinematics_from_log(log, noise["encoder"])


def front_end_config(config: FilterConfig) -> FilterConfig:
    """The front end's FilterConfig: no covariance or std outputs (the smoothers read its states only)."""
    return replace(config, cov_every=10 ** 9, std_every=10 ** 9)


def _front_end_mismatch(given, log: WalkingLog, config: FilterConfig, init: InitialState | None,
                        kinematics) -> str | None:
    """What shows that a given filter run is not front_end_run(log, config, init, kinematics), None when
    nothing does (the log's values themselves are the caller's word)."""
    with_bias = estimates_bias(log.metadata, config)
    start = init if init is None or not with_bias else with_bias_prior(init, config)
    if given.at_kinematics is None:
        return "was run without states_at_kinematics"
    if kinematics is not None and len(given.steps) != len(kinematics.t):
        return f"has {len(given.steps)} kinematics samples, this log {len(kinematics.t)}"
    if len(given.t) != len(log.imu.t):
        return f"has {len(given.t)} IMU samples, this log {len(log.imu.t)}"
    if (given.bias is not None) != with_bias:
        return ("estimates biases and this configuration does not" if given.bias is not None else
                "estimates no biases and this configuration does")
    if start is not None and not np.array_equal(given.P0, start.P0):
        return "started from another initial covariance"
    return None


def check_imu_noise(noise: dict) -> None:
    """The smoothers need positive gyro and accelerometer noise to solve (a zero makes their IMU factors'
    covariance singular: GTSAM's "indeterminate system"); the filter runs with zero, and a graph can be
    built with it (prepare: factors evaluated on a noise-free log)."""
    for key in ("gyro", "accel"):
        if not noise[key] > 0:
            raise SettingError("noise", f"'{key}' is {noise[key]:g} (metadata.json or --noise): the smoothers' IMU "
                                        "factors need a positive value")


def graph_data(log: WalkingLog, kin, front, filter_config: FilterConfig) -> GraphData:
    """The builder's data for a whole log: its streams, the front end's states and contact schedule."""
    F = len(log.foot_names)
    data = GraphData(F, log.metadata.gravity, filter_config.foot_velocity_max_gap_s)
    data.imu_t.extend(log.imu.t)
    data.gyro.extend(log.imu.gyro_base)
    data.accel.extend(log.imu.accel_base)
    s = log.surface
    data.surface.extend(s.t, s.p_world_surface, s.quat_world_surface_wxyz, s.v_world_surface, s.w_world_surface)
    if log.foot_velocity is not None:
        data.fv.extend(log.foot_velocity.t, log.foot_velocity.v_world)
        data.has_fv = True
    if log.camera_pose is not None:
        data.camera.extend(log.camera_pose)
    R, v, p = (a[0] for a in front.at_kinematics)
    skipped = STEP_TYPES[filter_config.contacts].skipped(F)
    p_contact = front.p_contact if front.p_contact is not None else np.ones((len(kin.t), F))
    data.extend(kin, [s if s is not None else skipped for s in front.steps], R, v, p, p_contact)
    return data


def keyframe_decisions(kin_t: np.ndarray, t_imu0: float, steps: list, keyframe_hz: float) -> list[tuple[int, int]]:
    """(keyframe, the sample at which the KeyframeSelector decided it, -1: at the end of the data) for
    every keyframe among the kinematics samples, in order, given the front end's contact schedule
    (steps; None before its first IMU sample)."""
    selector = KeyframeSelector(keyframe_hz)
    out = selector.push_rows(kin_t, t_imu0, [s is None for s in steps], [s is not None and is_event(s) for s in steps],
                             0, len(kin_t))
    return out + [(jk, -1) for jk in selector.flush(len(kin_t) - 1, float(kin_t[-1]))]


def front_keyframe_decisions(kin_t: np.ndarray, t_imu0: float, front, keyframe_hz: float) -> list[tuple[int, int]]:
    """keyframe_decisions of a front end's contact schedule: those its run's keeper made at this rate
    (fixed_lag.WindowStates.keyframe_decisions), else computed."""
    made = getattr(front.kept, "keyframe_decisions", None)
    decisions = made(keyframe_hz) if made is not None else None
    return decisions if decisions is not None else keyframe_decisions(kin_t, t_imu0, front.steps, keyframe_hz)


def sole_rotations_of(log: WalkingLog, config: SmootherConfig) -> Callable[[int, int], np.ndarray]:
    """(kinematics sample j, foot) -> the sole's rotation in the base frame: from joints.csv through the URDF
    (compiled chain, one sample at a time), or feet.csv's quaternions; the flat feet need one of them."""
    if config.filter.contacts == "all":
        raise SettingError("SmootherConfig.flat_feet", "with the support policy only (one support foot)")
    if log.joints is not None:
        robot, Q = log.robot_model(), log.joints.q
        return lambda j, f: robot.sole_kinematics_batch(Q[j:j + 1])[1][0, f]
    if log.feet is not None and log.feet.quat_base_sole_wxyz is not None:
        q = log.feet.quat_base_sole_wxyz
        return lambda j, f: quat_wxyz_to_rotation(q[j, f])
    raise SettingError("SmootherConfig.flat_feet", "needs the soles' orientations (joints.csv with a URDF, or "
                                                   "feet.csv with F_qw..F_qz)")


def build_graph(log: WalkingLog, kin, front, config: SmootherConfig, noise: dict,
                prior_P0: np.ndarray | None = None) -> KeyframeGraph:
    """The whole-log graph: every kinematics sample through the KeyframeSelector, each keyframe through
    the GraphBuilder (the online fixed-lag smoother runs the same two as the data arrive)."""
    if len(kin.t) < 2:
        raise DrsError("joints.csv/feet.csv: at least two kinematics samples are needed to smooth")
    data = graph_data(log, kin, front, config.filter)
    with_bias = front.bias is not None
    builder = GraphBuilder(data, config, noise, log.metadata.gravity, belt_velocity_surface(log),
                           config.filter.contacts == "all", with_bias, front.P0[0] if prior_P0 is None else prior_P0,
                           front.bias[0, 0] if with_bias else None)
    if config.flat_feet:
        builder.sole_rotation = sole_rotations_of(log, config)
    for j, _ in front_keyframe_decisions(kin.t, log.imu.t[0], front, config.keyframe_hz):
        builder.add_keyframe(j)
    kg = builder.keyframe_graph()
    if kg.counts.kinematics == 0:
        raise DrsError("contacts.csv: no foot is in contact with kinematics at any keyframe: without a leg-kinematics "
                       "factor the smoother has nothing to anchor the base's position and velocity")
    return kg


def smooth_batch(log: WalkingLog, config: SmootherConfig = SmootherConfig(), init: InitialState | None = None,
                 covariances: Covariances | bool = Covariances.MARGINALS,
                 progress: Callable[[str, float], None] | None = None, front=None) -> SmootherResult:
    """Smooth a whole log: the InEKF front end, the graph, Levenberg-Marquardt, marginal covariances.
    front: the front end's run of this log from init (front_end_run; bias_choice's kept model), else
    it is run here.
    From a start whose position prior is wider than RESTART_POSITION_STD_M (the command line's on a log
    that observes the position) it solves twice (restart_start)."""
    check_imu_noise(resolve_noise(log, config.filter))
    covariances = Covariances.of(covariances) == Covariances.MARGINALS
    if init is None:
        init = default_initial_state(log, config.filter, estimates_bias(log.metadata, config.filter))
    if not _wide_position_prior(init):
        return _solve_once(log, config, init, covariances, progress, front=front)
    first = _solve_once(log, config, init, True, None if progress is None else
                        (lambda s, f: progress(f"first solve: {s}", f)), front=front)
    result = _solve_once(log, config, restart_start(first, init, config.filter), covariances, progress, init.P0[0])
    result.stats.passes = 2
    result.stats.first_final_error = first.stats.final_error
    result.stats.total_s += first.stats.total_s
    return result


RESTART_POSITION_STD_M = 1.0


def _wide_position_prior(init: InitialState) -> bool:
    return bool(np.sqrt(np.max(np.linalg.eigvalsh(init.P0[0, 6:9, 6:9]))) > RESTART_POSITION_STD_M)


def restart_start(first: SmootherResult, init: InitialState, config: FilterConfig) -> InitialState:
    """The front end's start for the second solve: the first solve's first keyframe, with its marginal std
    as the prior of the attitude and velocity (at least 1 mrad, 0.01 m/s) and RESTART_POSITION_STD_M for the
    position (the front end only gives the initial values: a moderate prior keeps its gain from throwing
    the first second off); biases: the first solve's, init's bias prior. The graph's prior stays init's
    (the data are not counted twice).

    Why: from the wide position prior the front end's first second is metres off (its gain on a 30 m
    prior), and Levenberg-Marquardt from there ends in a worse minimum. Measured on a platform pitching
    4 deg at 0.6 Hz about a point 4 m away, no foot_velocity.csv, the truth 88 deg and 4.3 m from the
    start: final error 5246, velocity RMSE after 10 s 0.049 m/s, position on the surface 0.29 m; the
    second solve 3156, 0.016 m/s, 0.041 m (from the truth's start: 3157, 0.016 m/s; the filter 0.026 m/s)."""
    from ..inekf.config import prior_covariance
    s = config.init_std
    w = first.std_world[0] if first.std_world is not None else np.full(12, np.nan)
    pick = lambda sl, floor: float(np.nanmax(np.r_[w[sl], floor]))        # noqa: E731
    std = {**s, "roll_pitch": pick(slice(0, 2), 1e-3), "yaw": pick(slice(2, 3), 1e-3), "v": pick(slice(3, 6), 0.01),
           "p": RESTART_POSITION_STD_M}
    with_bias = init.P0.shape[-1] == 15
    P0 = prior_covariance(replace(config, init_std=std), first.R[0], with_bias, first.v[0], first.p[0])
    if with_bias:
        P0[9:, 9:] = init.P0[0, 9:, 9:]
    bias = None if init.bias is None else (np.asarray(first.bias, float).reshape(1, 6) if first.bias is not None
                                           else init.bias)
    return InitialState(first.R[:1].copy(), first.v[:1].copy(), first.p[:1].copy(), P0[None], bias)


def _solve_once(log: WalkingLog, config: SmootherConfig, init: InitialState, covariances: bool,
                progress, prior_P0: np.ndarray | None = None, front=None) -> SmootherResult:
    t0 = time.perf_counter()
    kg, front, timing = prepare(log, config, init, progress, prior_P0, front)
    t2 = time.perf_counter()
    values, info = levenberg_marquardt(kg.graph, kg.values, config.max_iterations, config.relative_tolerance)
    timing["optimize_s"] = time.perf_counter() - t2
    result = _collect(kg, values, covariances)
    timing["covariance_s"] = time.perf_counter() - t2 - timing["optimize_s"]
    timing["total_s"] = time.perf_counter() - t0
    result.stats = BatchStats(**vars(kg.counts), **info, **timing, front_end=front.stats,
                              relative_tolerance=config.relative_tolerance, max_iterations=config.max_iterations)
    result.front = front
    return result


def _marginals(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values):
    """gtsam.Marginals (Cholesky); where its elimination is numerically indeterminate, the QR Bayes tree of
    the linearised graph, whose marginalCovariance(key) is the same quantity (see _solve)."""
    try:
        return gtsam.Marginals(graph, values)
    except RuntimeError:
        return graph.linearize(values).eliminateMultifrontal(function=gtsam.EliminateQR)


def world_std(R: np.ndarray, cov_nav: np.ndarray) -> np.ndarray:
    """(K, 12) std of [dtheta, dv, dp, dd] (world axes; dd NaN) from NavState covariances [dR, dp, dv] (body):
    dtheta = R dR, dv = R dv_body, dp = R dp_body."""
    std = np.full((len(R), 12), np.nan)
    for s_out, s_in in ((slice(0, 3), slice(0, 3)), (slice(3, 6), slice(6, 9)), (slice(6, 9), slice(3, 6))):
        C = R @ cov_nav[:, s_in, s_in] @ np.swapaxes(R, -1, -2)
        std[:, s_out] = np.sqrt(np.einsum("kii->ki", C))
    return std


def _collect(kg: KeyframeGraph, values: gtsam.Values, covariances: bool) -> SmootherResult:
    K = len(kg.t)
    R = np.empty((K, 3, 3))
    v, p, d = np.empty((K, 3)), np.empty((K, 3)), np.full((K, 3), np.nan)
    for k in range(K):
        nav = values.atNavState(X(k))
        R[k], p[k], v[k] = nav.attitude().matrix(), nav.position(), nav.velocity()
        if kg.d_key_of[k] >= 0:
            d[k] = values.atPoint3(int(kg.d_key_of[k]))
    b = values.atConstantBias(B)
    bias = np.concatenate([b.gyroscope(), b.accelerometer()]) if kg.with_bias else None
    cov_nav = std = None
    if covariances:
        try:
            marg = _marginals(kg.graph, values)
        except RuntimeError as exc:          # GTSAM's IndeterminateLinearSystemException
            near = _near(exc)
            raise DrsError("smoother: the covariances cannot be computed: GTSAM's marginals are indeterminate"
                           + (f" near {near}" if near else "") + " (a variable the factors leave "
                           "unconstrained, as at the end of a short log); the estimate without them: "
                           "covariances=False (smooth --no-cov)") from None
        cov_nav = np.stack([marg.marginalCovariance(X(k)) for k in range(K)])
        std = world_std(R, cov_nav)
        for k in range(K):
            if kg.d_key_of[k] >= 0:
                std[k, 9:12] = np.sqrt(np.diag(marg.marginalCovariance(int(kg.d_key_of[k]))))
    return SmootherResult(kg.t, R, v, p, d, bias, cov_nav, std, None)
