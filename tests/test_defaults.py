"""The command line's defaults against its explicit choices, from its own start (no ground truth, heading
unknown): a default is a claim about every log.

- The bias model: the bias-free and the bias filter compared by innovation likelihood (bias_choice.py).
  On bias-free logs of every surface family, started 100 deg off in heading, the default must keep the
  bias-free model (so its estimate is --no-bias's); on logs with constant biases it must keep the bias
  model and its yaw must beat --no-bias's by 1.5x.
- The real iCub walk (data/icub-walk-1m, Vicon, BSD-3): default filter and batch smoother against the
  truth; its still start's biases.
- The variant: proposed where the kinematics give sole orientations, else position-only.
"""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from drs_smoother.bias_choice import choose_bias_model
from drs_smoother.cli import main
from drs_smoother.estimates import read_estimate_csv
from drs_smoother.evaluation import groundtruth_at, static_floor_scores, tilt_errors
from drs_smoother.inekf import FilterConfig, run_filter
from drs_smoother.logs import read_log
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.sim.sensors import SensorConfig
from drs_smoother.still_start import find_still_start

ICUB = Path(__file__).resolve().parents[1] / "data" / "icub-walk-1m"
QUIET = dict(cov_every=10 ** 9, std_every=10 ** 9)


def _errors_after(log, est, settle_s=10.0) -> dict:
    """Tilt, yaw (deg) and velocity (m/s) RMSE after settle_s against the simulator's truth."""
    truth = groundtruth_at(log.groundtruth, est.t)
    k = est.t >= est.t[0] + settle_s
    yaw = lambda R: np.arctan2(R[:, 1, 0], R[:, 0, 0])          # noqa: E731
    dyaw = np.angle(np.exp(1j * (yaw(est.R_world_base) - yaw(truth.R))))
    rms = lambda x: float(np.degrees(np.sqrt(np.mean(x[k] ** 2))))  # noqa: E731
    return {"tilt": rms(tilt_errors(est.R_world_base, truth.R)), "yaw": rms(dyaw),
            "v": float(np.sqrt(np.mean(np.sum((est.v_world_base - truth.v)[k] ** 2, axis=1))))}


def _estimation_view(log):
    """The log as the estimators see it (no ground truth)."""
    return log.without_groundtruth()


@pytest.mark.parametrize("scenario,seed", [("ship", 0), ("ship", 1), ("ship", 2), ("platform", 0), ("platform", 1),
                                           ("platform", 2), ("deck", 0), ("deck", 1), ("deck", 2),
                                           ("rocking-treadmill", 0), ("rocking-treadmill", 1),
                                           ("rocking-treadmill", 2), ("flat", 0), ("flat", 1), ("flat", 2)])
def test_the_default_keeps_the_bias_free_model_on_a_bias_free_log(scenario, seed):
    """The truth 100 deg from the command line's start (yaw 0, p = 0): the bias model would absorb the heading
    correction; the likelihood keeps the bias-free model, whose estimate is then the default's."""
    sens = SensorConfig(imu_hz=250.0, joints_hz=125.0, contacts_hz=125.0)     # not the simulator's 500 Hz
    log = simulate(SimConfig(scenario=scenario, duration_s=12.0, seed=seed, heading_deg=100.0, sensors=sens))[0]
    choice = choose_bias_model(_estimation_view(log), FilterConfig(**QUIET))
    assert not choice.estimate_bias, (choice.loglik_bias - choice.loglik_no_bias)
    assert choice.still is None and choice.log.imu is log.imu        # no still start: the IMU untouched


@pytest.mark.parametrize("scenario,seed", [("ship", 3), ("platform", 3), ("rocking-treadmill", 3)])
def test_the_default_keeps_the_bias_model_on_a_log_with_constant_biases(scenario, seed):
    """Constant biases of 0.005 rad/s and 0.05 m/s^2 std per axis: the bias model kept, yaw after 10 s at least
    1.5x lower than the bias-free filter's, tilt and velocity no worse."""
    log = simulate(SimConfig(scenario=scenario, duration_s=20.0, seed=seed,
                             sensors=SensorConfig(initial_gyro_bias=0.005, initial_accel_bias=0.05)))[0]
    view = _estimation_view(log)
    choice = choose_bias_model(view, FilterConfig(cov_every=10 ** 9, std_every=1))
    assert choice.estimate_bias
    on = _errors_after(log, choice.result.estimate())
    off = _errors_after(log, run_filter(view, FilterConfig(estimate_bias=False, **QUIET)).estimate())
    assert on["yaw"] < off["yaw"] / 1.5 and on["tilt"] < off["tilt"] and on["v"] < 1.05 * off["v"], (on, off)


