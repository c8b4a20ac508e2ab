#!/usr/bin/env python3
"""Write the filter's reference estimates (data/filter_reference_2026-12.npz) that tests/test_engine.py
compares the compiled filter with: six 3 s logs and configurations (support and all-contacts
policies, the three variants, biases), every 5th IMU sample and every 50th covariance.
The stored file was made by the filter's NumPy implementation before the compiled core
(commit 5209ba7) with: python scripts/make_filter_reference.py CHECKOUT OUT.npz
(CHECKOUT: the repository folder whose tests/filter_helpers.py to use)."""
import sys
from dataclasses import replace

import numpy as np

from drs_smoother.sim import SimConfig, simulate
from drs_smoother.sim.sensors import SensorConfig
from drs_smoother.inekf import FilterConfig, run_filter

CASES = {
    "support": (dict(duration_s=3.0, seed=11), dict()),
    "all": (dict(duration_s=3.0, seed=11), dict(contacts="all")),
    "position-only": (dict(duration_s=3.0, seed=11), dict(variant="position-only")),
    "static-contact": (dict(duration_s=3.0, seed=11), dict(variant="static-contact")),
    "ship-bias": (dict(duration_s=3.0, seed=12, scenario="ship"), dict()),
    "flat-bias-all": (dict(duration_s=3.0, seed=13, scenario="flat"), dict(contacts="all")),
}


def case(name: str):
    """(log, filter configuration, with biases) of one reference case."""
    sim, cfg = CASES[name]
    sens = replace(SensorConfig(), gyro_bias=1e-4, accel_bias=1e-3, initial_gyro_bias=0.005,
                   initial_accel_bias=0.05) if "bias" in name else SensorConfig()
    return simulate(SimConfig(sensors=sens, **sim))[0], FilterConfig(cov_every=50, **cfg), "bias" in name


def main(checkout: str, path: str) -> None:
    sys.path.insert(0, checkout + "/tests")
    from filter_helpers import seed_initial_state
    out = {}
    for name in CASES:
        log, c, with_bias = case(name)
        r = run_filter(log, c, seed_initial_state(log, c, with_bias=with_bias))
        for k, a in (("R", r.R[0, ::5]), ("v", r.v[0, ::5]), ("p", r.p[0, ::5]), ("d", r.d[0, ::5]),
                     ("P", r.P_xi[0]), ("support", r.support[::5])):
            out[f"{name}/{k}"] = a
        if r.bias is not None:
            out[f"{name}/bias"] = r.bias[0, ::5]
    np.savez_compressed(path, **out)
    print({k: v.shape for k, v in out.items()})


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
