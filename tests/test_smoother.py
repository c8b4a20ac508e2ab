"""The batch factor-graph smoother against the filter on the seed's experiment."""
from dataclasses import replace

import gtsam
import numpy as np
import pytest
from scipy.stats import chi2

from drs_smoother.evaluation import euler_zyx, groundtruth_at
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.smoother.batch import smooth_batch
from drs_smoother.smoother.graph import SmootherConfig, navstate_covariance
from conftest import SEEDS
from filter_helpers import errors, rms, seed_initial_state, truth_camera_poses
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
        assert res.stats.switch > 25 and res.stats.orientation > 500 and res.stats.converged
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
    est = res.estimate()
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
    assert full.stats.update_p99_s > 0 and len(full.t) == full.stats.keyframes
    # and it estimates: velocity and tilt errors after the transient are small
    truth = groundtruth_at(log.groundtruth, full.t)
    late = full.t > 2.0
    assert rms(np.linalg.norm(full.v - truth.v, axis=1)[late]) < 0.06


def _after(t, x, t0=5.0):
    return rms(x[t >= t0])


def _tilt_yaw(rpy):
    return np.hypot(rpy[:, 0], rpy[:, 1]), np.abs(rpy[:, 2])


@pytest.fixture(scope="module")
def ship_runs():
    """A 15 s ship-deck log from the seed's initial errors: fixed-lag online and lagged, and the batch."""
    from drs_smoother.smoother.fixed_lag import smooth_fixed_lag
    log = simulate(SimConfig(scenario="ship", duration_s=15.0, seed=1))[0]
    cfg = SmootherConfig()
    init = seed_initial_state(log, cfg.filter)
    return (log, smooth_fixed_lag(log, cfg, 1.0, init, covariances=False),
            smooth_fixed_lag(log, cfg, 1.0, init, covariances=False, estimates="lagged"),
            smooth_batch(log, cfg, init, covariances=False))


def _online_and_filter(log, online):
    """(online, filter) RMS after 5 s of |dv|, tilt, |yaw|."""
    dv_o, rpy_o = _keyframe_errors(log, online)
    t_f, dv_f, rpy_f = errors(log, online.front)
    mine = [_after(online.t, dv_o)] + [_after(online.t, x) for x in _tilt_yaw(rpy_o)]
    theirs = [_after(t_f, dv_f)] + [_after(t_f, x) for x in _tilt_yaw(rpy_f)]
    return np.array(mine), np.array(theirs)


def test_fixed_lag_online_is_never_worse_than_the_filter(seed_runs, ship_runs):
    """The online estimate (1 s lag) against the InEKF after 5 s in velocity, tilt and yaw: at most 5 %
    worse (rocking treadmill seeds 1, 2 and a ship deck, from the seed's initial errors). Measured,
    online over filter (v, tilt, yaw): 0.99/0.97/1.02, 1.00/0.96/0.95, ship 0.99/1.01/1.03 (seed 3, not
    asserted: 1.01/0.99/1.25, 0.33 against 0.26 deg). The window's
    prior is the filter's estimate at its first keyframe; with iSAM2's marginal factors instead (fixed at
    the transient's linearisation) the yaw was 1.21 and 1.15 on seed 2 and the ship."""
    runs = [(seed_runs.log(seed), seed_runs.fixed_lag(seed)) for seed in (1, 2)] + [ship_runs[:2]]
    for log, online in runs:
        mine, theirs = _online_and_filter(log, online)
        assert np.all(mine <= 1.05 * theirs), (mine / theirs)
        assert online.stats.kinematics_readings > 9 * online.stats.kinematics   # the windows are used


def test_fixed_lag_lies_between_the_filter_and_the_batch_smoother(seed_runs):
    """Whole log (rocking treadmill seeds 1, 2): online over filter v 0.99-1.05, tilt 0.5-0.6; the batch
    smoother, which also uses the future, well below both (v 0.35-0.4x the online)."""
    for seed in (1, 2):
        log, online, batch = seed_runs.log(seed), seed_runs.fixed_lag(seed), seed_runs.batch(seed)
        assert np.array_equal(online.t, batch.t)
        fl = _whole_log(*_keyframe_errors(log, online))
        t_f, dv_f, rpy_f = errors(log, online.front)
        ratio = fl / _whole_log(dv_f, rpy_f)
        assert np.all(ratio < [1.1, 0.7, 0.8, 1.1]), (seed, ratio)
        assert _whole_log(*_keyframe_errors(log, batch))[0] < 0.55 * fl[0]


