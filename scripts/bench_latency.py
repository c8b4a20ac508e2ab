#!/usr/bin/env python3
"""Latency of the streaming API (issue 8's targets): replay simulated logs through the online estimators.

For each case: the per-measurement latency (mean, p99, max) as fast as possible (pure
processing time), the deadline misses, and for the fixed-lag smoother the keyframe
update latency against its keyframe period; then a replay at real-time speed, which
must keep pace with the log. Prints the targets beside the figures, and the peak RSS.
Usage: python scripts/bench_latency.py [--duration 30] [--rates 25 50] [--seed 1]
"""
from __future__ import annotations

import argparse
import resource

import numpy as np

from drs_smoother.replay import replay
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.smoother.graph import SmootherConfig


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--rates", type=float, nargs="+", default=[25.0, 50.0], help="fixed-lag keyframe rates (Hz)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-realtime", action="store_true", help="skip the real-time replays")
    args = ap.parse_args()
    log = simulate(SimConfig(duration_s=args.duration, seed=args.seed))[0].without_groundtruth()
    imu_period = float(np.median(np.diff(log.imu.t)))
    print(f"log: {args.duration:g} s rocking treadmill, IMU {1 / imu_period:.0f} Hz; target: filter update p99 < "
          f"{1e3 * imu_period:.1f} ms, fixed-lag keyframe update p99 < one keyframe period\n")

    rep = replay(log, "filter", speed=0)
    imu, kin = rep.streams["imu"], rep.streams["kinematics"]
    print("filter, as fast as possible")
    print(rep.table())
    worst = max(imu.p99, kin.p99)
    print(f"-> filter update p99 {1e3 * worst:.3f} ms vs {1e3 * imu_period:.1f} ms: "
          f"{'met' if worst < imu_period else 'NOT met'}   (peak RSS {peak_rss_mb():.0f} MB)\n")

    for rate in args.rates:
        rep = replay(log, "fixed-lag", speed=0, config=SmootherConfig(keyframe_hz=rate))
        k = rep.keyframes
        print(f"fixed-lag at {rate:g} Hz keyframes, as fast as possible")
        print(rep.table())
        print(f"-> keyframe update p99 {1e3 * k.p99:.1f} ms vs period {1e3 / rate:.0f} ms: "
              f"{'met' if k.p99 < 1 / rate else 'NOT met'}; {rep.log_s / rep.wall_s:.2f}x real time "
              f"(peak RSS {peak_rss_mb():.0f} MB)\n")

    if not args.no_realtime:
        for est, rate in (("filter", None), ("fixed-lag", args.rates[0])):
            cfg = SmootherConfig(keyframe_hz=rate) if rate else None
            rep = replay(log, est, speed=1.0, config=cfg)
            print(f"{est} at real time{f' ({rate:g} Hz keyframes)' if rate else ''}")
            print(rep.table() + "\n")


if __name__ == "__main__":
    main()
