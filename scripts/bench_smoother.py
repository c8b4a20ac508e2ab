#!/usr/bin/env python3
"""Benchmark the smoothers: batch and fixed-lag wall time (by stage) and peak memory, beside
gtsam.LeggedFixedLagSmoother on the same log in the same run (per IMU sample, and as ratios).

The batch time must grow about linearly with the log. Usage:
python scripts/bench_smoother.py [--durations 10 30 120] [--peer-max 30]
"""
from __future__ import annotations

import argparse
import resource
import time

import gtsam
import numpy as np

from drs_smoother.lie import quat_wxyz_to_rotation
from drs_smoother.peers import legged_fixed_lag_smoother
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.smoother.batch import smooth_batch
from drs_smoother.smoother.fixed_lag import smooth_fixed_lag
from drs_smoother.smoother.graph import SmootherConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[10.0, 30.0, 120.0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--peer-max", type=float, default=30.0, help="run fixed-lag and the peer up to this log length")
    args = ap.parse_args()
    rows = []
    print(f"{'log [s]':>8} {'keyframes':>9} {'total [s]':>9} {'front end':>9} {'graph':>6} {'solve':>6} "
          f"{'marginals':>9} {'LM iters':>8} {'s per log-s':>11} {'peak RSS [MB]':>13}")
    for T in args.durations:
        log, _ = simulate(SimConfig(duration_s=T, seed=args.seed))
        t0 = time.perf_counter()
        res = smooth_batch(log, SmootherConfig())
        total = time.perf_counter() - t0
        s = res.stats
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        print(f"{T:8.0f} {s.keyframes:9d} {total:9.2f} {s.front_end_s + s.kinematics_s:9.2f} "
              f"{s.graph_s:6.2f} {s.optimize_s:6.2f} {s.covariance_s:9.2f} {s.iterations:8d} "
              f"{total / T:11.3f} {rss:13.0f}", flush=True)
        if T <= args.peer_max:
            rows.append((T, log))
    print(f"\n{'log [s]':>8} {'estimator':>28} {'wall [s]':>9} {'us/IMU':>8} {'vs peer':>8} {'update mean/p99 [ms]':>21}")
    for T, log in rows:
        n = len(log.imu.t)
        gt = log.groundtruth
        nav0 = gtsam.NavState(gtsam.Rot3(quat_wxyz_to_rotation(gt.quat_world_base_wxyz[0])),
                              gt.p_world_base[0], gt.v_world_base[0])
        peer = legged_fixed_lag_smoother(log, nav0, np.eye(9) * 1e-4)
        t0 = time.perf_counter()
        batch = smooth_batch(log, SmootherConfig())
        t_batch = time.perf_counter() - t0
        t0 = time.perf_counter()
        fl = smooth_fixed_lag(log, SmootherConfig(), 1.0, covariances=False)
        t_fl = time.perf_counter() - t0
        for name, wall, extra in (("gtsam.LeggedFixedLagSmoother", peer.seconds, ""),
                                  ("batch (incl. InEKF front end)", t_batch, ""),
                                  ("fixed-lag 1 s (incl. front end)", t_fl,
                                   f"{1e3 * fl.stats.update_mean_s:.1f} / {1e3 * fl.stats.update_p99_s:.1f}")):
            print(f"{T:8.0f} {name:>28} {wall:9.2f} {wall / n * 1e6:8.0f} {wall / peer.seconds:8.2f} {extra:>21}",
                  flush=True)
        del batch


if __name__ == "__main__":
    main()
