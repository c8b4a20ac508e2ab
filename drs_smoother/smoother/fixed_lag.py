"""Fixed-lag smoothing: GTSAM's BatchFixedLagSmoother over the same graph, fed keyframe by keyframe.

The graph of graph.py is built once; at keyframe k the smoother receives the factors
and the variables that keyframe introduces (initial values from the InEKF front end),
marginalises whatever is older than the lag, and its estimate of X_k is what was
available online at t_k (the output). The constant bias B is kept in the window by
refreshing its time stamp at every update.

Why BatchFixedLagSmoother: it runs CustomFactors, marginalisation included (its
optimiser's cost per factor grows with the Values, but the window keeps them small);
IncrementalFixedLagSmoother has open crash reports. Covariances: the marginal of X_k
from the smoother's current factors (its marginal factors included), eliminated with X_k
last, since the batch smoother offers no marginalCovariance (tested against
gtsam.Marginals).

"Online" up to the inputs' interpolation look-ahead: the foot velocity between camera
samples (at most one sample, 1/30 s) and the surface normal the filter linearises about
(half its smoothing window, 0.1 s).
"""
from __future__ import annotations

import time
from typing import Callable

import gtsam
import numpy as np

from ..inekf.filter import InitialState
from ..logs import WalkingLog
from .batch import SmootherResult, prepare, world_std
from .graph import B, X, SmootherConfig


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


def smooth_fixed_lag(log: WalkingLog, config: SmootherConfig = SmootherConfig(), lag_s: float = 1.0,
                     init: InitialState | None = None, covariances: bool = True,
                     progress: Callable[[str, float], None] | None = None, cov_every: int = 10) -> SmootherResult:
    """Online estimates at every keyframe from a fixed-lag smoother with window lag_s;
    the marginal covariance of every cov_every-th keyframe's X (NaN between)."""
    t_start = time.perf_counter()
    kg, front, timing = prepare(log, config, init, progress)
    params = gtsam.LevenbergMarquardtParams()
    params.setLinearSolverType("MULTIFRONTAL_QR")   # Householder on the Jacobian: Cholesky of J^T J failed on
    #                                                 weakly-anchored windows (large position priors)
    params.setMaxIterations(1)
    smoother = gtsam.BatchFixedLagSmoother(lag_s, params)
    K = len(kg.t)
    R = np.empty((K, 3, 3))
    v, p, d = np.empty((K, 3)), np.empty((K, 3)), np.full((K, 3), np.nan)
    cov_nav = np.full((K, 9, 9), np.nan) if covariances else None
    bias = None
    update_s = np.empty(K)
    iterations = np.ones(K, dtype=int)
    step = max(1, K // 40)
    for k in range(K):
        factors = gtsam.NonlinearFactorGraph()
        for i in range(kg.factor_start[k], kg.factor_start[k + 1]):
            factors.add(kg.graph.at(i))
        new = gtsam.Values()
        stamps = {}
        for key in kg.new_keys(k):
            new.insert(key, _value_of(kg.values, key))
            stamps[key] = float(kg.t[k])
        stamps[B] = float(kg.t[k])
        t0 = time.perf_counter()
        smoother.update(factors, new, stamps)
        est = smoother.calculateEstimate()
        nav = est.atNavState(X(k))
        moved = new.atNavState(X(k)).localCoordinates(nav)
        for _ in range(config.fixed_lag_iterations - 1):
            # another linearisation while the newest attitude still moves (far from the front end's)
            if np.linalg.norm(moved[:3]) < config.fixed_lag_relinearize_rad:
                break
            smoother.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), {B: float(kg.t[k])})
            est = smoother.calculateEstimate()
            moved = nav.localCoordinates(est.atNavState(X(k)))
            nav = est.atNavState(X(k))
            iterations[k] += 1
        update_s[k] = time.perf_counter() - t0
        R[k], p[k], v[k] = nav.attitude().matrix(), nav.position(), nav.velocity()
        if kg.d_key_of[k] >= 0:
            d[k] = est.atPoint3(int(kg.d_key_of[k]))
        if kg.with_bias:
            b = est.atConstantBias(B)
            bias = np.concatenate([b.gyroscope(), b.accelerometer()])
        if covariances and k % cov_every == 0:
            cov_nav[k] = newest_covariance(smoother.getFactors(), est, X(k))
        if progress and k % step == 0:
            progress("fixed-lag", k / K)
    std = world_std(R, cov_nav) if covariances else None
    timing["fixed_lag_s"] = float(update_s.sum())
    timing["total_s"] = time.perf_counter() - t_start
    stats = {**kg.counts, **timing, "lag_s": lag_s, "update_mean_s": float(update_s.mean()),
             "update_p99_s": float(np.percentile(update_s, 99)), "update_max_s": float(update_s.max()),
             "iterations_mean": float(iterations.mean()), "iterations_max": int(iterations.max()),
             "front_end": front.stats}
    return SmootherResult(kg.t, R, v, p, d, bias, cov_nav, std, stats, front)
