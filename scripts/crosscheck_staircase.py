"""Cross-check on GTSAM's legged_staircase log: our InEKF (all contacts), batch and fixed-lag
smoothers against gtsam.LeggedInvariantEKF and gtsam.LeggedFixedLagSmoother.

    python scripts/crosscheck_staircase.py [--out docs] [--example-tuning]

Imports the log from the installed gtsam (drs-smoother import gtsam-legged), runs the five
estimators from the same initial state with the same noise model (drs_smoother/crosscheck.py),
prints the displacement table and the pairs' differences, and writes crosscheck_staircase.png.
With --example-tuning it also runs GTSAM's example tuning (accel noise 0.02, footholdInitSigma
0.5) to show what those two settings change.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from drs_smoother.crosscheck import import_staircase, markdown, run_crosscheck, with_example_tuning
from drs_smoother.logs import read_log
from drs_smoother.plots import plot_crosscheck


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs", help="folder for the figure (default: docs)")
    ap.add_argument("--example-tuning", action="store_true", help="also run GTSAM's example tuning")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        log = read_log(import_staircase(Path(tmp) / "staircase"))
        cc = run_crosscheck(log)
        print(markdown(cc))
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        png = plot_crosscheck(cc, out / "crosscheck_staircase.png",
                              "GTSAM legged_staircase: ours vs GTSAM's legged estimators")
        print(f"\nfigure -> {png}")
        worst = max(cc.table(), key=lambda r: r["max_m"])
        i = int(np.argmax(np.linalg.norm(cc.difference(*worst["pair"].split(" vs ")), axis=1)))
        print(f"largest difference over time: {worst['pair']}, {worst['max_m']:.3f} m at t = {cc.t_grid[i]:.2f} s")
        if args.example_tuning:
            print("\nWith GTSAM's example tuning (accel 0.02 m/s^2/sqrt(Hz), footholdInitSigma 0.5 m):\n")
            print(markdown(with_example_tuning(log)))


if __name__ == "__main__":
    main()
