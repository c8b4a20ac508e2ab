"""IMU biases are estimated by default on the command line (`--no-bias`: the seed's state).

The issue's case: a ship log (not the simulator's default scenario) whose gyro has a constant bias
of 0.005 rad/s std per axis and no random walk, no bias noise in its metadata."""
from __future__ import annotations

import json

import numpy as np
import pytest

from drs_smoother.cli import main
from drs_smoother.estimates import read_estimate_csv
from drs_smoother.sim import SimConfig, simulate, write_simulation
from drs_smoother.sim.sensors import SensorConfig


@pytest.fixture(scope="module")
def biased_ship(tmp_path_factory):
    d = tmp_path_factory.mktemp("bias")
    log, extra = simulate(SimConfig(scenario="ship", duration_s=30.0, seed=3,
                                    sensors=SensorConfig(initial_gyro_bias=0.005, initial_accel_bias=0.0)))
    write_simulation(log, extra, d / "log")
    assert "gyro_bias" not in json.loads((d / "log" / "metadata.json").read_text())["noise"]
    return d, extra["groundtruth_bias.csv"][2][0]


def _yaw_after(capsys, d, est, t=10.0) -> float:
    assert main(["evaluate", str(d / "log"), str(est), "--settle", str(t), "--json"]) == 0
    return json.loads(capsys.readouterr().out)["rmse_yaw_deg"]


def test_the_default_estimates_a_constant_gyro_bias(biased_ship, capsys):
    d, bias_true = biased_ship
    assert main(["filter", str(d / "log"), "-o", str(d / "default.csv")]) == 0
    assert main(["filter", str(d / "log"), "-o", str(d / "nobias.csv"), "--no-bias"]) == 0
    est = read_estimate_csv(d / "default.csv")
    assert est.bias is not None and read_estimate_csv(d / "nobias.csv").bias is None
    # the gyro bias after 30 s within 2 std of the truth on each axis, roll/pitch axes within 0.5 mrad/s
    err = est.bias[-1, :3] - bias_true[:3]
    std = np.array([est.std[k][-1] for k in ("bgx", "bgy", "bgz")])
    assert np.all(np.abs(err) < 2 * std) and np.all(np.abs(err[:2]) < 5e-4), (err, std)
    # measured (seed 3): yaw RMSE after 10 s 0.69 deg by default (the bias model kept), 1.27 deg with --no-bias; the filter's own
    # yaw std there is about 1 deg (a 5 deg roll makes yaw weakly observable)
    on, off = _yaw_after(capsys, d, d / "default.csv"), _yaw_after(capsys, d, d / "nobias.csv")
    assert on < 0.8 and on < off / 1.5, (on, off)


def test_a_filter_estimating_biases_takes_an_initial_state_without_them():
    """A 9 x 9 prior (no biases) handed to a filter that estimates them: zero biases, config.init_std's prior."""
    from drs_smoother.inekf import FilterConfig, run_filter
    from drs_smoother.inekf.config import default_initial_state
    log = simulate(SimConfig(scenario="flat", duration_s=1.0, seed=2))[0]
    cfg = FilterConfig(estimate_bias=True)
    init = default_initial_state(log, cfg, False)
    res = run_filter(log, cfg, init)
    assert res.P0.shape[-1] == 15 and np.allclose(res.P0[0, 9:12, 9:12], np.eye(3) * cfg.init_std["bg"] ** 2)
    assert np.all(res.bias[0, 0] == 0) and np.all(np.isfinite(res.bias))