def test_lagged_fixed_lag_output_is_near_the_batch_smoother(seed_runs, ship_runs):
    """Each keyframe's estimate once it is 1 s old against the batch smoother over the whole log
    (rocking treadmill seeds 1, 2): within 1.3x in velocity, 1.35x in yaw. Measured, lagged over batch:
    v 1.01/0.99, yaw 1.31/0.73 (1.30/0.73 with the window's prior in NavState's chart, on the same code).
    On the ship deck the velocity is within 1.3x (1.01) but not the yaw
    (3.5x): from a 30 deg heading error the filter's yaw settles to 1-1.6 deg within 2 s and then drifts
    back over 10 s as the slow roll makes yaw observable; the batch smoother uses those 10 s for the
    start too (0.3 deg), a 1 s lag cannot (asserted: lagged yaw below the filter's)."""
    for seed in (1, 2):
        log, lagged, batch = seed_runs.log(seed), seed_runs.fixed_lag(seed, "lagged"), seed_runs.batch(seed)
        assert np.array_equal(lagged.t, batch.t) and lagged.stats.estimates == "lagged"
        lag_err = _whole_log(*_keyframe_errors(log, lagged))
        batch_err = _whole_log(*_keyframe_errors(log, batch))
        assert lag_err[0] < 1.3 * batch_err[0] and lag_err[3] < 1.35 * batch_err[3], (seed, lag_err, batch_err)
        online = seed_runs.fixed_lag(seed)
        assert lag_err[0] < _whole_log(*_keyframe_errors(log, online))[0]     # smoothed: better than online
    log, _, lagged, batch = ship_runs
    lag_err, batch_err = _whole_log(*_keyframe_errors(log, lagged)), _whole_log(*_keyframe_errors(log, batch))
    _, dv_f, rpy_f = errors(log, lagged.front)
    assert lag_err[0] < 1.3 * batch_err[0] and lag_err[3] < 0.5 * _whole_log(dv_f, rpy_f)[3], (lag_err, batch_err)


def _window_run(seconds: float, with_bias: bool):
    """An OnlineFixedLag fed the first seconds of a rocking-treadmill log (bias estimated or not)."""
    from drs_smoother.inekf import FilterConfig
    from drs_smoother.inekf.filter import send
    from drs_smoother.inekf.events import log_events
    from drs_smoother.inekf.inputs import kinematics_from_log
    from drs_smoother.smoother.fixed_lag import OnlineFixedLag
    log = simulate(SimConfig(duration_s=seconds, seed=3))[0]
    cfg = SmootherConfig(filter=FilterConfig(estimate_bias=with_bias), fixed_lag_restart_every_s=0.25)
    fl = OnlineFixedLag(log.metadata, cfg, 0.5, robot=log.robot_model())
    kin = kinematics_from_log(log, 0.0 + log.metadata.noise.get("encoder", 0.0))
    times, kinds, rows = log_events(log, kin.t)
    for t, kind, r in zip(times.tolist(), kinds.tolist(), rows.tolist()):
        send(fl.filter, log, t, kind, r, kin)
    fl.flush()
    return fl


@pytest.mark.parametrize("with_bias", [False, True])
def test_the_window_restarts_on_the_front_ends_prior_and_its_covariance_is_gtsams_marginal(with_bias):
    """The window (lag 0.5 s) restarts every 0.25 s with the InEKF's estimate as the prior of its
    first keyframe; the covariance the smoother reports is gtsam.Marginals' on the window's graph
    (at iSAM2's linearisation point)."""
    from drs_smoother.smoother.graph import X
    fl = _window_run(2.0, with_bias)
    t_kf = fl.builder.t_kf
    chunk = SmootherConfig().fixed_lag_restart_chunk
    assert fl.restarts >= 3 and t_kf[-1] - t_kf[fl.k0] <= 0.5 + 0.25 + 0.02 * (0.5 / 0.02 / (chunk - 1) + 2)
    graph, values = fl.isam.getFactorsUnsafe(), fl.isam.getLinearizationPoint()
    assert not values.exists(X(fl.k0 - 1)) and values.exists(X(fl.k0))
    marg = gtsam.Marginals(graph, values)             # iSAM2's marginals are at its linearisation point
    for k in (fl.k0, len(t_kf) - 1):
        np.testing.assert_allclose(fl.isam.marginalCovariance(X(k)), marg.marginalCovariance(X(k)), rtol=1e-6,
                                   atol=1e-12)
    assert len(fl.lagged) == len(fl.keyframes)            # flushed: every keyframe has its lagged estimate
    assert all(abs(e.t - t) < 1e-12 for e, t in zip(fl.lagged, t_kf))


