"""The batch factor-graph smoother against the filter on the seed's experiment."""
import gtsam
import numpy as np
import pytest
from scipy.stats import chi2

from drs_smoother.evaluation import euler_zyx, groundtruth_at
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.smoother.batch import smooth_batch, smoother_estimate
from drs_smoother.smoother.graph import SmootherConfig, navstate_covariance
from conftest import SEEDS
from filter_helpers import errors, rms, seed_initial_state
from helpers import numerical_jacobian


def _keyframe_errors(log, res):
    """|dv| (m/s) and roll, pitch, yaw errors (deg) of a smoother result at its keyframes."""
    truth = groundtruth_at(log.groundtruth, res.t)
    rpy = np.degrees(euler_zyx(np.swapaxes(truth.R, -1, -2) @ res.R))
    return np.linalg.norm(res.v - truth.v, axis=1), rpy


def _whole_log(dv, rpy):
    """RMS over the whole log of |dv|, roll, pitch, yaw."""
    return np.array([rms(dv)] + [rms(rpy[:, a]) for a in range(3)])


def test_batch_smoother_beats_the_filter_over_the_whole_log(seed_runs):
    """Whole-log RMS of v, roll, pitch, yaw, batch over filter, per seed: 0.33-0.38, 0.25-0.31,
    0.23-0.26, 0.08-0.21 measured over seeds 1-3 (bounds ~1.5x); the batch smoother's own figures
    (RMS over seeds 0.0175 m/s, 0.042, 0.051, 0.45 deg) bounded at ~1.5x."""
    own = []
    for seed in SEEDS:
        log, res = seed_runs.log(seed), seed_runs.batch(seed)
        batch = _whole_log(*_keyframe_errors(log, res))
        _, dv_f, rpy_f = errors(log, res.front)
        ratio = batch / _whole_log(dv_f, rpy_f)
        assert np.all(ratio < [0.55, 0.45, 0.4, 0.35]), (seed, ratio)
        own.append(batch)
        assert res.stats["switch"] > 25 and res.stats["orientation"] > 500 and res.stats["converged"]
    pooled = np.sqrt(np.mean(np.square(own), axis=0))
    assert np.all(pooled < [0.026, 0.063, 0.076, 0.68]), pooled


def test_batch_smoother_covariance_is_honest(seed_runs):
    for seed in SEEDS:
        log, res = seed_runs.log(seed), seed_runs.batch(seed)
        truth = groundtruth_at(log.groundtruth, res.t)
        nees = np.empty(len(res.t))
        for k in range(len(res.t)):
            est = gtsam.NavState(gtsam.Rot3(res.R[k]), res.p[k], res.v[k])
            true = gtsam.NavState(gtsam.Rot3(truth.R[k]), truth.p[k], truth.v[k])
            e = true.localCoordinates(est)
            nees[k] = e @ np.linalg.solve(res.cov_nav[k], e)
        assert 0.5 * 9 < nees.mean() < 1.5 * 9, (seed, nees.mean())
        assert np.mean(nees < chi2.ppf(0.95, 9)) > 0.9


def test_smoother_estimate_has_std_columns(seed_runs):
    res = seed_runs.batch(1)
    est = smoother_estimate(res)
    assert est.std is not None and np.all(np.isfinite(est.std["rz"])) and len(est.t) == len(res.t)


def test_navstate_covariance_mapping():
    """Body NavState tangent covariance from a right-invariant one, against sampling the map."""
    rng = np.random.default_rng(2)
    from drs_smoother.lie import sek3_exp, sek3_make, sek3_split, so3_exp
    R, v, p = so3_exp(rng.normal(size=3)), rng.normal(size=3), rng.normal(size=3)
    X = sek3_make(R, np.stack([v, p]))
    nav = gtsam.NavState(gtsam.Rot3(R), p, v)

    def body_of_xi(xi):
        Rx, cols = sek3_split(sek3_exp(xi) @ X)
        return nav.localCoordinates(gtsam.NavState(gtsam.Rot3(Rx), cols[1], cols[0]))

    J = numerical_jacobian(body_of_xi, np.zeros(9))
    P = np.diag(rng.uniform(0.01, 0.1, 9))
    np.testing.assert_allclose(navstate_covariance(R, v, p, P), J @ P @ J.T, atol=1e-8)