@pytest.mark.parametrize("bias,kept", [(0.005, True), (0.0, False)])
def test_the_smoothers_take_the_kept_models_run_as_their_front_end(bias, kept):
    """The bias choice's kept run (with states_at_kinematics) is the smoothers' front end: the same estimates
    as running it again (the command line's `smooth` runs the filter twice, not three times), with either
    model kept; a run without the states at the kinematics samples, or of the other model, is refused."""
    from drs_smoother.errors import DrsError
    from drs_smoother.inekf.config import default_initial_state
    from drs_smoother.smoother.batch import smooth_batch
    from drs_smoother.smoother.fixed_lag import smooth_fixed_lag
    from drs_smoother.smoother.graph import SmootherConfig
    sensors = SensorConfig(initial_gyro_bias=bias, initial_accel_bias=10 * bias)     # rad/s, m/s^2
    log = _estimation_view(simulate(SimConfig(scenario="ship", duration_s=10.0, seed=3, sensors=sensors))[0])
    init = default_initial_state(log, FilterConfig(), False)
    choice = choose_bias_model(log, FilterConfig(**QUIET), init, states_at_kinematics=True)
    assert choice.estimate_bias == kept
    cfg = SmootherConfig(filter=choice.config)
    for smooth in (lambda **kw: smooth_batch(choice.log, cfg, choice.init, covariances=False, **kw),
                   lambda **kw: smooth_fixed_lag(choice.log, cfg, 1.0, choice.init, covariances=False, **kw)):
        again, reused = smooth(), smooth(front=choice.result)
        assert np.array_equal(again.p, reused.p) and np.array_equal(again.R, reused.R)
        assert reused.front is choice.result
    # with a keeper for each run (the command line's fixed-lag mode), the kept run's window states spare the
    # fixed-lag smoother its second front-end run: the same estimates
    from drs_smoother.inekf.online import OnlineFilter
    from drs_smoother.smoother.fixed_lag import WindowStates
    windowed = choose_bias_model(log, FilterConfig(**QUIET), init, states_at_kinematics=True,
                                 keeper=lambda: WindowStates(cfg, 1.0))
    runs, run_log = [], OnlineFilter.run_log
    OnlineFilter.run_log = lambda self, *a, **k: (runs.append(1), run_log(self, *a, **k))[1]
    try:
        once = smooth_fixed_lag(windowed.log, cfg, 1.0, windowed.init, covariances=False, front=windowed.result)
    finally:
        OnlineFilter.run_log = run_log
    assert not runs and windowed.result.kept.complete
    assert np.array_equal(once.p, reused.p) and np.array_equal(once.R, reused.R)
    plain = run_filter(choice.log, choice.config, choice.init)
    with pytest.raises(DrsError, match="without states_at_kinematics"):
        smooth_batch(choice.log, cfg, choice.init, covariances=False, front=plain)
    other = run_filter(choice.log, replace(choice.config, estimate_bias=not kept), init, states_at_kinematics=True)
    with pytest.raises(DrsError, match="estimates (no )?biases and this configuration"):
        smooth_fixed_lag(choice.log, cfg, 1.0, choice.init, covariances=False, front=other)


def test_the_icub_walk_starts_still_and_its_gyro_bias_is_read_off():
    """5.5 s in double support: the still start ends before the first weight shift; the gyro's mean there
    about the vertical (0.32 deg/s while Vicon's yaw changes by 0.003 deg) is its bias."""
    log = read_log(ICUB, groundtruth=False)
    still, text = find_still_start(log, 1e-4, 1e-3, 0.1)
    assert still is not None and 4.5 < still.t1 < 5.5 and still.ended_by == "joint motion", text
    k = log.imu.t <= still.t1
    assert np.allclose(still.gyro_bias, log.imu.gyro_base[k].mean(axis=0))
    up = -log.imu.accel_base[k].mean(axis=0)
    up /= np.linalg.norm(up)
    assert abs(still.gyro_bias @ up - (-0.0055)) < 0.001      # about the vertical (the IMU is mounted turned)
    assert 2e-4 <= still.gyro_bias_std[0] < 1e-3


def test_a_log_that_starts_walking_has_no_still_start():
    log = simulate(SimConfig(scenario="flat", duration_s=3.0, seed=1))[0]
    still, text = find_still_start(log, 1e-4, 1e-3, 0.1)
    assert still is None and "no still start" in text