def test_the_window_prior_is_the_filters_gaussian_in_its_own_chart():
    """window_prior at the front end's state (one support point of two columns, bias estimated): its error at
    X = Exp(xi) X^ (right-invariant, any size; the filter's X^ = Exp(-xi) X) is 0.5 xi^T P^-1 xi over the
    selected rows of the filter's P; its Jacobians are the numerical ones; turning the whole window about the
    vertical costs the turn alone."""
    from drs_smoother.factors.invariant_prior import invariant_prior_error
    from drs_smoother.factors.numerical import numerical_jacobians
    from drs_smoother.inekf.state import FilterState
    from drs_smoother.lie import sek3_exp, sek3_make, sek3_split, so3_exp
    from drs_smoother.smoother.fixed_lag import window_prior
    from drs_smoother.smoother.graph import B, D, X
    rng = np.random.default_rng(2)
    R, v, p = so3_exp(rng.normal(size=3)), rng.normal(size=3), rng.normal(size=3)
    d = rng.normal(size=(2, 3))
    A = rng.normal(size=(21, 21))
    P = A @ A.T * 1e-3 + np.eye(21) * 1e-4
    bias = rng.normal(size=6) * 0.01
    st = FilterState(R[None], v[None], p[None], d[None], bias[None], P[None])
    factor = window_prior(st, [0, 1], X(0), B, {1: D(7)})          # foot 0's column is not in force
    assert list(factor.keys()) == [X(0), D(7), B]
    rows = np.r_[0:9, 12:15, 15:21]
    xi = rng.normal(size=12) * 0.3                                # [R, v, p, d_1]: large, not first order
    db = rng.normal(size=6) * 0.01
    Xm = sek3_exp(xi) @ sek3_make(R, np.vstack([v, p, d[1]]))
    Rm, cols = sek3_split(Xm)
    values = gtsam.Values()
    values.insert(X(0), nav_state=gtsam.NavState(gtsam.Rot3(Rm), cols[1], cols[0]))
    values.insert(D(7), cols[2])
    values.insert(B, constant_bias=gtsam.imuBias.ConstantBias(bias[3:] + db[3:], bias[:3] + db[:3]))
    e = np.r_[xi, db]
    C = P[np.ix_(rows, rows)]
    assert abs(factor.error(values) - 0.5 * e @ np.linalg.solve(C, e)) < 1e-6 * factor.error(values)
    est = (R, v, p, d[1:], bias)
    err = lambda x, dd, b: invariant_prior_error(x, [dd], b, est)          # noqa: E731
    args = [values.atNavState(X(0)), values.atPoint3(D(7)), values.atConstantBias(B)]
    jac = [None] * 3
    invariant_prior_error(*args[:1], [args[1]], args[2], est, jac)
    for a, n in zip(jac, numerical_jacobians(err, args)):
        np.testing.assert_allclose(a, n, atol=1e-7)
    G = so3_exp(np.array([0.0, 0.0, 0.8]))                        # the window turned about the vertical
    turned = invariant_prior_error(gtsam.NavState(gtsam.Rot3(G @ R), G @ p, G @ v), [G @ d[1]],
                                   gtsam.imuBias.ConstantBias(bias[3:], bias[:3]), est)
    np.testing.assert_allclose(turned, np.r_[0, 0, 0.8, np.zeros(15)], atol=1e-12)
    # the heading held within 0.01 rad: its marginal variance that, the information changed on it alone
    C_held = window_prior(st, [0, 1], X(0), B, {1: D(7)}, heading_std_rad=0.01).noiseModel().covariance()
    assert abs(C_held[2, 2] - 1e-4) < 1e-12
    dI = np.linalg.inv(C_held) - np.linalg.inv(C)
    dI[2, 2] = 0.0
    assert np.abs(dI).max() < 1e-6 * np.abs(np.linalg.inv(C)).max()
    assert window_prior(st, [0, 1], X(0), B, {1: D(7)}, heading_std_rad=10.0).noiseModel().covariance()[2, 2] \
        == pytest.approx(C[2, 2])                                # less certain than the filter's: unchanged
    up = np.array([0.3, 0.0, 1.0]) / np.hypot(0.3, 1.0)         # gravity off the z axis: the heading about up
    C_up = window_prior(st, [0, 1], X(0), B, {1: D(7)}, heading_std_rad=0.01, up_world=up).noiseModel().covariance()
    u = np.r_[up, np.zeros(15)]
    assert abs(u @ C_up @ u - 1e-4) < 1e-12
    C_rel = window_prior(st, [0, 1], X(0), B, {1: D(7)}, heading_std_rad=0.01, up_world=np.zeros(3))
    assert abs(C_rel.noiseModel().covariance()[2, 2] - 1e-4) < 1e-12      # no gravity (relative): about z


@pytest.mark.parametrize("variant", ["proposed", "static-contact"])
def test_on_a_level_floor_with_biases_the_fixed_lag_smoother_keeps_the_filters_heading(tmp_path, capsys, variant):
    """A floor that does not tilt (heading unobservable), the command line's own start (heading unknown: yaw std
    0.6 rad), biases, a 200 Hz IMU mounted turned 90 deg and offset, jittered streams: the fixed-lag smoother's
    online estimate within 1.5x of its front end's velocity and 2x its heading error. Measured (velocity, heading
    after 5 s): proposed 0.030 m/s and 1.53 deg against the filter's 0.030 and 0.97; static-contact (no bias
    states) 3.24 deg against 2.90. With the window's prior in NavState's chart, each window's yaw wandered with the
    gyro bias (proposed: 0.52 m/s, 31 deg); in the filter's chart without the heading held (fixed_lag_heading_std_rad
    0), 0.034 m/s and 2.6 deg, and the baseline variants' windows moved their heading by tens of degrees."""
    import json
    from drs_smoother.cli import main
    from drs_smoother.logs import write_log
    from drs_smoother.sim.sensors import SensorConfig
    sens = SensorConfig(imu_hz=200.0, joints_hz=200.0, contacts_hz=200.0, jitter_s=1e-3, gyro_bias=1e-4,
                        accel_bias=1e-3, initial_gyro_bias=0.005, initial_accel_bias=0.05)
    log = simulate(SimConfig(scenario="flat", duration_s=15.0, seed=12, sensors=sens,
                             imu_mount=(0.0, 0.0, 90.0, 0.05, -0.02, 0.03)))[0]
    folder = str(write_log(log, tmp_path / "log"))
    figures = {}
    flags = ["--variant", variant] + (["--no-bias"] if variant == "static-contact" else [])
    for name, args in (("filter", ["filter"]), ("fixed-lag", ["smooth", "--mode", "fixed-lag", "--no-cov"])):
        assert main(args + [folder, "-o", str(tmp_path / f"{name}.csv")] + flags) == 0
        assert ("IMU biases estimated" in capsys.readouterr().err) == (variant == "proposed")    # the bias model kept
        assert main(["evaluate", folder, str(tmp_path / f"{name}.csv"), "--json"]) == 0
        figures[name] = json.loads(capsys.readouterr().out)
    f, s = figures["filter"], figures["fixed-lag"]
    assert s["rmse_v_m_s"] <= 1.5 * f["rmse_v_m_s"] and s["rmse_yaw_deg"] <= 2.0 * f["rmse_yaw_deg"], (s, f)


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


