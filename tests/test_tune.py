"""`drs-smoother tune`: the noise floors against known noise, the slip density by the innovation likelihood."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from drs_smoother.cli import main
from drs_smoother.inekf import FilterConfig
from drs_smoother.sim import SimConfig, simulate, write_simulation
from drs_smoother.sim.sensors import SensorConfig
from drs_smoother.tuning import noise_floor, tune

# not the simulator's defaults: every noise changed, the IMU at 400 Hz and the encoders at 250 Hz
TRUE_NOISE = {"gyro": 0.004, "accel": 0.025, "encoder": 0.005, "foot_velocity": 0.035, "surface_orientation": 0.001}


def test_noise_floor_of_white_noise_on_a_smooth_signal():
    rng = np.random.default_rng(0)
    t = np.arange(0, 20, 0.002)
    x = np.column_stack([np.sin(2 * np.pi * 1.3 * t), 3 * np.cos(2 * np.pi * 0.4 * t)]) + rng.normal(0, 0.01, (len(t), 2))
    x[::500] += 1.0                                   # sparse spikes (impacts) do not move it
    assert noise_floor(x) == pytest.approx(0.01, rel=0.03)
    assert np.isnan(noise_floor(x[:10]))


def test_tune_recovers_the_simulators_noise_from_a_60_s_log():
    sens = SensorConfig(imu_hz=400.0, joints_hz=250.0, **TRUE_NOISE)
    log = simulate(SimConfig(scenario="ship", duration_s=60.0, seed=8, sensors=sens))[0]
    log = replace(log, metadata=replace(log.metadata, noise={}))          # the log does not say
    res = tune(log, FilterConfig(estimate_bias=False), check=True)
    # the likelihood decides what is written (measured, seed 8): gyro and encoder within 1.5 % of the truth; the
    # accelerometer's floor (0.025) kept out (x1.25 toward the default raises the likelihood by 6.7), foot
    # velocity and surface orientation too (each lowers it: the filter's model absorbs part of them)
    for key in ("gyro", "encoder"):
        assert res.tuned[key] == pytest.approx(TRUE_NOISE[key], rel=0.05), key
        assert res.before[key] != pytest.approx(TRUE_NOISE[key], rel=0.2), key      # the defaults were off
    assert set(res.kept) == {"accel", "foot_velocity", "surface_orientation"}, res.kept
    assert "lowers the innovation likelihood" in res.kept["foot_velocity"]
    assert "would move it back (+" in res.kept["accel"] and "at x1.25" in res.kept["accel"]
    for key in res.kept:
        assert key not in res.tuned and key not in res.noise_block()
    for kind in ("kinematics position", "sole orientation"):
        assert abs(res.nis_after[kind] - 1) < abs(res.nis_before[kind] - 1), kind
    assert res.loglik_after > res.loglik_before
    # the simulator has no slip: the likelihood's optimum is at the search's lower bound, and that is no value
    # to write: the block keeps the default
    assert "no slip" in res.how["contact"] and res.contact_likelihood < 2e-4 and "contact" not in res.tuned
    assert set(res.noise_block()) == set(res.tuned)


def test_tune_command_prints_the_noise_block(tmp_path, capsys):
    sens = SensorConfig(gyro=0.003)
    log, extra = simulate(SimConfig(scenario="platform", duration_s=8.0, seed=3, sensors=sens))
    write_simulation(log, extra, tmp_path / "log")
    assert main(["tune", str(tmp_path / "log"), "--no-bias", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["noise"]["gyro"] == pytest.approx(0.003, rel=0.1)
    assert set(out["checks"]) | set(out["kept"]) == {"gyro", "accel", "encoder", "foot_velocity", "surface_orientation"}
    assert out["nis_before"].keys() == out["nis_after"].keys() == {"kinematics position", "sole orientation"}
    # --write puts the block into metadata.json, the rest kept: the filter then runs on it
    before = json.loads((tmp_path / "log" / "metadata.json").read_text())
    assert main(["tune", str(tmp_path / "log"), "--no-bias", "--no-check", "--write"]) == 0
    text = capsys.readouterr()
    assert "NIS per innovation row" in text.out and '"noise": {' in text.out and "note: --write: " in text.err
    after = json.loads((tmp_path / "log" / "metadata.json").read_text())
    assert after["noise"]["gyro"] == pytest.approx(0.003, rel=0.1)
    assert {k: v for k, v in after.items() if k != "noise"} == {k: v for k, v in before.items() if k != "noise"}
    assert main(["filter", str(tmp_path / "log"), "-o", str(tmp_path / "est.csv"), "--no-bias"]) == 0


def test_tune_refuses_bad_input_in_one_line(tmp_path, capsys):
    assert main(["tune", str(tmp_path / "nothing")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("drs-smoother tune: error: ") and "nothing" in err[0]
    log = simulate(SimConfig(scenario="flat", duration_s=1.0, seed=1))[0]
    log = replace(log, imu=replace(log.imu, t=log.imu.t[:150], gyro_base=log.imu.gyro_base[:150],
                                   accel_base=log.imu.accel_base[:150]))
    with pytest.raises(Exception, match="imu.csv has 150 samples, too few to tell its noise"):
        tune(log, FilterConfig(estimate_bias=False))
    with pytest.raises(SystemExit) as exc:
        main(["tune", str(tmp_path), "--variant", "relative"])
    assert exc.value.code == 2