def test_a_still_start_on_a_rotating_surface_fits_the_mounting_and_the_bias():
    """Standing on a surface that turns about two axes: the gyro reads R_bs w_S + b; the fit recovers b."""
    log = simulate(SimConfig(scenario="ship", duration_s=4.0, seed=4))[0]
    from drs_smoother.lie import quat_wxyz_to_rotation, so3_exp
    s = log.surface
    t = log.imu.t
    i = np.clip(np.searchsorted(s.t, t, side="right") - 1, 0, len(s.t) - 1)
    w_S = np.einsum("nji,nj->ni", quat_wxyz_to_rotation(s.quat_world_surface_wxyz)[i], s.w_world_surface[i])
    R_bs, b = so3_exp(np.array([0.3, -0.2, 2.0])), np.array([0.004, -0.006, 0.003])
    rng = np.random.default_rng(0)
    gyro = w_S @ R_bs.T + b + rng.normal(0, 0.002, w_S.shape)
    still_log = replace(log, imu=replace(log.imu, gyro_base=gyro),
                        joints=replace(log.joints, q=np.broadcast_to(log.joints.q[0], log.joints.q.shape).copy()),
                        contacts=replace(log.contacts, in_contact=np.ones_like(log.contacts.in_contact)))
    still, text = find_still_start(still_log, 1e-4, 1e-3, 0.1)
    assert still is not None and still.ended_by == "end of log", text
    assert np.all(np.abs(still.gyro_bias - b) < 3e-4), (still.gyro_bias, b)
    assert np.allclose(still.accel_bias, 0)          # a moving surface: the accelerometer's is not told


@pytest.fixture(scope="module")
def icub_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("icub")
    gt = read_log(ICUB).groundtruth
    out = {}
    for name, args in (("filter", ["filter"]), ("batch", ["smooth"]), ("filter-nobias", ["filter", "--no-bias"]),
                       ("fixed-lag", ["smooth", "--mode", "fixed-lag", "--no-cov"])):
        path = d / f"{name}.csv"
        assert main([args[0], str(ICUB), "-o", str(path), *args[1:]]) == 0
        out[name] = static_floor_scores(read_estimate_csv(path), gt)
        out[name]["messages"] = json.loads(path.with_suffix(".json").read_text())["messages"]
    return out


def test_the_default_filter_and_smoother_on_the_real_icub_walk(icub_runs):
    """Default flags, the command line's start; scored against Vicon with the first pose aligned in yaw and
    position (the estimator's world is its own on a static floor). Measured: filter 0.038 m, batch 0.035 m,
    tilt 0.84 / 0.75 deg; --no-bias 0.080 m; the previous default (biases from zero, wide prior) 0.163 m. The
    fixed-lag smoother online: ATE 0.0108 m against the filter's 0.0100, final 0.045 m (0.022 / 0.042 with the
    window's prior in NavState's chart, 0.018 / 0.080 in the filter's without the heading held)."""
    f, b, nb = icub_runs["filter"], icub_runs["batch"], icub_runs["filter-nobias"]
    fl = icub_runs["fixed-lag"]
    assert fl["tilt_rmse_deg"] < 1.0 and fl["ate_se3_m"] <= 1.2 * f["ate_se3_m"] and fl["final_error_m"] <= 0.05, fl
    assert f["tilt_rmse_deg"] < 1.0 and b["tilt_rmse_deg"] < 1.0, (f, b)
    assert f["final_error_m"] <= 0.045 and b["final_error_m"] <= 0.040, (f, b)
    assert b["final_error_m"] <= f["final_error_m"] and b["ate_se3_m"] <= f["ate_se3_m"], (f, b)
    assert f["final_error_m"] < nb["final_error_m"] and f["ate_se3_m"] <= 1.05 * nb["ate_se3_m"], (f, nb)
    assert any("still start 0.00-" in m for m in f["messages"]), f["messages"]


def test_the_default_variant_fits_the_log(tmp_path, capsys):
    """feet.csv without sole orientations: position-only, said in a note; joints.csv: proposed."""
    from drs_smoother.estimators import variant_for_log
    from drs_smoother.logs import write_log
    log = simulate(SimConfig(scenario="flat", duration_s=2.0, seed=1))[0]
    assert variant_for_log(ICUB)[0] == "proposed"
    from drs_smoother.inekf.inputs import kinematics_from_log
    from drs_smoother.streams import FeetStream
    kin = kinematics_from_log(log, 0.0)
    feet_log = replace(log, joints=None, feet=FeetStream(kin.t, kin.p_base_sole, None))
    folder = write_log(feet_log, tmp_path / "feet")
    assert variant_for_log(folder)[0] == "position-only"
    assert main(["filter", str(folder), "-o", str(tmp_path / "e.csv"), "--no-bias"]) == 0
    assert "--variant position-only (feet.csv has sole positions but no orientations)" in capsys.readouterr().err