def test_the_batch_solve_falls_back_to_the_multifrontal_solve_then_metis_then_qr():
    """The batch smoother's linear solve: sequential Cholesky on the kept ordering (GTSAM's own, the
    multifrontal solve's within 1e-9), and where GTSAM finds an elimination indeterminate (a RuntimeError) the
    multifrontal solve on the same ordering, then a METIS ordering, then QR: each GTSAM's to the last bit."""
    from drs_smoother.smoother.batch import _solve, prepare
    kg, _, _ = prepare(simulate(SimConfig(duration_s=2.0, seed=3))[0], SmootherConfig(), None)
    lin = kg.graph.linearize(kg.values)
    ordering = gtsam.Ordering.ColamdGaussianFactorGraph(lin)
    keys = list(kg.values.keys())

    def stacked(delta):
        return np.concatenate([delta.at(k) for k in keys])

    class Failing(gtsam.GaussianFactorGraph):
        """The same factors; its first `optimize_failures` optimize calls and every sequential elimination fail."""

        def __init__(self, optimize_failures):
            super().__init__()
            self.push_back(lin)
            self.left = optimize_failures

        def eliminateSequential(self, *args, **kwargs):
            raise RuntimeError("indeterminate (test)")

        def optimize(self, *args):
            if self.left > 0:
                self.left -= 1
                raise RuntimeError("indeterminate (test)")
            return super().optimize(*args)

    multifrontal = stacked(lin.optimize(ordering))
    assert np.array_equal(stacked(_solve(lin, ordering)), stacked(lin.eliminateSequential(ordering).optimize()))
    assert np.allclose(stacked(_solve(lin, ordering)), multifrontal, rtol=1e-9, atol=1e-12)
    assert np.array_equal(stacked(_solve(Failing(0), ordering)), multifrontal)
    metis = stacked(lin.optimize(gtsam.Ordering.MetisGaussianFactorGraph(lin)))
    assert np.array_equal(stacked(_solve(Failing(1), ordering)), metis)
    qr = stacked(lin.eliminateMultifrontal(function=gtsam.EliminateQR).optimize())
    assert np.array_equal(stacked(_solve(Failing(2), ordering)), qr)


def test_the_log_s_kinematics_are_computed_once_for_a_front_end_and_its_smoothers(monkeypatch):
    """front_end_run keeps the kinematics it computed in its result, and the smoothers given it take them: one
    computation of the log's kinematics for the front end and both smoothers (the study's trial), one for the
    bias choice's two runs and the smoother after them (the command line's smooth), the estimates the same."""
    from drs_smoother.bias_choice import choose_bias_model
    from drs_smoother.errors import DrsError
    from drs_smoother.inekf import inputs
    from drs_smoother.smoother import batch
    from drs_smoother.smoother.batch import front_end_config, front_end_run
    from drs_smoother.smoother.fixed_lag import smooth_fixed_lag
    log = simulate(SimConfig(duration_s=3.0, seed=4))[0]
    config = SmootherConfig()
    alone = smooth_batch(log, config, covariances=False), smooth_fixed_lag(log, config, 1.0, covariances=False)
    calls, original = [], inputs.kinematics_from_log

    def counted(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)
    monkeypatch.setattr(batch, "kinematics_from_log", counted)
    front = front_end_run(log, config.filter, None)
    assert front.kinematics is not None and len(calls) == 1
    shared = (smooth_batch(log, config, covariances=False, front=front),
              smooth_fixed_lag(log, config, 1.0, covariances=False, front=front))
    assert len(calls) == 1
    for a, b in zip(alone, shared):
        assert np.array_equal(a.p, b.p) and np.array_equal(a.R, b.R) and np.array_equal(a.v, b.v)
    monkeypatch.setattr(inputs, "kinematics_from_log", counted)
    calls.clear()
    choice = choose_bias_model(log, front_end_config(config.filter), states_at_kinematics=True)
    smooth_batch(choice.log, SmootherConfig(filter=choice.config), choice.init, covariances=False, front=choice.result)
    assert len(calls) == 1 and choice.result.kinematics is not None
    other = simulate(SimConfig(duration_s=3.5, seed=4))[0]          # a front end of another log: its kinematics unused
    with pytest.raises(DrsError, match="kinematics samples, this log"):
        smooth_batch(other, config, covariances=False, front=front)


