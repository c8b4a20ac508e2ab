#!/usr/bin/env python3
"""Benchmark the batch smoother: wall time (by stage) and peak memory for 10, 30, 120 s logs.

The time must grow about linearly with the log. Usage:
python scripts/bench_smoother.py [--durations 10 30 120]
"""
from __future__ import annotations

import argparse
import resource
import time

from drs_smoother.sim import SimConfig, simulate
from drs_smoother.smoother.batch import smooth_batch
from drs_smoother.smoother.graph import SmootherConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[10.0, 30.0, 120.0])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"{'log [s]':>8} {'keyframes':>9} {'total [s]':>9} {'front end':>9} {'graph':>6} {'solve':>6} "
          f"{'marginals':>9} {'GN iters':>8} {'s per log-s':>11} {'peak RSS [MB]':>13}")
    for T in args.durations:
        log, _ = simulate(SimConfig(duration_s=T, seed=args.seed))
        t0 = time.perf_counter()
        res = smooth_batch(log, SmootherConfig())
        total = time.perf_counter() - t0
        s = res.stats
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        print(f"{T:8.0f} {s['keyframes']:9d} {total:9.2f} {s['front_end_s'] + s['kinematics_s']:9.2f} "
              f"{s['graph_s']:6.2f} {s['optimize_s']:6.2f} {s['covariance_s']:9.2f} {s['iterations']:8d} "
              f"{total / T:11.3f} {rss:13.0f}", flush=True)


if __name__ == "__main__":
    main()
