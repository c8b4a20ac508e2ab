"""The seed's claims on simulated logs (rocking treadmill, paper-like noise, large initial errors)."""
import numpy as np
import pytest

from drs_smoother.evaluation import chi2_band, groundtruth_at, nees, right_invariant_error
from drs_smoother.inekf import FilterConfig, InitialState, run_filter
from drs_smoother.inekf.filter import prior_covariance
from drs_smoother.lie import quat_wxyz_to_rotation, sek3_exp, sek3_make, sek3_split
from drs_smoother.sim import SimConfig, simulate
from filter_helpers import errors, rms, run_seed_case, seed_initial_state


@pytest.fixture(scope="module")
def rocking():
    return simulate(SimConfig(scenario="rocking-treadmill", duration_s=30.0, seed=1))[0]


@pytest.fixture(scope="module")
def rocking_results(rocking):
    return {v: run_seed_case(rocking, v) for v in ("proposed", "static-contact")}


def test_proposed_converges_in_velocity_roll_pitch_and_yaw(rocking, rocking_results):
    t, dv, rpy = errors(rocking, rocking_results["proposed"])
    after5, after10 = t >= 5.0, t >= 10.0
    assert rms(dv[after5]) < 0.05
    assert rms(rpy[after5, 0]) < 0.5 and rms(rpy[after5, 1]) < 0.5
    assert rms(rpy[after10, 2]) < 2.0
    assert abs(rpy[0, 2]) > 25.0          # it really started 30 deg off


def test_static_contact_keeps_its_yaw_error(rocking, rocking_results):
    t, _, rpy = errors(rocking, rocking_results["static-contact"])
    assert abs(rpy[-1, 2] - rpy[0, 2]) < 3.0, f"yaw moved from {rpy[0, 2]:.1f} to {rpy[-1, 2]:.1f} deg"
    assert rms(rpy[t >= 10, 2]) > 25.0


def test_proposed_cannot_recover_yaw_on_a_flat_floor():
    log = simulate(SimConfig(scenario="flat", duration_s=20.0, seed=1))[0]
    res = run_seed_case(log, "proposed")
    t, dv, rpy = errors(log, res)
    # yaw stays wrong, and the filter knows it: its yaw std stays large
    assert abs(rpy[-1, 2]) > 15.0 and rms(rpy[t >= 10, 2]) > 15.0
    assert np.degrees(res.std_world[0, -1, 2]) > 15.0
    # the tilt (gravity direction in the base frame) and the body-frame velocity still
    # converge; world-frame velocity and body-frame roll/pitch errors carry the yaw error
    truth = groundtruth_at(log.groundtruth, res.t)
    up_est, up_true = res.R[0][:, 2, :], truth.R[:, 2, :]     # R^T e_z
    tilt_deg = np.degrees(np.arccos(np.clip(np.sum(up_est * up_true, axis=1), -1, 1)))
    assert rms(tilt_deg[t >= 5]) < 0.5
    v_body_est = np.einsum("nji,nj->ni", res.R[0], res.v[0])
    v_body_true = np.einsum("nji,nj->ni", truth.R, truth.v)
    assert rms(np.linalg.norm(v_body_est - v_body_true, axis=1)[t >= 5]) < 0.05


def test_batched_trials_equal_single_runs():
    log = simulate(SimConfig(duration_s=2.0, seed=3))[0]
    cfg = FilterConfig()
    one = seed_initial_state(log, cfg)
    rng = np.random.default_rng(1)
    R = np.concatenate([one.R] * 3) @ sek3_exp(np.pad(rng.normal(0, 0.1, (3, 3)), ((0, 0), (0, 3))))[:, :3, :3]
    v = one.v + rng.normal(0, 0.2, (3, 3))
    init = InitialState(R, v, np.repeat(one.p, 3, 0), np.repeat(one.P0, 3, 0))
    batch = run_filter(log, cfg, init)
    for m in range(3):
        single = run_filter(log, cfg, InitialState(R[m:m + 1], v[m:m + 1], one.p, one.P0))
        np.testing.assert_allclose(batch.R[m], single.R[0], atol=1e-12)
        np.testing.assert_allclose(batch.v[m], single.v[0], atol=1e-12)
        np.testing.assert_allclose(batch.P_xi[m], single.P_xi[0], atol=1e-12)


def test_nees_over_20_independent_trials_is_inside_the_chi2_band():
    """Initial errors drawn from P0 and independent sensor noise per trial: time-averaged ANEES in band."""
    rng = np.random.default_rng(5)
    cfg = FilterConfig(cov_every=25)
    trials = 20
    nees_t = []
    for k in range(trials):
        log = simulate(SimConfig(duration_s=6.0, seed=100 + k))[0]
        gt = log.groundtruth
        R0 = quat_wxyz_to_rotation(gt.quat_world_base_wxyz[0])
        P0 = prior_covariance(cfg, R0, False, gt.v_world_base[0], gt.p_world_base[0])
        xi = rng.multivariate_normal(np.zeros(9), P0)
        X0 = sek3_exp(xi) @ sek3_make(R0, np.stack([gt.v_world_base[0], gt.p_world_base[0]]))
        R, cols = sek3_split(X0)
        res = run_filter(log, cfg, InitialState(R[None], cols[0][None], cols[1][None], P0[None]))
        truth = groundtruth_at(gt, res.t_cov)
        idx = np.searchsorted(res.t, res.t_cov)
        e = right_invariant_error(res.R[0, idx], res.v[0, idx], res.p[0, idx], truth)
        nees_t.append(nees(e, res.P_xi[0][:, :9, :9]))
    anees = np.mean(nees_t, axis=0)
    lo, hi = chi2_band(9, trials)
    assert lo < anees.mean() < hi, f"time-averaged ANEES {anees.mean():.2f} outside [{lo:.2f}, {hi:.2f}]"
    # and no time is grossly overconfident
    assert np.max(anees) < 2 * hi


def test_imu_biases_are_estimated_when_the_log_has_them():
    from dataclasses import replace as dc_replace
    from drs_smoother.sim.sensors import SensorConfig
    sens = dc_replace(SensorConfig(), gyro_bias=1e-4, accel_bias=1e-3, initial_gyro_bias=0.005,
                      initial_accel_bias=0.05)
    log, extra = simulate(SimConfig(duration_s=25.0, seed=4, sensors=sens))
    _, t_b, bias_true = extra["groundtruth_bias.csv"]
    with_bias = run_filter(log, FilterConfig(), seed_initial_state(log, FilterConfig(), with_bias=True))
    assert with_bias.bias is not None          # on by default: metadata has bias noise
    t, dv, rpy = errors(log, with_bias)
    assert rms(dv[t >= 5]) < 0.05 and rms(rpy[t >= 5, :2]) < 0.5 and rms(rpy[t >= 10, 2]) < 2.0
    late = t >= 15
    assert np.abs(with_bias.bias[0, late, :3] - bias_true[late, :3]).mean() < 1e-3   # rad/s
    without = run_filter(log, FilterConfig(estimate_bias=False), seed_initial_state(log, FilterConfig()))
    t, _, rpy_nb = errors(log, without)
    assert rms(rpy_nb[t >= 10, 2]) > 2 * rms(rpy[t >= 10, 2])