def test_fixed_lag_output_is_the_online_estimate(tmp_path):
    """Keyframes older than the inputs' look-ahead are identical whether or not the log goes on."""
    from dataclasses import fields
    from dataclasses import replace as dc_replace

    from drs_smoother.smoother.fixed_lag import smooth_fixed_lag
    log = simulate(SimConfig(duration_s=4.0, seed=3))[0]
    cut = 3.0

    def head(s):
        k = s.t <= cut
        vals = [getattr(s, f.name) for f in fields(s)]
        return type(s)(*[x[k] if isinstance(x, np.ndarray) and x.shape[:1] == s.t.shape else x for x in vals])

    short = dc_replace(log, imu=head(log.imu), joints=head(log.joints), contacts=head(log.contacts),
                       surface=head(log.surface), foot_velocity=head(log.foot_velocity),
                       groundtruth=head(log.groundtruth), groundtruth_feet=head(log.groundtruth_feet))
    cfg = SmootherConfig()
    full = smooth_fixed_lag(log, cfg, 0.5, seed_initial_state(log, cfg.filter), covariances=False)
    part = smooth_fixed_lag(short, cfg, 0.5, seed_initial_state(log, cfg.filter), covariances=False)
    old = part.t <= cut - 0.25
    assert old.sum() > 100
    # (1e-5, not 0: noise densities use the median sample rate of the whole stream)
    np.testing.assert_allclose(part.R[old], full.R[: len(part.t)][old], atol=1e-5)
    np.testing.assert_allclose(part.v[old], full.v[: len(part.t)][old], atol=1e-5)
    assert full.stats["update_p99_s"] > 0 and len(full.t) == full.stats["keyframes"]
    # and it estimates: velocity and tilt errors after the transient are small
    truth = groundtruth_at(log.groundtruth, full.t)
    late = full.t > 2.0
    assert rms(np.linalg.norm(full.v - truth.v, axis=1)[late]) < 0.06


def test_fixed_lag_lies_between_the_filter_and_the_batch_smoother(seed_runs):
    """Online (1 s lag) against the InEKF and the batch smoother (which also uses the future), per seed
    (seeds 1, 2). Measured (iSAM2), fixed-lag over filter: v whole log 1.03/0.97 and after 5 s 0.98/1.00,
    yaw whole log 1.06/0.94, roll 0.47/0.45, pitch 0.52/0.36; batch over fixed-lag, v whole log 0.34/0.40."""
    for seed in (1, 2):
        log, online, batch = seed_runs.log(seed), seed_runs.fixed_lag(seed), seed_runs.batch(seed)
        assert np.array_equal(online.t, batch.t)
        dv_o, rpy_o = _keyframe_errors(log, online)
        t_f, dv_f, rpy_f = errors(log, online.front)
        fl, filt = _whole_log(dv_o, rpy_o), _whole_log(dv_f, rpy_f)
        ratio = fl / filt
        assert np.all(ratio < [1.1, 0.7, 0.8, 1.1]), (seed, ratio)
        assert rms(dv_o[online.t >= 5]) < 1.1 * rms(dv_f[t_f >= 5])
        assert _whole_log(*_keyframe_errors(log, batch))[0] < 0.55 * fl[0]
        assert online.stats["kinematics_readings"] > 9 * online.stats["kinematics"]   # the windows are used


def test_lagged_fixed_lag_output_is_near_the_batch_smoother(seed_runs):
    """Each keyframe as it leaves the 1 s window against the batch smoother over the whole log (seeds 1,
    2; rocking treadmill). Measured, lagged over batch: v 0.99/0.99, yaw 0.91/0.83. (On a ship-deck log
    the lagged yaw is 2-4x the batch smoother's: an open target.)"""
    for seed in (1, 2):
        log, lagged, batch = seed_runs.log(seed), seed_runs.fixed_lag(seed, "lagged"), seed_runs.batch(seed)
        assert np.array_equal(lagged.t, batch.t) and lagged.stats["estimates"] == "lagged"
        lag_err = _whole_log(*_keyframe_errors(log, lagged))
        batch_err = _whole_log(*_keyframe_errors(log, batch))
        assert lag_err[0] < 1.3 * batch_err[0] and lag_err[3] < 1.3 * batch_err[3], (seed, lag_err, batch_err)
        online = seed_runs.fixed_lag(seed)
        assert lag_err[0] < _whole_log(*_keyframe_errors(log, online))[0]     # smoothed: better than online


