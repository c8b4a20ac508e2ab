#!/usr/bin/env python3
"""Benchmark the InEKF: wall time and peak memory per log length, single and batched trials.

Prints one row per case: log length, trials, filter wall time, time per IMU
sample, real-time factor, and the process's peak resident memory so far.
Usage: python scripts/bench_filter.py [--durations 10 30 120] [--trials 1 20]
"""
from __future__ import annotations

import argparse
import resource
import time

import numpy as np

from drs_smoother.inekf import FilterConfig, InitialState, run_filter
from drs_smoother.inekf.filter import prior_covariance
from drs_smoother.lie import quat_wxyz_to_rotation, so3_exp
from drs_smoother.sim import SimConfig, simulate


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[10.0, 30.0, 120.0])
    ap.add_argument("--trials", type=int, nargs="+", default=[1, 20])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"{'log [s]':>8} {'trials':>6} {'sim [s]':>8} {'filter [s]':>10} {'us/IMU/trial':>12} "
          f"{'x real time':>11} {'peak RSS [MB]':>13}")
    rng = np.random.default_rng(args.seed)
    for T in args.durations:
        t0 = time.perf_counter()
        log, _ = simulate(SimConfig(duration_s=T, seed=args.seed))
        t_sim = time.perf_counter() - t0
        gt = log.groundtruth
        R0 = quat_wxyz_to_rotation(gt.quat_world_base_wxyz[0])
        for M in args.trials:
            cfg = FilterConfig(cov_every=1 if M == 1 else 25)
            P0 = prior_covariance(cfg, R0, False, gt.v_world_base[0], gt.p_world_base[0])
            R = so3_exp(rng.normal(0, 0.2, (M, 3))) @ R0
            init = InitialState(R, gt.v_world_base[0] + rng.normal(0, 0.3, (M, 3)),
                                np.repeat(gt.p_world_base[:1], M, 0), np.repeat(P0[None], M, 0))
            t0 = time.perf_counter()
            run_filter(log, cfg, init)
            dt = time.perf_counter() - t0
            n = len(log.imu.t)
            print(f"{T:8.0f} {M:6d} {t_sim:8.1f} {dt:10.2f} {dt / n / M * 1e6:12.1f} {T / dt:11.2f} "
                  f"{peak_rss_mb():13.0f}", flush=True)


if __name__ == "__main__":
    main()
