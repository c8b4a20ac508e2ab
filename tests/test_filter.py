"""The seed's claims on simulated logs (rocking treadmill, paper-like noise, large initial errors)."""
import numpy as np
import pytest

from drs_smoother.evaluation import chi2_band, groundtruth_at, nees, right_invariant_error
from drs_smoother.inekf import FilterConfig, InitialState, run_filter
from drs_smoother.inekf.filter import prior_covariance
from drs_smoother.lie import quat_wxyz_to_rotation, sek3_exp, sek3_make, sek3_split
from drs_smoother.sim import SimConfig, simulate
from conftest import SEEDS
from filter_helpers import errors, rms, run_seed_case, seed_initial_state


def pooled(per_seed):
    """RMS over seeds of per-seed RMS figures."""
    return float(np.sqrt(np.mean(np.square(per_seed))))


def test_proposed_converges_in_velocity_roll_pitch_and_yaw(seed_runs):
    """Bounds at ~1.5x the figures measured over seeds 1-3 (15 s logs, December 2026):
    v after 5 s 0.029 m/s, roll 0.057 and pitch 0.069 deg after 5 s, yaw after 10 s 0.38 deg."""
    figs = []
    for seed in SEEDS:
        t, dv, rpy = errors(seed_runs.log(seed), seed_runs.filter(seed))
        after5, after10 = t >= 5.0, t >= 10.0
        figs.append((rms(dv[after5]), rms(rpy[after5, 0]), rms(rpy[after5, 1]), rms(rpy[after10, 2])))
        assert abs(rpy[0, 2]) > 25.0          # it really started 30 deg off
    v, roll, pitch, yaw = (pooled(f) for f in zip(*figs))
    assert v < 0.043 and roll < 0.085 and pitch < 0.10 and yaw < 0.57, (v, roll, pitch, yaw)


def test_innovations_are_consistent_with_their_covariance(seed_runs):
    """NIS per dimension of the position and orientation updates: 0.88-0.89 measured over seeds 1-3."""
    for seed in SEEDS:
        nis = seed_runs.filter(seed).stats.nis_per_dof
        assert 0.8 < nis < 1.0, (seed, nis)


def test_static_contact_keeps_its_yaw_error(seed_runs):
    """Hartley's filter (v~d = 0) on the running belt: yaw stays 30 deg off (measured drift < 1 deg),
    and the velocity is wrong by about the belt speed, 0.4 m/s (0.41-0.42 m/s measured)."""
    v = []
    for seed in SEEDS:
        t, dv, rpy = errors(seed_runs.log(seed), seed_runs.filter(seed, "static-contact"))
        assert abs(rpy[-1, 2] - rpy[0, 2]) < 5.0, f"yaw moved from {rpy[0, 2]:.1f} to {rpy[-1, 2]:.1f} deg"
        assert rms(rpy[t >= 10, 2]) > 25.0
        v.append(rms(dv[t >= 5]))
    assert 0.37 < pooled(v) < 0.46, v


def test_proposed_cannot_recover_yaw_on_a_flat_floor():
    """On a level static floor yaw is unobservable: once the tilt has converged the yaw error stays where
    it is (it moves by at most 0.56 deg after 5 s, measured over seeds 1-3) and its std stays large."""
    for seed in (1, 2):
        log = simulate(SimConfig(scenario="flat", duration_s=12.0, seed=seed))[0]
        res = run_seed_case(log, "proposed")
        t, dv, rpy = errors(log, res)
        k = np.searchsorted(t, 5.0)
        assert abs(rpy[k, 2]) > 25.0 and np.abs(rpy[k:, 2] - rpy[k, 2]).max() < 1.0, rpy[k:, 2]
        # the filter knows it: its yaw std stays near the prior's (34.4 -> 30.6 deg measured)
        assert np.degrees(res.std_world[0, -1, 2]) > 0.8 * np.degrees(res.std_world[0, 0, 2]) > 25.0
        # the tilt (gravity direction in the base frame) and the body-frame velocity still converge
        # (0.08-0.10 deg and 0.026-0.030 m/s measured); world-frame velocity and body-frame roll/pitch
        # errors carry the yaw error
        truth = groundtruth_at(log.groundtruth, res.t)
        up_est, up_true = res.R[0][:, 2, :], truth.R[:, 2, :]     # R^T e_z
        tilt_deg = np.degrees(np.arccos(np.clip(np.sum(up_est * up_true, axis=1), -1, 1)))
        assert rms(tilt_deg[t >= 5]) < 0.15
        v_body_est = np.einsum("nji,nj->ni", res.R[0], res.v[0])
        v_body_true = np.einsum("nji,nj->ni", truth.R, truth.v)
        assert rms(np.linalg.norm(v_body_est - v_body_true, axis=1)[t >= 5]) < 0.045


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


def test_nees_over_12_independent_trials_is_inside_the_chi2_band():
    """Initial errors drawn from P0 and independent sensor noise per trial: time-averaged ANEES in band."""
    rng = np.random.default_rng(5)
    cfg = FilterConfig(cov_every=25)
    trials = 12                  # 4 s logs: time-averaged ANEES 9.60 measured, max over time 11.56
    nees_t = []
    for k in range(trials):
        log = simulate(SimConfig(duration_s=4.0, seed=100 + k))[0]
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
    # and no time is overconfident
    assert np.max(anees) < 1.5 * hi


def test_imu_biases_are_estimated_when_the_log_has_them():
    from dataclasses import replace as dc_replace
    from drs_smoother.sim.sensors import SensorConfig
    sens = dc_replace(SensorConfig(), gyro_bias=1e-4, accel_bias=1e-3, initial_gyro_bias=0.005,
                      initial_accel_bias=0.05)
    log, extra = simulate(SimConfig(duration_s=25.0, seed=4, sensors=sens))
    _, t_b, bias_true = extra["groundtruth_bias.csv"]
    with_bias = run_filter(log, FilterConfig(), seed_initial_state(log, FilterConfig(), with_bias=True))
    assert with_bias.bias is not None          # on by default: metadata has bias noise
    # bounds at ~1.5x the figures measured (seed 4): v 0.029 m/s and roll/pitch 0.064/0.073 deg after
    # 5 s, yaw 0.45 deg after 10 s; bias errors after 15 s 5.4e-4 rad/s (gyro), 6.6e-3 m/s^2 (accel)
    t, dv, rpy = errors(log, with_bias)
    assert rms(dv[t >= 5]) < 0.043 and rms(rpy[t >= 5, 0]) < 0.1 and rms(rpy[t >= 5, 1]) < 0.11
    assert rms(rpy[t >= 10, 2]) < 0.7
    late = t >= 15
    assert np.abs(with_bias.bias[0, late, :3] - bias_true[late, :3]).mean() < 8e-4   # rad/s
    assert np.abs(with_bias.bias[0, late, 3:] - bias_true[late, 3:]).mean() < 0.01   # m/s^2
    without = run_filter(log, FilterConfig(estimate_bias=False), seed_initial_state(log, FilterConfig()))
    t, _, rpy_nb = errors(log, without)
    assert rms(rpy_nb[t >= 10, 2]) > 4 * rms(rpy[t >= 10, 2])      # 3.1 vs 0.45 deg measured