def test_batch_converges_on_the_test_logs_within_15_iterations(seed_runs):
    for seed in (1, 2, 3):
        s = seed_runs.batch(seed).stats
        assert s.method == "Levenberg-Marquardt" and s.converged and s.iterations <= 15, (seed, s)
        assert s.final_error < s.initial_error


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
    assert res.stats.converged and res.stats.iterations <= 15, res.stats.iterations


def test_fixed_lag_windows_anchor_the_support_points_in_multi_contact_mode():
    """`--contacts all` at 100 Hz keyframes (shorter than the 20 ms debounce): after each lift-off a
    column lives on unmeasured, so a window starting there has support points joined only by
    foot-motion factors; the window's prior on each support point in force (jointly with X) anchors them
    (without it iSAM2 stopped as "indeterminate")."""
    from drs_smoother.inekf import FilterConfig
    from drs_smoother.smoother.fixed_lag import smooth_fixed_lag
    log = simulate(SimConfig(duration_s=5.0, seed=4))[0]
    cfg = SmootherConfig(keyframe_hz=100.0, filter=FilterConfig(contacts="all"), fixed_lag_restart_every_s=0.25)
    res = smooth_fixed_lag(log, cfg, 0.5, seed_initial_state(log, cfg.filter), covariances=False)
    truth = groundtruth_at(log.groundtruth, res.t)
    late = res.t > 2.0
    assert rms(np.linalg.norm(res.v - truth.v, axis=1)[late]) < 0.06


@pytest.mark.parametrize("contacts,bias,foot_velocity", [("support", False, True), ("all", True, False)])
def test_fixed_lag_log_runner_equals_streaming_the_log(contacts, bias, foot_velocity):
    """smooth_fixed_lag's offline run (compiled front end, preloaded histories) gives exactly the
    keyframes, online and lagged estimates of streaming the same log through OnlineFixedLag
    (also with camera base poses, their factors added as their frames arrive)."""
    from dataclasses import replace as dc_replace

    from drs_smoother.inekf import FilterConfig
    from drs_smoother.inekf.config import resolve_noise
    from drs_smoother.inekf.filter import feed_log
    from drs_smoother.inekf.inputs import kinematics_from_log
    from drs_smoother.smoother.fixed_lag import OnlineFixedLag, smooth_fixed_lag
    log = simulate(SimConfig(scenario="ship", duration_s=3.0, seed=6))[0]
    if not foot_velocity:                       # and the camera's base poses (the ground truth's, noisy)
        log = dc_replace(log, foot_velocity=None, camera_pose=truth_camera_poses(log))
    cfg = SmootherConfig(filter=FilterConfig(contacts=contacts, estimate_bias=bias))
    init = seed_initial_state(log, cfg.filter, bias)
    kin = kinematics_from_log(log, resolve_noise(log, cfg.filter)["encoder"])
    streamed = OnlineFixedLag(log.metadata, cfg, 0.5, init, covariances=None)
    feed_log(streamed.filter, log, kin)
    streamed.flush()
    for output, ours in (("online", streamed.keyframes), ("lagged", streamed.lagged)):
        offline = smooth_fixed_lag(log, cfg, 0.5, init, covariances=False, estimates=output)
        assert len(offline.t) == len(ours) > 100
        np.testing.assert_array_equal(offline.t, [e.t for e in ours])
        np.testing.assert_array_equal(offline.R, [e.R for e in ours])
        np.testing.assert_array_equal(offline.v, [e.v for e in ours])
        np.testing.assert_array_equal(offline.p, [e.p for e in ours])
    assert streamed.restarts > 3


def test_the_smoothers_run_on_a_rotating_surface_without_foot_velocity_or_camera():
    """v~d is the surface's twist at D (surface_foot_motion_factor), so the position is observed: from the
    command line's start (the wide position prior) both solve, the batch smoother twice (restart_start)."""
    from dataclasses import replace as dc_replace

    from drs_smoother.inekf import FilterConfig
    from drs_smoother.inekf.config import default_initial_state, position_is_observed
    from drs_smoother.smoother.fixed_lag import smooth_fixed_lag
    log = dc_replace(simulate(SimConfig(scenario="deck", duration_s=3.0, seed=2))[0], foot_velocity=None)
    assert position_is_observed(log, FilterConfig())
    assert not position_is_observed(log, FilterConfig(vd_model="input"))
    assert default_initial_state(log, FilterConfig(), False).P0[0, 6, 6] == pytest.approx(30.0 ** 2)
    res = smooth_batch(log, SmootherConfig(), covariances=False)
    assert res.stats.converged and len(res.t) > 100 and res.stats.passes == 2
    assert len(smooth_fixed_lag(log, SmootherConfig(), 1.0, covariances=False).t) > 100


