#!/usr/bin/env python3
"""Benchmark the Monte Carlo study: wall time per estimator for a 100-trial study, and the
scaling of the study with worker processes.

The filter variants run all their trials batched (measured for the full --trials); the
smoothers and GTSAM's peers cost the same per trial, so they are measured on --sample
trials and scaled to the trials each runs in a study (--trials; GTSAM's peers their first 20), the smoothers
also as the study runs them (both of a trial on one front-end run). Then a small study (--sample trials of the
per-trial estimators) runs with 1 and 2 workers.
Usage: python scripts/bench_study.py [--trials 100] [--sample 3] [--duration 30]
"""
from __future__ import annotations

import argparse
import resource
import time
from dataclasses import replace

from drs_smoother.sim import SimConfig, simulate
from drs_smoother.study import BOTH_SMOOTHERS, ESTIMATORS, StudyConfig, run_study, run_task
from drs_smoother.inekf import VARIANTS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--sample", type=int, default=3, help="trials measured for the per-trial estimators")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    log = simulate(SimConfig(duration_s=args.duration, seed=args.seed))[0]
    config = StudyConfig(duration_s=args.duration, trials=args.trials, seed=args.seed, filter_chunk=args.trials)
    print(f"{args.duration:g} s rocking-treadmill log, {args.trials} trials, one process")
    print(f"{'estimator':>20} {'measured trials':>15} {'wall [s]':>9} {'s per trial':>11} "
          f"{'all its trials [s]':>18}")
    per_trial = {}
    for est in ESTIMATORS:
        trials = list(range(args.trials)) if est in VARIANTS else list(range(args.sample))
        t0 = time.perf_counter()
        if est in VARIANTS:
            run_task(log, config, est, trials)
        else:
            for m in trials:
                run_task(log, config, est, [m])
        wall = time.perf_counter() - t0
        per_trial[est] = wall / len(trials)
        print(f"{est:>20} {len(trials):15d} {wall:9.1f} {per_trial[est]:11.2f} "
              f"{per_trial[est] * config.trials_of(est):18.0f}", flush=True)
    # what the study runs: both smoothers of a trial as one task, on one front-end run
    t0 = time.perf_counter()
    for m in range(args.sample):
        run_task(log, config, BOTH_SMOOTHERS, [m])
    both = (time.perf_counter() - t0) / args.sample
    print(f"{BOTH_SMOOTHERS:>20} {args.sample:15d} {both * args.sample:9.1f} {both:11.2f} {both * args.trials:18.0f}"
          f"  (the two alone: {per_trial['fixed-lag'] + per_trial['batch']:.2f} s per trial)", flush=True)
    del per_trial["fixed-lag"], per_trial["batch"]
    per_trial[BOTH_SMOOTHERS] = both
    total = sum(sec * config.trials_of(est) for est, sec in per_trial.items())   # (the peers: their first N trials)
    print(f"{'all':>20} {'':>15} {'':>9} {'':>11} {total:18.0f}  (= {total / 60:.0f} min on one core, the "
          "smoothers sharing their front end)")
    small = replace(config, trials=args.sample, estimators=tuple(e for e in ESTIMATORS if e not in VARIANTS))
    print(f"\nscaling: {args.sample} trials x {len(small.estimators)} per-trial estimators")
    base = None
    for workers in (1, 2):
        t0 = time.perf_counter()
        run_study(log, small, workers=workers)
        wall = time.perf_counter() - t0
        base = base or wall
        print(f"  {workers} worker(s): {wall:6.1f} s, speed-up {base / wall:4.2f}", flush=True)
    print(f"peak RSS of this process {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
