#!/usr/bin/env python3
"""Latency of the streaming API: replay simulated logs through the online estimators, beside GTSAM's.

For each case: the per-measurement latency (mean, p99, max) as fast as possible (pure
processing time), the deadline misses, and for the fixed-lag smoother the keyframe
update latency against the targets (mean 2 ms, p99 5 ms at 50 Hz) and against
gtsam.LeggedFixedLagSmoother's contact update on the same log; then a replay at real-time speed, which
must keep pace with the log. Prints the targets beside the figures, and the peak RSS.
Usage: python scripts/bench_latency.py [--duration 30] [--rates 25 50] [--seed 1]
"""
from __future__ import annotations

import argparse
import resource

import gtsam
import numpy as np

from drs_smoother.lie import quat_wxyz_to_rotation
from drs_smoother.peers import legged_peer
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
    log_gt = simulate(SimConfig(duration_s=args.duration, seed=args.seed))[0]
    log = log_gt.without_groundtruth()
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

    gt = log_gt.groundtruth
    nav0 = gtsam.NavState(gtsam.Rot3(quat_wxyz_to_rotation(gt.quat_world_base_wxyz[0])), gt.p_world_base[0],
                          gt.v_world_base[0])
    for rate in args.rates:
        rep = replay(log, "fixed-lag", speed=0, config=SmootherConfig(keyframe_hz=rate))
        k = rep.keyframes
        print(f"fixed-lag at {rate:g} Hz keyframes, as fast as possible")
        print(rep.table())
        peer = legged_peer(log_gt, nav0, np.eye(9) * 1e-4, "gtsam-legged-fls", 1.0, contact_hz=rate).update_s
        mean, p99 = 1e3 * k.mean, 1e3 * k.p99
        print(f"{'gtsam.LeggedFixedLagSmoother':28s} update at {rate:g} Hz: mean {1e3 * peer.mean():.3f} ms, "
              f"p99 {1e3 * np.percentile(peer, 99):.3f} ms, max {1e3 * peer.max():.3f} ms (processContacts, 1 s lag)")
        print(f"-> keyframe update mean {mean:.2f} ms (target 2), p99 {p99:.2f} ms (target 5): "
              f"{'met' if mean <= 2 and p99 <= 5 else 'NOT met'}; {1e3 / rate / mean:.1f}x faster than real time "
              f"by the mean; vs GTSAM's: mean {mean / (1e3 * peer.mean()):.2f}x, p99 "
              f"{p99 / (1e3 * np.percentile(peer, 99)):.2f}x; the whole replay {rep.log_s / rep.wall_s:.2f}x real "
              f"time (peak RSS {peak_rss_mb():.0f} MB)\n")

    if not args.no_realtime:
        for est, rate in (("filter", None), ("fixed-lag", args.rates[0])):
            cfg = SmootherConfig(keyframe_hz=rate) if rate else None
            rep = replay(log, est, speed=1.0, config=cfg)
            print(f"{est} at real time{f' ({rate:g} Hz keyframes)' if rate else ''}")
            print(rep.table() + "\n")


if __name__ == "__main__":
    main()