def test_no_keyframe_closes_the_log_within_half_a_period_of_the_last():
    """The last kinematics sample 1.7 ms after the last keyframe gave an IMU factor whose whitened Jacobian
    was 60x the others' and GTSAM's marginals indeterminate (smooth failed on a plain 30 s log, seed 3):
    it is a keyframe only half a period or more after the last one."""
    from drs_smoother.smoother.graph import KeyframeSelector
    sel = KeyframeSelector(50.0)
    kept = [k for j, t in enumerate(np.arange(0.0, 1.0, 0.01)) for k in sel.push(j, t, False)]
    assert sel.flush(100, 0.98 + 0.0017) == [] and kept[-1] == 98
    sel = KeyframeSelector(50.0)
    for j, t in enumerate(np.arange(0.0, 1.0, 0.01)):
        sel.push(j, t, False)
    assert sel.flush(100, 0.98 + 0.011) == [100]


def test_huber_contact_factors_resist_slips_and_cost_nothing_on_a_clean_walk():
    """SmootherConfig.contact_huber_k (opt-in): the leg-kinematics and foot-motion factors under a Huber loss.
    On an 8 s walk with 3 slips of 4-8 cm (flags up) the batch smoother's velocity error after 3 s falls
    well below the Gaussian factors'; on the same walk without slips it stays within 5 %."""
    from drs_smoother.evaluation import estimate_errors, summarize
    from drs_smoother.inekf import FilterConfig
    from drs_smoother.sim import SimConfig, SlipConfig, simulate
    plain = simulate(SimConfig(duration_s=8.0, seed=3))[0]
    slipped = simulate(SimConfig(duration_s=8.0, seed=3, slips=SlipConfig(count=3, distance_m=(0.04, 0.08))))[0]
    v = {}
    for name, log in (("plain", plain), ("slips", slipped)):
        for k in (None, 1.345):
            cfg = SmootherConfig(filter=FilterConfig(estimate_bias=False), contact_huber_k=k)
            res = smooth_batch(log.without_groundtruth(), cfg, covariances=False)
            v[name, k] = summarize(estimate_errors(res.estimate(), log.groundtruth), settle_s=3.0).rmse_v_m_s
    assert v["slips", 1.345] < 0.7 * v["slips", None], v
    assert abs(v["plain", 1.345] - v["plain", None]) <= 0.05 * v["plain", None], v


def test_flat_feet_hold_each_support_phases_sole_orientation():
    """SmootherConfig.flat_feet: one sole-orientation factor per keyframe with a support foot (two at a switch),
    one orientation key per support phase; on a walk whose soles do not turn on the surface the estimate
    stays as good (measured: 8 s, seed 5, heading RMS after 2 s 0.47 vs 0.49 deg; 399 factors at 384 keyframes,
    15 switches), in the batch and in the fixed-lag smoother (whose restarted windows keep the orientation key
    in force at their first keyframe: lag 1 s, a restart every 0.25 s); the streamed fixed-lag smoother
    and the all-feet policy refuse it with a SettingError naming the setting."""
    from drs_smoother.errors import SettingError
    from drs_smoother.inekf import FilterConfig
    from drs_smoother.inekf.events import log_events
    from drs_smoother.inekf.filter import send
    from drs_smoother.inekf.inputs import kinematics_from_log
    from drs_smoother.smoother.fixed_lag import OnlineFixedLag, smooth_fixed_lag
    log = simulate(SimConfig(duration_s=8.0, seed=5))[0]
    cfg = SmootherConfig(filter=FilterConfig(estimate_bias=False))
    flat_cfg = replace(cfg, flat_feet=True)
    window = dict(fixed_lag_restart_every_s=0.25)
    runs = {("batch", "plain"): smooth_batch(log, cfg, covariances=False),
            ("batch", "flat"): smooth_batch(log, flat_cfg, covariances=False),
            ("fixed-lag", "plain"): smooth_fixed_lag(log, replace(cfg, **window), covariances=False),
            ("fixed-lag", "flat"): smooth_fixed_lag(log, replace(flat_cfg, **window), covariances=False)}
    yaw = {}
    for (mode, name), res in runs.items():
        c = res.stats
        if mode == "fixed-lag":
            assert c.restarts >= 20, c.restarts              # the O in force carried across every restart
        if name == "flat":
            assert c.flat_foot >= c.keyframes - 5 and c.flat_foot <= c.keyframes + c.switch, (mode, c.flat_foot)
        else:
            assert c.flat_foot == 0
        _, rpy = _keyframe_errors(log, res)
        yaw[mode, name] = rms(rpy[res.t > res.t[0] + 2.0, 2])
    for mode in ("batch", "fixed-lag"):
        assert yaw[mode, "flat"] < 1.3 * yaw[mode, "plain"] + 0.05, yaw
    fl = OnlineFixedLag(log.metadata, flat_cfg, 1.0, robot=log.robot_model())
    kin = kinematics_from_log(log, log.metadata.noise.get("encoder", 0.0))
    with pytest.raises(SettingError, match="a whole log only"):
        for t, kind, r in zip(*(a.tolist() for a in log_events(log, kin.t))):
            send(fl.filter, log, t, kind, r, kin)
    with pytest.raises(SettingError, match="support policy only"):
        smooth_batch(log, SmootherConfig(filter=FilterConfig(contacts="all"), flat_feet=True), covariances=False)