def test_newest_covariance_matches_gtsam_marginals():
    from drs_smoother.smoother.fixed_lag import newest_covariance
    rng = np.random.default_rng(5)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    x = [gtsam.symbol("x", k) for k in range(6)]
    for k in x:
        values.insert(k, gtsam.NavState(gtsam.Rot3.Expmap(rng.normal(size=3)), rng.normal(size=3), rng.normal(size=3)))
    graph.add(gtsam.PriorFactorNavState(x[0], values.atNavState(x[0]), gtsam.noiseModel.Isotropic.Sigma(9, 0.1)))
    for a, b in zip(x[:-1], x[1:]):
        graph.add(gtsam.BetweenFactorNavState(a, b, gtsam.NavState(),
                                              gtsam.noiseModel.Diagonal.Sigmas(rng.uniform(0.05, 0.2, 9))))
    for key in (x[-1], x[2]):
        np.testing.assert_allclose(newest_covariance(graph, values, key),
                                   gtsam.Marginals(graph, values).marginalCovariance(key), atol=1e-12)


def test_smoothers_with_a_loose_position_prior():
    """A 0.3 m initial position error with its prior (the study's): GTSAM's Cholesky of the
    fixed-lag window's J^T J used to fail as 'indeterminate'; QR elimination does not."""
    from drs_smoother.smoother.fixed_lag import smooth_fixed_lag
    from drs_smoother.study import InitialErrorSpec, StudyConfig, initial_states
    log = simulate(SimConfig(duration_s=4.0, seed=0))[0]
    init = initial_states(log, StudyConfig(duration_s=4.0, trials=1, errors=InitialErrorSpec(yaw_deg=10)))
    for res in (smooth_fixed_lag(log, SmootherConfig(), 1.0, init, covariances=False),
                smooth_batch(log, SmootherConfig(), init, covariances=False)):
        truth = groundtruth_at(log.groundtruth, res.t)
        assert rms(np.linalg.norm(res.v - truth.v, axis=1)[res.t > 2.0]) < 0.1


def test_levenberg_marquardt_damps_steps_that_increase_the_error():
    """A cubic residual e = x^3 - 1 from x = 0.2: the full Gauss-Newton step overshoots, the damped one
    does not; the optimum x = 1 is reached (gtsam's own LM as the reference)."""
    from drs_smoother.smoother.batch import levenberg_marquardt

    def error(this, values, jacobians):
        x = values.atVector(0)[0]
        if jacobians is not None:
            jacobians[0] = np.array([[3 * x * x]])
        return np.array([x ** 3 - 1.0])

    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(1), [0], error))
    values = gtsam.Values()
    values.insert(0, np.array([0.2]))
    lin = graph.linearize(values)
    full = values.retract(lin.optimize())
    assert graph.error(full) > graph.error(values)            # the full step makes it worse
    out, info = levenberg_marquardt(graph, values, 50, 1e-12)
    assert info["converged"] and abs(out.atVector(0)[0] - 1.0) < 1e-6
    lm = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    assert abs(lm.atVector(0)[0] - out.atVector(0)[0]) < 1e-6


def test_batch_converges_on_the_test_logs_within_15_iterations(seed_runs):
    for seed in (1, 2, 3):
        s = seed_runs.batch(seed).stats
        assert s["method"] == "Levenberg-Marquardt" and s["converged"] and s["iterations"] <= 15, (seed, s)
        assert s["final_error"] < s["initial_error"]


def test_batch_converges_on_gtsams_staircase_with_an_offset_imu(tmp_path):
    """GTSAM's staircase as `import gtsam-legged --body-p-imu 0.30,0,0.15` writes it (default noise),
    smoothed with every contact as a column: plain Gauss-Newton stopped at its 30-iteration cap."""
    from drs_smoother.crosscheck import staircase_source
    from drs_smoother.importers.gtsam_legged import import_gtsam_legged
    from drs_smoother.inekf import FilterConfig
    from drs_smoother.logs import read_log
    import_gtsam_legged(staircase_source(), tmp_path / "stair", np.eye(3), np.array([0.30, 0.0, 0.15]))
    res = smooth_batch(read_log(tmp_path / "stair"),
                       SmootherConfig(filter=FilterConfig(variant="static-contact", contacts="all")), covariances=False)
    assert res.stats["converged"] and res.stats["iterations"] <= 15, res.stats["iterations"]
