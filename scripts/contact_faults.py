#!/usr/bin/env python3
"""Slips and false contact flags against the estimators, from the command line's start.

For each seed: a 30 s rocking-treadmill walk simulated plain, with 8 slips of 3-10 cm (`simulate --slip 8`)
and with 5 % false contact flags (`simulate --false-contacts 0.05`); the filter, the batch and the fixed-lag
smoother run on each as `drs-smoother filter/smooth LOG` does (no ground truth, heading unknown), unprotected,
with the contact gate (`--contact-gate 11.3`) and with it touchdowns confirmed by the sole's speed
(`--touchdown-speed 0.3`), or with the contact probability (`--contact-probability`); `evaluate --settle 10`
scores them. Printed per estimator
and seed: velocity RMSE after 10 s and final position error, plain -> faulty, and whether the faulty log
meets the targets (velocity RMSE within 1.2x of the plain log's, final error within +2 cm of it).
Usage: python scripts/contact_faults.py [--seeds 1,2,3] [--estimators filter,batch,fixed-lag]
       [--protections 'unprotected,gate 11.3,gate+td 0.3'] [--out DIR] [--duration 30]
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
from pathlib import Path

from drs_smoother.cli import main

ESTIMATORS = {"filter": ["filter"], "batch": ["smooth", "--mode", "batch", "--no-cov"],
              "fixed-lag": ["smooth", "--mode", "fixed-lag", "--no-cov"]}
PROTECTIONS = {"unprotected": [], "gate 11.3": ["--contact-gate", "11.3"],
               "gate+td 0.3": ["--contact-gate", "11.3", "--touchdown-speed", "0.3"],
               "probability": ["--contact-probability"]}
FAULTS = {"8 slips": ["--slip", "8"], "5 % false flags": ["--false-contacts", "0.05"]}


def quiet(argv: list[str]) -> str:
    """drs-smoother ARGV in this process; its stdout (stderr dropped); a failure raises."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    if code != 0:
        raise SystemExit(f"drs-smoother {' '.join(argv)}: exit {code}: {err.getvalue().strip()}")
    return out.getvalue()


def scores(log: Path, estimator: str, flags: list[str], out: Path) -> tuple[float, float]:
    """(velocity RMSE after 10 s, final position error) of one estimator's run from the command line."""
    quiet([*ESTIMATORS[estimator][:1], str(log), "-o", str(out), *ESTIMATORS[estimator][1:], *flags])
    s = json.loads(quiet(["evaluate", str(log), str(out), "--settle", "10", "--json"]))
    return s["rmse_v_m_s"], s["final_position_drift_m"]


def meets(plain: tuple[float, float], faulty: tuple[float, float]) -> bool:
    return faulty[0] <= 1.2 * plain[0] and faulty[1] <= plain[1] + 0.02


def main_(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--estimators", default=",".join(ESTIMATORS), help="comma-separated, of: " + ", ".join(ESTIMATORS))
    ap.add_argument("--protections", default=",".join(PROTECTIONS), help="comma-separated, of: " + ", ".join(PROTECTIONS))
    ap.add_argument("--out", default=None, help="folder for the logs and estimates (default: a temporary one)")
    args = ap.parse_args(argv)
    work = Path(args.out or tempfile.mkdtemp(prefix="contact_faults_"))
    print("estimator  protection   fault            seed  v RMSE plain -> faulty [m/s]  final plain -> faulty [m]  target")
    for seed in [int(s) for s in args.seeds.split(",")]:
        logs = {}
        for name, flags in {"plain": [], **FAULTS}.items():
            logs[name] = work / f"{name.replace(' ', '_').replace('%', 'pc')}_{seed}"
            if not (logs[name] / "imu.csv").is_file():
                quiet(["simulate", str(logs[name]), "--duration", str(args.duration), "--seed", str(seed), *flags])
        for estimator in args.estimators.split(","):
            for protection in args.protections.split(","):
                pflags = PROTECTIONS[protection]
                tag = f"{estimator}_{protection.replace(' ', '')}"
                plain = scores(logs["plain"], estimator, pflags, work / f"{tag}_plain_{seed}.csv")
                for fault in FAULTS:
                    got = scores(logs[fault], estimator, pflags, work / f"{tag}_{logs[fault].name}.csv")
                    print(f"{estimator:10s} {protection:12s} {fault:16s} {seed:4d}  {plain[0]:.3f} -> {got[0]:.3f}"
                          f"{'':17s}{plain[1]:.3f} -> {got[1]:.3f}{'':15s}{'met' if meets(plain, got) else 'NOT met'}",
                          flush=True)


if __name__ == "__main__":
    main_()