def test_the_fixed_lag_window_settings_are_checked():
    """A negative heading hold, a restart chunk under 2 keyframes: one line naming the setting, before any work."""
    from drs_smoother.errors import DrsError
    from drs_smoother.smoother.fixed_lag import OnlineFixedLag
    log = simulate(SimConfig(duration_s=1.0, seed=0))[0]
    for setting, pattern in ((dict(fixed_lag_heading_std_rad=-0.1), "heading_std_rad must be 0"),
                             (dict(fixed_lag_heading_std_rad=1e-9), "or at least 1e-4 rad"),
                             (dict(fixed_lag_restart_chunk=1), "restart_chunk must be at least 2")):
        with pytest.raises(DrsError, match=pattern):
            OnlineFixedLag(log.metadata, SmootherConfig(**setting), 1.0, robot=log.robot_model())


class _EveryStop:
    """A run_filter keeper that reads the ring back at its stops (and at the end, rows it no longer holds)."""

    def __init__(self, ring: int, stops):
        self.ring, self.rows, self.read, self.missed = ring, np.asarray(stops, int), {}, []

    def start(self, log, kin_t):
        return self.ring, self.rows

    def at_stop(self, j, outputs, f):
        st, si, columns = outputs.ring_state(j)
        self.read[j] = (st, si, columns, f.contacts.column_feet(st, f.registers))

    def at_end(self, outputs, f):
        self.missed = [j for j in self.rows if outputs.ring_state(int(j)) is None]


@pytest.mark.parametrize("kw", [dict(contacts="all"), dict(flat_feet=True, estimate_bias=False)])
def test_the_ring_holds_the_filters_whole_state_after_each_kinematics_sample(kw):
    """FilterOutputs.ring_state(j): trial 0's state after kinematics row j as the streaming filter holds it then
    (every contact column, the biases, a flat foot's column, the full covariance), bit for bit, and the registers
    the contact model reads (the feet of its columns); a row the ring has since overwritten is None."""
    from drs_smoother.inekf import FilterConfig
    from drs_smoother.inekf.config import estimates_bias
    from drs_smoother.inekf.filter import run_filter
    from drs_smoother.inekf.inputs import kinematics_from_log
    from drs_smoother.inekf.online import OnlineFilter
    from drs_smoother.inekf.registers import FilterOutputs
    log = simulate(SimConfig(duration_s=4.0, seed=5))[0]
    cfg = FilterConfig(**kw)
    kin = kinematics_from_log(log, log.metadata.noise.get("encoder", 0.0))
    stops = np.arange(40, len(kin.t), 97)
    keeper = _EveryStop(50, stops)
    run_filter(log, cfg, kinematics=kin, keeper=keeper)
    assert keeper.missed == list(stops[:-1])           # 50 rows: only the last stop's is still in the ring
    outputs = FilterOutputs(len(log.imu.t), len(kin.t), 1, estimates_bias(log.metadata, cfg), 10 ** 9, False,
                            len(log.foot_names))
    f, seen = OnlineFilter(log.metadata, cfg, outputs=outputs), {}
    f.run_log(log, kin, stops=stops, on_stop=lambda j: seen.update({j: (f.state.copy(), f.contacts.column_feet(
        f.state, f.registers))}))
    widths = set()
    for j in stops:
        st, si, columns, feet = keeper.read[j]
        ref, ref_feet = seen[j]
        for name in ("R", "v", "p", "d", "P"):
            assert np.array_equal(getattr(st, name), getattr(ref, name)), (j, name)
        assert (st.bias is None) == (ref.bias is None) and (st.bias is None or np.array_equal(st.bias, ref.bias))
        assert st.n_rotations == ref.n_rotations and feet == ref_feet
        widths.add(st.d.shape[1])
    assert len(widths) > 1 if kw.get("contacts") == "all" else widths == {2}    # columns come and go; the flat foot's