def test_tune_write_does_not_make_the_real_walk_worse(icub_runs, tmp_path):
    """tune --write on the iCub walk (no noise block of its own), then the default filter: never worse than the
    untuned run. Measured: every stream's floor lowers the likelihood there, so nothing is written."""
    import shutil
    log = tmp_path / "icub"
    shutil.copytree(ICUB, log)
    assert main(["tune", str(log), "--write"]) == 0
    assert main(["filter", str(log), "-o", str(tmp_path / "e.csv")]) == 0
    tuned = static_floor_scores(read_estimate_csv(tmp_path / "e.csv"), read_log(log).groundtruth)
    base = icub_runs["filter"]
    assert tuned["final_error_m"] <= base["final_error_m"] + 1e-4 and tuned["ate_se3_m"] <= base["ate_se3_m"] + 1e-4


def test_an_encoder_floor_is_its_resolution():
    from drs_smoother.tuning import encoder_resolution
    q = np.round(np.cumsum(np.random.default_rng(0).normal(0, 0.01, (500, 3)), axis=0) / 0.0015) * 0.0015
    assert encoder_resolution(q) == pytest.approx(0.0015, rel=1e-6)


@pytest.fixture(scope="module")
def platform_turned():
    """A platform pitching 4 deg at 0.6 Hz about a point 4 m away, no foot_velocity.csv (the position observed
    through the surface twist: the command line's start has the wide position prior), the truth 88 deg and
    4.3 m from the start."""
    return simulate(SimConfig(scenario="platform", duration_s=14.0, seed=1, heading_deg=88.0,
                              foot_velocity_csv=False))[0]


def test_the_heading_search_finds_the_heading_and_the_filter_converges_as_from_the_truth(platform_turned):
    """Measured (30 s, seed 1): velocity RMSE after 10 s 0.22 m/s from the plain start, 0.0257 after the search
    (kept 90 deg, the truth 86 deg), 0.0252 from the truth."""
    from drs_smoother.heading_search import needs_heading_search, search_heading, turned_start
    from drs_smoother.initial import KNOWN_STD
    from drs_smoother.lie import quat_wxyz_to_rotation
    log = platform_turned
    view = _estimation_view(log)
    cfg = FilterConfig(estimate_bias=False, **QUIET)
    assert needs_heading_search(view, cfg)
    found = search_heading(view, cfg, False)
    R0 = quat_wxyz_to_rotation(log.groundtruth.quat_world_base_wxyz[0])
    true_yaw = np.arctan2(R0[1, 0], R0[0, 0])
    assert abs(np.angle(np.exp(1j * (found.yaw_rad - true_yaw)))) < np.radians(22.5), found
    searched = _errors_after(log, run_filter(view, cfg, turned_start(view, cfg, False, found.yaw_rad)).estimate(),
                             8.0)
    plain = _errors_after(log, run_filter(view, cfg).estimate(), 8.0)
    from drs_smoother.inekf.config import prior_covariance
    from drs_smoother.inekf.config import InitialState
    c = replace(cfg, init_std={**cfg.init_std, **KNOWN_STD})
    truth = InitialState(R0[None], log.groundtruth.v_world_base[:1], log.groundtruth.p_world_base[:1],
                         prior_covariance(c, R0, False, log.groundtruth.v_world_base[0],
                                          log.groundtruth.p_world_base[0])[None])
    best = _errors_after(log, run_filter(view, cfg, truth).estimate(), 8.0)
    assert searched["v"] < 1.3 * best["v"] and searched["yaw"] < 2.0, (searched, best)
    assert plain["v"] > 3 * searched["v"], (plain, searched)       # what the search is for


def test_the_filter_command_says_the_heading_search(platform_turned, tmp_path, capsys):
    from drs_smoother.logs import write_log
    folder = write_log(platform_turned, tmp_path / "log")
    assert main(["filter", str(folder), "-o", str(tmp_path / "e.csv"), "--no-bias"]) == 0
    err = capsys.readouterr().err
    assert "heading unknown and the position observed: 8 heading hypotheses 45 deg apart over the first 3 s" in err


