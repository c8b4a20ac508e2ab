#!/usr/bin/env python3
"""docs/relative.png: a 20 s ship-deck log with foot IMUs (seed 1). Velocity error against time of
the relative estimator (no surface data; error relative to the surface), of the seed's filter given
the true surface motion (surface.csv and foot_velocity.csv; world frame), and of the stationary-contact
filter, what a filter without any surface data assumes (world frame).
Usage: python scripts/figure_relative.py [OUT.png]"""
import sys
from dataclasses import replace
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from drs_smoother.evaluation import groundtruth_at  # noqa: E402
from drs_smoother.inekf import FilterConfig, run_filter  # noqa: E402
from drs_smoother.relative import relative_case, truth_in_relative_frame  # noqa: E402
from drs_smoother.sim import SimConfig, simulate  # noqa: E402
from drs_smoother.sim.sensors import FootImuConfig  # noqa: E402


def main(out: str) -> None:
    log = simulate(SimConfig(scenario="deck", duration_s=20.0, seed=1, foot_imu=FootImuConfig()))[0]
    blind = replace(log, surface=None, foot_velocity=None, groundtruth=None, groundtruth_feet=None)
    blind._robot = log._robot
    rel, frame, cfg, init = relative_case(blind, FilterConfig())
    r = run_filter(rel, cfg, init)
    _, _, v_rel = truth_in_relative_frame(log, frame, r.t)
    seed = run_filter(log, FilterConfig())
    static = run_filter(log, FilterConfig(variant="static-contact"))
    fig, ax = plt.subplots(figsize=(8, 3.6))
    ax.semilogy(r.t, np.linalg.norm(r.v[0] - v_rel, axis=1), label="relative: foot IMUs, no surface data "
                "(relative to the surface)")
    for res, label in ((seed, "seed's filter given the surface's motion (world)"),
                       (static, "stationary-contact filter, no surface data (world)")):
        truth = groundtruth_at(log.groundtruth, res.t)
        ax.semilogy(res.t, np.linalg.norm(res.v[0] - truth.v, axis=1), label=label, alpha=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|velocity error| [m/s]")
    ax.set_title("Ship deck (roll 5 deg, pitch 2 deg, heave 0.4 m, the walk 19 m from the centre)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(out)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "docs/relative.png")