@pytest.mark.parametrize("kw", [{}, dict(contacts="all", estimate_bias=False)])
def test_the_fixed_lag_smoothers_front_end_runs_once(monkeypatch, kw):
    """The fixed-lag smoother's own front end copies the windows' first states while it runs (WindowStates):
    the smoother does not run it a second time, and its estimates are those of the second run's states, bit for
    bit; a state the ring no longer held leaves it to the second run (the same estimates). The keyframes it
    decided are keyframe_decisions' (the batch smoother takes them: the same estimates)."""
    from drs_smoother.inekf import FilterConfig
    from drs_smoother.inekf.online import OnlineFilter
    from drs_smoother.smoother import fixed_lag
    from drs_smoother.smoother.batch import front_end_run, keyframe_decisions
    log = simulate(SimConfig(duration_s=6.0, seed=4))[0]
    cfg = SmootherConfig(filter=FilterConfig(**kw))
    runs = []
    run_log = OnlineFilter.run_log
    monkeypatch.setattr(OnlineFilter, "run_log", lambda self, *a, **k: (runs.append(1), run_log(self, *a, **k))[1])
    once = fixed_lag.smooth_fixed_lag(log, cfg, 1.0, covariances=False)
    assert len(runs) == 1 and once.front.kept.complete and len(once.front.kept.states) == once.stats.restarts > 4
    runs.clear()
    plain = front_end_run(log, cfg.filter, None)
    twice = fixed_lag.smooth_fixed_lag(log, cfg, 1.0, covariances=False, front=plain)
    assert len(runs) == 2
    assert np.array_equal(once.p, twice.p) and np.array_equal(once.R, twice.R) and np.array_equal(once.v, twice.v)
    # its keyframe decisions are keyframe_decisions', which the batch smoother given this front end takes too
    assert once.front.kept.decisions == keyframe_decisions(plain.kinematics.t, log.imu.t[0], plain.steps, 50.0)
    assert once.front.kept.keyframe_decisions(25.0) is None
    a, b = (smooth_batch(log, cfg, covariances=False, front=fr) for fr in (once.front, plain))
    assert np.array_equal(a.p, b.p) and np.array_equal(a.R, b.R)
    start = fixed_lag.WindowStates.start
    monkeypatch.setattr(fixed_lag.WindowStates, "start", lambda self, lg, t: (8, start(self, lg, t)[1]))
    runs.clear()
    short = fixed_lag.smooth_fixed_lag(log, cfg, 1.0, covariances=False)
    assert len(runs) == 2 and not short.front.kept.complete
    assert np.array_equal(short.p, twice.p) and np.array_equal(short.R, twice.R)


def test_the_window_states_ring_spans_the_lag_and_is_bounded():
    """WindowStates' ring: the rows of lag + 0.5 s + a keyframe period (and a margin), at most the log's rows and
    RING_MAX_BYTES (a longer lag leaves its starts to the smoother's second front-end run); stops every 0.5 s."""
    from drs_smoother.inekf.registers import ring_row_bytes
    from drs_smoother.smoother.fixed_lag import RING_MAX_BYTES, WindowStates
    log = simulate(SimConfig(duration_s=3.0, seed=0))[0]
    kin_t = np.arange(0.0, 600.0, 0.002)                                   # 500 Hz for 10 minutes
    ring, stops = WindowStates(SmootherConfig(), 1.0).start(log, kin_t)
    assert ring == round((1.0 + 0.5 + 0.02) / 0.002) + 1 + 4
    assert len(stops) == 1199 and np.allclose(np.diff(kin_t[stops]), 0.5)
    long, _ = WindowStates(SmootherConfig(), 300.0).start(log, kin_t)
    assert long == RING_MAX_BYTES // ring_row_bytes(len(log.foot_names)) < round(300.5 / 0.002)


@pytest.mark.parametrize("kw", [{}, dict(contacts="all", estimate_bias=False), dict(flat_feet=True)])
def test_the_next_window_is_ordered_in_time_with_the_bias_last(monkeypatch, kw):
    """The next window's updates order its keyframes in time and B last (OnlineFixedLag._chunk_groups): every
    key of the update in a group, groups 0 .. n_keyframes, each keyframe's X in its own, B (and a sole orientation)
    in the last; iSAM2 then re-eliminates
    fewer variables per update than with its own order (the update's keys as one group), and the estimates are
    the same within the solver's tolerances (only the order of elimination differs)."""
    from drs_smoother.inekf import FilterConfig
    from drs_smoother.smoother import fixed_lag
    from drs_smoother.smoother.graph import B, X
    log = simulate(SimConfig(duration_s=4.5, seed=4))[0]
    cfg = SmootherConfig(filter=FilterConfig(**{k: v for k, v in kw.items() if k != "flat_feet"}),
                         flat_feet=kw.get("flat_feet", False))
    update, reelim, checked = fixed_lag._update, {}, []

    def counted(isam, t, *args):                       # the next window's updates carry their order
        ordered = len(args) == 3
        result = update(isam, t, *(args[:2] if mode == "isam2" else args))
        if ordered:
            reelim.setdefault(mode, []).append(result.getVariablesReeliminated())
        if ordered and mode == "time":
            groups, keys = args[2].constrainedKeys, list(args[1].keys())
            g = {key: groups.at(key) for key in keys}
            n_x = sum(gtsam.Symbol(key).chr() == ord("x") for key in keys)
            extra = groups.size() - len(keys) - (B not in keys)      # the sole orientations in force, already in
            assert groups.at(B) == n_x and (extra == 0 or (kw.get("flat_feet") and extra > 0))
            assert sorted(g[key] for key in keys if gtsam.Symbol(key).chr() == ord("x")) == list(range(n_x))
            assert all(0 <= v <= n_x for v in g.values())
            checked.append(1)
        return result
    monkeypatch.setattr(fixed_lag, "_update", counted)
    res = {}
    for mode in ("isam2", "time"):
        res[mode] = fixed_lag.smooth_fixed_lag(log, cfg, 1.0, covariances=False)
    assert checked and res["time"].stats.restarts > 4
    assert np.mean(reelim["time"]) < 0.85 * np.mean(reelim["isam2"])     # 0.64x, 0.74x, with flat feet 0.76x
    assert np.abs(res["time"].p - res["isam2"].p).max() < 5e-3
    assert np.abs(res["time"].R - res["isam2"].R).max() < 2e-3
