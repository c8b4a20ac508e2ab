#!/usr/bin/env python3
"""Benchmark the InEKF against gtsam.LeggedInvariantEKF on the same log, in the same process.

For each log length: our filter over the log (one trial without and with bias states, and M
trials batched), our filter
through the streaming API (add_imu / add_joints ... per sample, as a robot calls it; and with the kinematics
given, add_kinematics, as GTSAM's row takes them), and
GTSAM's legged invariant EKF over the same IMU and kinematics (predict per IMU sample,
contacts at every kinematics sample); time per IMU sample (per trial), the ratio to GTSAM,
and the process's peak resident memory so far. The log runs get the log's kinematics computed
once beforehand (as GTSAM's does; the compiled kinematics, chain.py, are timed apart). The first
call pays the kernels' compile or cache load; it is timed apart and reported. Every other row is the best of
--repeat runs (GTSAM's too: this host's speed swings by 1.5x between seconds, and the best run is the one least
slowed). After the streaming run, the latency per IMU sample of `replay --speed 0` (mean, p99, max).
Usage: python scripts/bench_filter.py [--durations 30] [--imu-rate 400] [--kin-rate 250] [--trials 100] [--repeat 3]
[--no-stream]
"""
from __future__ import annotations

import argparse
import resource
import time

import gtsam
import numpy as np

from drs_smoother.inekf import FilterConfig, InitialState, OnlineFilter, run_filter
from drs_smoother.inekf.events import IMU
from drs_smoother.inekf.filter import log_events, prior_covariance, resolve_noise, send
from drs_smoother.inekf.inputs import kinematics_from_log
from drs_smoother.lie import quat_wxyz_to_rotation, so3_exp
from drs_smoother.peers import legged_peer
from drs_smoother.replay import replay
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.sim.sensors import SensorConfig


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def initial_states(log, cfg: FilterConfig, M: int, rng) -> InitialState:
    gt = log.groundtruth
    R0 = quat_wxyz_to_rotation(gt.quat_world_base_wxyz[0])
    P0 = prior_covariance(cfg, R0, False, gt.v_world_base[0], gt.p_world_base[0])
    R = so3_exp(rng.normal(0, 0.2, (M, 3))) @ R0
    return InitialState(R, gt.v_world_base[0] + rng.normal(0, 0.3, (M, 3)), np.repeat(gt.p_world_base[:1], M, 0),
                        np.repeat(P0[None], M, 0))


def timed(f):
    t0 = time.perf_counter()
    out = f()
    return time.perf_counter() - t0, out


def best(f, repeat: int) -> float:
    """The least wall time of `repeat` runs of f (s)."""
    return min(timed(f)[0] for _ in range(repeat))


def stream(log, cfg, init, kin=None) -> None:
    """The log through the streaming API, one call per measurement (kinematics computed online by
    add_joints; or, kin given, its samples by add_kinematics, as GTSAM's row takes them), the estimate read
    after every IMU sample, as a robot's control loop would."""
    f = OnlineFilter(log.metadata.setup(), cfg, init, robot=log.robot_model() if log.joints is not None else None)
    kin_t = log.joints.t if log.joints is not None else log.feet.t
    times, kinds, rows = log_events(log, kin_t)
    for t, kind, r in zip(times.tolist(), kinds.tolist(), rows.tolist()):
        send(f, log, t, kind, r, kin)
        if kind == IMU:
            f.estimate()
    f.flush()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[30.0])
    ap.add_argument("--imu-rate", type=float, default=400.0)
    ap.add_argument("--kin-rate", type=float, default=250.0, help="joints and contacts rate in Hz (default 250)")
    ap.add_argument("--trials", type=int, default=100, help="trials of the batched run (default 100)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per row, the best kept (default 3)")
    ap.add_argument("--no-stream", action="store_true", help="skip the streaming-API run")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    cfg1, cfgM = FilterConfig(), FilterConfig(cov_every=25)
    print(f"{'log [s]':>7} {'case':<22} {'wall [s]':>9} {'us/IMU/trial':>12} {'x GTSAM':>8} {'peak RSS [MB]':>13}")
    for T in args.durations:
        log, _ = simulate(SimConfig(duration_s=T, seed=args.seed, sensors=SensorConfig(imu_hz=args.imu_rate, joints_hz=args.kin_rate,
                                                                                contacts_hz=args.kin_rate)))
        n = len(log.imu.t)
        gt = log.groundtruth
        nav0 = gtsam.NavState(gtsam.Rot3(quat_wxyz_to_rotation(gt.quat_world_base_wxyz[0])), gt.p_world_base[0],
                              gt.v_world_base[0])
        cov0 = np.diag([0.01] * 3 + [1e-4] * 3 + [0.01] * 3)
        r = max(1, args.repeat)
        peer_s = min(legged_peer(log, nav0, cov0, "gtsam-legged-iekf", at_kinematics=True).seconds for _ in range(r))
        us_gtsam = peer_s / n * 1e6
        rows = [("gtsam LeggedInvariantEKF", peer_s, 1)]
        t_kin, kin = timed(lambda: kinematics_from_log(log, resolve_noise(log, cfg1)["encoder"]))
        rows.append(("kinematics (chain.py)", t_kin, 1))
        first, _ = timed(lambda: run_filter(log, cfg1, initial_states(log, cfg1, 1, rng), kinematics=kin))
        rows.append(("first run (load/compile)", first, 1))
        rows.append(("ours, log, 1 trial", best(lambda: run_filter(log, cfg1, initial_states(log, cfg1, 1, rng),
                                                                    kinematics=kin), r), 1))
        cfgB = FilterConfig(estimate_bias=True)            # the command line's default: with bias states
        timed(lambda: run_filter(log, cfgB, initial_states(log, cfgB, 1, rng), kinematics=kin))   # its load
        rows.append(("ours, log, with biases", best(lambda: run_filter(log, cfgB, initial_states(log, cfgB, 1, rng),
                                                                        kinematics=kin), r), 1))
        if not args.no_stream:
            rows.append(("ours, streaming API", best(lambda: stream(log, cfg1, initial_states(log, cfg1, 1, rng)), r), 1))
            rows.append(("  kinematics given", best(lambda: stream(log, cfg1, initial_states(log, cfg1, 1, rng), kin),
                                                    r), 1))
        M = args.trials
        rows.append((f"ours, log, {M} trials", best(lambda: run_filter(log, cfgM, initial_states(log, cfgM, M, rng),
                                                                        kinematics=kin), r), M))
        for name, sec, m in rows:
            us = sec / n / m * 1e6
            print(f"{T:7.0f} {name:<22} {sec:9.2f} {us:12.1f} {us / us_gtsam:8.2f} {peak_rss_mb():13.0f}", flush=True)
        if not args.no_stream:            # the streaming API's latency per IMU sample, as `replay --speed 0` prints it
            imu = replay(log, "filter", speed=0.0, config=cfg1).streams.get("imu")
            print(f"{T:7.0f} {'  replay --speed 0':<22} " + (
                f"IMU sample until its estimate: mean {imu.mean * 1e6:.1f} us, p99 {imu.p99 * 1e6:.1f} us, "
                f"max {imu.max * 1e6:.0f} us (after the 1 s warm-up)" if imu is not None else
                "no IMU sample after the 1 s warm-up (a longer log: --durations)"), flush=True)


if __name__ == "__main__":
    main()