def test_log_until_keeps_the_rows_up_to_its_time():
    from drs_smoother.heading_search import log_until
    log = simulate(SimConfig(scenario="flat", duration_s=2.0, seed=1))[0]
    head = log_until(log, 1.0)
    for name in ("imu", "contacts", "joints", "surface"):
        a, b = getattr(log, name), getattr(head, name)
        assert b.t[-1] <= 1.0 and len(b.t) == int(np.sum(a.t <= 1.0)), name
    assert np.array_equal(head.joints.q, log.joints.q[:len(head.joints.t)]) and head.groundtruth is log.groundtruth


def _camera_case(scenario: str, seed: int):
    """A camera log as a user has it (the IMU mounted rotated and offset, streams with clock jitter, the truth
    120 deg from the command line's start, no foot_velocity.csv): base poses from the truth with their stated
    noise (truth_camera_poses; rendering the frames is tests/test_vision.py's)."""
    from filter_helpers import truth_camera_poses
    log = simulate(SimConfig(scenario=scenario, duration_s=16.0, seed=seed, heading_deg=120.0, foot_velocity_csv=False,
                             imu_mount=(30.0, -20.0, 45.0, 0.05, 0.02, 0.1), sensors=SensorConfig(jitter_s=1e-3)))[0]
    view = replace(_estimation_view(log), camera_pose=truth_camera_poses(log, rot_std=0.001, pos_std=0.003, seed=seed))
    return log, view


def _surface_position_rms(log, est, settle_s: float) -> float:
    """RMS (m) after settle_s of the base's position error in the surface's frame (what the camera observes)."""
    from drs_smoother.inekf.inputs import surface_at
    truth, s = groundtruth_at(log.groundtruth, est.t), surface_at(log, est.t)
    err = np.einsum("nji,nj->ni", s.R, est.p_world_base - truth.p)
    k = est.t >= est.t[0] + settle_s
    return float(np.sqrt(np.mean(np.sum(err[k] ** 2, axis=1))))


@pytest.mark.parametrize("scenario,seed", [("deck", 1), ("platform", 2)])
def test_with_a_camera_the_batch_smoother_does_not_lose_to_the_filter(scenario, seed):
    """The command line's pipeline from its own start (heading search, bias choice): the batch smoother's velocity,
    tilt and surface position after 8 s at most the filter's, and both keep the bias-free model on a bias-free log.
    (Before: the smoothers' start had no heading search and their foot motion held the surface's twist and
    foot_velocity.csv's samples, 17 ms late at 30 Hz.)"""
    from drs_smoother.heading_search import searched_start
    from drs_smoother.inekf.config import default_initial_state
    from drs_smoother.smoother.batch import smooth_batch
    from drs_smoother.smoother.graph import SmootherConfig
    log, view = _camera_case(scenario, seed)
    cfg = FilterConfig(cov_every=10 ** 9, std_every=1)
    init, found = searched_start(view, cfg)
    assert found is not None
    front = choose_bias_model(view, cfg, init)
    init_s = init or default_initial_state(view, cfg, False)
    back = choose_bias_model(view, replace(cfg, std_every=10 ** 9), init_s)
    assert not front.estimate_bias and not back.estimate_bias
    sm = smooth_batch(back.log, SmootherConfig(filter=back.config), back.init, covariances=False)
    f_est, s_est = front.result.estimate(), sm.estimate()
    f, s = _errors_after(log, f_est, 8.0), _errors_after(log, s_est, 8.0)
    pf, ps = _surface_position_rms(log, f_est, 8.0), _surface_position_rms(log, s_est, 8.0)
    assert s["v"] <= f["v"] and s["tilt"] <= f["tilt"] and ps <= pf, (s, f, ps, pf)


def test_on_a_fast_platform_with_foot_velocity_the_batch_smoother_does_not_lose_to_the_filter():
    """foot_velocity.csv at 30 Hz on a platform pitching 4 deg at 0.6 Hz about a point 4 m away (the surface under
    the foot moves at up to 1 m/s): the smoother's foot motion carries each sample with the surface's motion, as
    the filter's v~d does. Measured (30 s, after 10 s, from the truth): filter 0.029 m/s, batch 0.020 (it was 0.120
    with the samples held: its velocity 13 ms late)."""
    from drs_smoother.smoother.batch import smooth_batch
    from drs_smoother.smoother.graph import SmootherConfig
    log = simulate(SimConfig(scenario="platform", duration_s=16.0, seed=2))[0]
    view = _estimation_view(log)
    cfg = FilterConfig(estimate_bias=False, **QUIET)
    f = _errors_after(log, run_filter(view, cfg).estimate(), 8.0)
    s = _errors_after(log, smooth_batch(view, SmootherConfig(filter=cfg), covariances=False).estimate(), 8.0)
    assert s["v"] <= f["v"] and s["tilt"] <= f["tilt"], (s, f)
