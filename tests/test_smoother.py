"""The batch factor-graph smoother against the filter on the seed's experiment."""
import gtsam
import numpy as np
import pytest
from scipy.stats import chi2

from drs_smoother.evaluation import euler_zyx, groundtruth_at
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.smoother.batch import smooth_batch, smoother_estimate
from drs_smoother.smoother.graph import SmootherConfig, navstate_covariance
from filter_helpers import errors, rms, seed_initial_state
from helpers import numerical_jacobian


@pytest.fixture(scope="module")
def log30():
    return simulate(SimConfig(scenario="rocking-treadmill", duration_s=30.0, seed=1))[0]


@pytest.fixture(scope="module")
def smoothed(log30):
    cfg = SmootherConfig()
    return log30, smooth_batch(log30, cfg, seed_initial_state(log30, cfg.filter))


def _keyframe_errors(log, res):
    """|dv| (m/s) and roll, pitch, yaw errors (deg) of a smoother result at its keyframes."""
    truth = groundtruth_at(log.groundtruth, res.t)
    rpy = np.degrees(euler_zyx(np.swapaxes(truth.R, -1, -2) @ res.R))
    return np.linalg.norm(res.v - truth.v, axis=1), rpy


def test_batch_smoother_beats_the_filter_over_the_whole_log(smoothed):
    log, res = smoothed
    dv, rpy = _keyframe_errors(log, res)
    _, dv_f, rpy_f = errors(log, res.front)
    assert rms(dv) < rms(dv_f)
    for axis in range(3):
        assert rms(rpy[:, axis]) < rms(rpy_f[:, axis])
    assert rms(rpy[:, 2]) < 1.0                      # no convergence transient
    assert res.stats["switch"] > 50 and res.stats["orientation"] > 1000


def test_batch_smoother_covariance_is_honest(smoothed):
    log, res = smoothed
    truth = groundtruth_at(log.groundtruth, res.t)
    nees = np.empty(len(res.t))
    for k in range(len(res.t)):
        est = gtsam.NavState(gtsam.Rot3(res.R[k]), res.p[k], res.v[k])
        true = gtsam.NavState(gtsam.Rot3(truth.R[k]), truth.p[k], truth.v[k])
        e = true.localCoordinates(est)
        nees[k] = e @ np.linalg.solve(res.cov_nav[k], e)
    assert 0.5 * 9 < nees.mean() < 1.5 * 9, nees.mean()
    assert np.mean(nees < chi2.ppf(0.95, 9)) > 0.9


def test_smoother_estimate_has_std_columns(smoothed, tmp_path):
    _, res = smoothed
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


def test_fixed_lag_lies_between_the_filter_and_the_batch_smoother(smoothed):
    """Online (1 s lag) RMSE over the whole log and after the filter's settling time (5 s):
    below the InEKF's, above the batch smoother's (which also uses the future)."""
    from drs_smoother.smoother.fixed_lag import smooth_fixed_lag
    log, batch = smoothed
    cfg = SmootherConfig()
    online = smooth_fixed_lag(log, cfg, 1.0, seed_initial_state(log, cfg.filter), covariances=False)
    assert np.array_equal(online.t, batch.t)
    dv_o, rpy_o = _keyframe_errors(log, online)
    dv_b, rpy_b = _keyframe_errors(log, batch)
    t_f, dv_f, rpy_f = errors(log, online.front)
    for t_from in (0.0, 5.0):
        k, i = online.t >= t_from, t_f >= t_from
        assert rms(dv_b[k]) < rms(dv_o[k]) < rms(dv_f[i]), t_from
        for axis in range(3):
            assert rms(rpy_b[k, axis]) < rms(rpy_o[k, axis]) < rms(rpy_f[i, axis]), (t_from, axis)
    assert online.stats["kinematics_readings"] > 9 * online.stats["kinematics"]   # the windows are used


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


def test_gauss_newton_halves_steps_that_increase_the_error():
    """A cubic residual e = x^3 - 1 from x = 0.2: the full Gauss-Newton step overshoots, the halved one
    does not; the optimum x = 1 is reached (the step-halving path, gtsam's own LM as the reference)."""
    from drs_smoother.smoother.batch import gauss_newton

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
    out, info = gauss_newton(graph, values, 50, 1e-10)
    assert info["converged"] and abs(out.atVector(0)[0] - 1.0) < 1e-8
    lm = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    assert abs(lm.atVector(0)[0] - out.atVector(0)[0]) < 1e-6
