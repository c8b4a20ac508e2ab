"""The smoother's factors: analytic Jacobians against numerical derivatives; built-ins against the model."""
import gtsam
import numpy as np
import pytest

from drs_smoother.factors.camera_pose import camera_pose_error, camera_pose_factor
from drs_smoother.factors.foot_motion import foot_motion_factor, surface_foot_motion_error, surface_foot_motion_factor
from drs_smoother.factors.imu import imu_factor, preintegrate, preintegration_params
from drs_smoother.factors.leg_kinematics import leg_kinematics_error, leg_kinematics_factor
from drs_smoother.factors.normal_alignment import normal_alignment_factor
from drs_smoother.factors.numerical import numerical_jacobians
from drs_smoother.factors.support_switch import support_switch_error, support_switch_factor

RNG = np.random.default_rng(31)
X, D, B = gtsam.symbol("x", 0), gtsam.symbol("d", 0), gtsam.symbol("b", 0)


def _nav():
    return gtsam.NavState(gtsam.Rot3.Expmap(RNG.normal(size=3)), RNG.normal(size=3), RNG.normal(size=3))


@pytest.mark.parametrize("trial", range(5))
def test_leg_kinematics_jacobians(trial):
    nav, d, h = _nav(), RNG.normal(size=3), RNG.normal(size=3)
    tau = 0.0 if trial == 0 else -0.02 * trial     # at the keyframe, and referred from earlier readings
    J = [None, None]
    leg_kinematics_error(nav, d, h, J, tau)
    num = numerical_jacobians(lambda x, y: leg_kinematics_error(x, y, h, tau_s=tau), [nav, d])
    np.testing.assert_allclose(J[0], num[0], atol=1e-9)
    np.testing.assert_allclose(J[1], num[1], atol=1e-9)


@pytest.mark.parametrize("trial", range(5))
def test_camera_pose_jacobians(trial):
    """Analytic Jacobian of the camera base-pose error against central differences on NavState's
    retraction, at measurements away from the estimate (rotation error up to ~1 rad)."""
    nav = _nav()
    R_m = gtsam.Rot3.Expmap(RNG.normal(size=3)).matrix()
    dR = gtsam.Rot3.Expmap(RNG.normal(0, 0.05, 3)).matrix()
    p_m, b = RNG.normal(size=3), RNG.normal(0, 0.01, 3)
    g = np.array([0.0, 0.0, -9.81])
    tau = -0.004 * trial
    J = [None]
    e = camera_pose_error(nav, R_m, p_m, dR, b, g, tau, J)
    num = numerical_jacobians(lambda x: camera_pose_error(x, R_m, p_m, dR, b, g, tau), [nav])
    np.testing.assert_allclose(J[0], num[0], atol=1e-8)
    # at the truth the error vanishes: the measurement of the state itself, referred back by dR, b, tau
    R_k, p_k, v_k = nav.attitude().matrix(), nav.position(), nav.velocity()
    e0 = camera_pose_error(nav, R_k @ dR, p_k + tau * v_k + 0.5 * tau * tau * g + R_k @ b, dR, b, g, tau)
    np.testing.assert_allclose(e0, np.zeros(6), atol=1e-12)
    values = gtsam.Values()
    values.insert(X, nav)
    cov = np.diag([1e-4, 2e-4, 3e-4, 1e-4, 4e-4, 9e-4])
    f = camera_pose_factor(X, R_m, p_m, cov, dR, b, g, tau, R_k)
    T = np.zeros((6, 6))
    T[:3, :3], T[3:, 3:] = R_m.T, R_k.T
    S = T @ cov @ T.T
    assert abs(f.error(values) - 0.5 * e @ np.linalg.solve(S, e)) < 1e-9 * max(1.0, f.error(values))


@pytest.mark.parametrize("trial", range(5))
def test_support_switch_jacobians(trial):
    nav, a, b, h = _nav(), RNG.normal(size=3), RNG.normal(size=3), RNG.normal(size=3)
    J = [None, None, None]
    support_switch_error(nav, a, b, h, J)
    num = numerical_jacobians(lambda x, y, z: support_switch_error(x, y, z, h), [nav, a, b])
    for k in range(3):
        np.testing.assert_allclose(J[k], num[k], atol=1e-9)


def test_custom_factors_linearize_inside_gtsam():
    """The CustomFactors' whitened Jacobians from GTSAM's own linearize match ours."""
    nav, d, h = _nav(), RNG.normal(size=3), RNG.normal(size=3)
    values = gtsam.Values()
    values.insert(X, nav)
    values.insert(D, d)
    cov = np.diag([0.01, 0.02, 0.03]) ** 2
    f = leg_kinematics_factor(X, D, h, cov)
    lin = f.linearize(values)
    A, b = lin.jacobian()
    J = [None, None]
    e = leg_kinematics_error(nav, d, h, J)
    W = np.linalg.inv(np.linalg.cholesky(cov))   # whitening
    np.testing.assert_allclose(A, W @ np.hstack(J), atol=1e-9)
    np.testing.assert_allclose(b, -W @ e, atol=1e-9)
    assert abs(f.error(values) - 0.5 * e @ np.linalg.solve(cov, e)) < 1e-9
    d2 = RNG.normal(size=3)
    values.insert(gtsam.symbol("d", 1), d2)
    s = support_switch_factor(X, D, gtsam.symbol("d", 1), h, cov)
    J = [None, None, None]
    e = support_switch_error(nav, d, d2, h, J)
    A, b = s.linearize(values).jacobian()
    np.testing.assert_allclose(A, W @ np.hstack(J), atol=1e-9)


def test_foot_motion_is_the_integrated_contact_velocity():
    """The displacement integrates the held (causal) v~d samples: a step function, checked against its exact integral."""
    from drs_smoother.inekf.histories import FootVelocityHistory
    t = np.linspace(0, 1, 31)
    v = np.stack([np.sin(t), t**2, np.ones_like(t)], axis=1)
    hist = FootVelocityHistory(1, 1.0)
    hist.extend(t, v[:, None, :])
    disp = hist.integral(0.1, 0.7, 0)
    # exact integral of the step function: each sample held over its overlap with [0.1, 0.7]
    edges = np.clip(np.append(t, np.inf), 0.1, 0.7)
    ref = np.sum(v * np.diff(edges)[:, None], axis=0)
    np.testing.assert_allclose(disp, ref, atol=1e-12)
    # only samples up to t1 count: a sample after it changes nothing
    hist.append(2.0, np.full((1, 3), 100.0))
    np.testing.assert_array_equal(hist.integral(0.1, 0.7, 0), disp)
    f = foot_motion_factor(D, gtsam.symbol("d", 1), disp, 0.6, 0.01)
    values = gtsam.Values()
    values.insert(D, np.zeros(3))
    values.insert(gtsam.symbol("d", 1), disp)
    assert f.error(values) < 1e-20
    np.testing.assert_allclose(f.noiseModel().covariance(), np.eye(3) * 0.01**2 * 0.6, atol=1e-15)


def test_foot_motion_carries_each_sample_with_the_surfaces_motion():
    """Samples of a velocity that changes linearly (a surface accelerating): carried with the surface's motion
    since each sample the integral is exact (the trapezoid of a line); held, it lags by half the sample period.
    On a turning, accelerating surface with a belt the compiled integral is the formula's, piece by piece."""
    from drs_smoother.inekf.histories import FootVelocityHistory, SurfaceHistory
    from drs_smoother.lie import rotation_to_quat_wxyz, so3_exp
    a, b = np.array([0.3, -0.1, 0.8]), np.array([2.0, 1.0, -4.0])          # m/s, m/s^2
    s = lambda t: a + b * t                                                   # noqa: E731
    t_s = np.arange(0.0, 1.0, 1 / 100)                                        # the surface: translating only
    surface = SurfaceHistory(np.array([0.0, 0.0, -9.81]))
    surface.extend(t_s, np.stack([a * x + 0.5 * b * x ** 2 for x in t_s]), np.tile([1.0, 0, 0, 0], (len(t_s), 1)),
                   np.stack([s(x) for x in t_s]), np.zeros((len(t_s), 3)))
    t = np.arange(0.0, 1.0, 1 / 30)
    hist = FootVelocityHistory(1, 1.0)
    hist.extend(t, np.stack([s(x) for x in t])[:, None, :])
    t0, t1 = 0.21, 0.62
    exact = a * (t1 - t0) + 0.5 * b * (t1 ** 2 - t0 ** 2)
    x, u0 = np.array([0.4, -0.2, 0.1]), np.zeros(3)
    np.testing.assert_allclose(hist.carried_integral(t0, t1, 0, surface, x, u0), exact, atol=1e-12)
    held = hist.integral(t0, t1, 0)
    assert np.linalg.norm(held - exact) > 0.3 * np.linalg.norm(b) * (t1 - t0) / 60   # about b T h / 2 behind
    # a rocking, accelerating surface with a belt, two feet (the second taken): the formula evaluated here
    rng = np.random.default_rng(3)
    w_of = lambda x: np.array([0.4 * np.cos(3 * x), -0.3 * np.sin(2 * x), 0.2])   # noqa: E731
    R = [np.eye(3)]
    for k in range(1, len(t_s)):
        R.append(so3_exp(w_of(t_s[k - 1]) * (t_s[k] - t_s[k - 1])) @ R[-1])
    rocking = SurfaceHistory(np.array([0.0, 0.0, -9.81]))
    rocking.extend(t_s, rng.normal(size=(len(t_s), 3)) * 0.01, np.stack([rotation_to_quat_wxyz(r) for r in R]),
                   np.stack([s(x) for x in t_s]), np.stack([w_of(x) for x in t_s]))
    v2 = rng.normal(size=(len(t), 2, 3))
    two = FootVelocityHistory(2, 1.0)
    two.extend(t, v2)
    u = np.array([0.5, 0.0, 0.0])
    def sv(time):                                                             # the surface point's velocity
        a_s, W = rocking.velocity_field(time, u)
        return a_s + W @ x
    ts = two.t.a
    i0, i1 = max(int(np.searchsorted(ts, t0, side="right")) - 1, 0), int(np.searchsorted(ts, t1, side="right"))
    edges = np.clip(np.concatenate([[t0], ts[i0 + 1:i1], [t1]]), t0, t1)
    ref = sum((v2[i, 1] - (sv(edges[n]) if n else sv(ts[i])) + 0.5 * (sv(edges[n]) + sv(edges[n + 1])))
              * (edges[n + 1] - edges[n]) for n, i in enumerate(range(i0, i1)))
    np.testing.assert_allclose(two.carried_integral(t0, t1, 1, rocking, x, u), ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(two.carried_integral(-1.0, -0.5, 1, rocking, x, u), np.zeros(3))   # no sample


def test_the_surface_carried_foot_motion_is_the_rigid_motion_of_a_surface_point():
    """A surface turning at a constant rate about a fixed axis through p_s: over a short interval the factor is
    zero at the material point's true displacement (to second order in dt), its Jacobians the numerical ones,
    and GTSAM's linearisation of the CustomFactor matches them."""
    from drs_smoother.inekf.histories import SurfaceHistory
    from drs_smoother.lie import so3_exp
    w, p_s, dt = np.array([0.05, -0.26, 0.02]), np.array([4.0, -1.0, 0.5]), 0.02
    t = np.arange(0.0, 0.2, 0.005)
    R = np.stack([so3_exp(w * x) for x in t])
    q = np.stack([gtsam.Rot3(r).toQuaternion().coeffs()[[3, 0, 1, 2]] for r in R])
    hist = SurfaceHistory(np.array([0.0, 0.0, -9.81]))
    hist.extend(t, np.repeat(p_s[None], len(t), 0), q, np.zeros((len(t), 3)), np.repeat(w[None], len(t), 0))   # origin at p_s
    t0, t1 = 0.051, 0.051 + dt
    (a0, W0), (a1, W1) = hist.velocity_field(t0, np.zeros(3)), hist.velocity_field(t1, np.zeros(3))
    offset, rate = 0.5 * (a0 + a1) * dt, 0.5 * (W0 + W1) * dt
    x0 = np.array([0.3, 0.2, 0.0])
    x1 = p_s + so3_exp(w * dt) @ (x0 - p_s)                       # the material point, rigidly carried
    assert np.linalg.norm(surface_foot_motion_error(x0, x1, offset, rate)) < 2 * np.linalg.norm(w) ** 2 * 4.5 * dt ** 2
    J = [None, None]
    d_a, d_b = RNG.normal(size=3), RNG.normal(size=3)
    e = surface_foot_motion_error(d_a, d_b, offset, rate, J)
    num = numerical_jacobians(lambda a, b: surface_foot_motion_error(a, b, offset, rate), [d_a, d_b])
    np.testing.assert_allclose(J[0], num[0], atol=1e-9)
    np.testing.assert_allclose(J[1], num[1], atol=1e-9)
    f = surface_foot_motion_factor(D, gtsam.symbol("d", 1), offset, rate, dt, 0.01)
    values = gtsam.Values()
    values.insert(D, d_a)
    values.insert(gtsam.symbol("d", 1), d_b)
    sigma = 0.01 * np.sqrt(dt)
    A, b = f.linearize(values).jacobian()
    np.testing.assert_allclose(A, np.hstack(J) / sigma, atol=1e-6)
    np.testing.assert_allclose(b, -e / sigma, atol=1e-6)


def test_normal_alignment_is_the_seeds_orientation_measurement():
    nav = _nav()
    n_b = np.array([0.1, -0.2, 0.97])
    n_b /= np.linalg.norm(n_b)
    n_s = nav.attitude().matrix() @ n_b
    f = normal_alignment_factor(X, n_s, n_b, 0.01)
    values = gtsam.Values()
    values.insert(X, nav)
    assert f.error(values) < 1e-20
    # a tilt of the base by a small angle about an axis normal to n_s shows as that angle
    axis = np.cross(n_s, [1.0, 0, 0])
    axis /= np.linalg.norm(axis)
    tilted = gtsam.NavState(gtsam.Rot3.Expmap(axis * 0.003) * nav.attitude(), nav.position(), nav.velocity())
    v2 = gtsam.Values()
    v2.insert(X, tilted)
    assert abs(np.linalg.norm(f.unwhitenedError(v2)) - 0.003) < 1e-5
    # a rotation about n_s is not seen
    spun = gtsam.NavState(gtsam.Rot3.Expmap(n_s * 0.5) * nav.attitude(), nav.position(), nav.velocity())
    v3 = gtsam.Values()
    v3.insert(X, spun)
    assert f.error(v3) < 1e-16


def test_imu_factor_on_simulated_noise_free_imu():
    """GTSAM's preintegration of the simulator's IMU connects the true states (zero error)."""
    from drs_smoother.lie import quat_wxyz_to_rotation
    from drs_smoother.sim import SimConfig, simulate
    from drs_smoother.sim.sensors import SensorConfig
    nf = SensorConfig(gyro=0, accel=0, encoder=0, foot_velocity=0, surface_orientation=0, jitter_s=0)
    log = simulate(SimConfig(duration_s=1.0, seed=0, sensors=nf))[0]
    gt, imu = log.groundtruth, log.imu
    params = preintegration_params(log.metadata.gravity, 0.002, 0.04)
    i, j = 100, 120          # 40 ms apart, as between 50 Hz keyframes... and twice that
    for j in (120, 150):
        pim = preintegrate(params, gtsam.imuBias.ConstantBias(), imu.t, imu.gyro_base, imu.accel_base,
                           imu.t[i], imu.t[j])
        values = gtsam.Values()
        for k, idx in ((gtsam.symbol("x", 0), i), (gtsam.symbol("x", 1), j)):
            values.insert(k, gtsam.NavState(gtsam.Rot3(quat_wxyz_to_rotation(gt.quat_world_base_wxyz[idx])),
                                            gt.p_world_base[idx], gt.v_world_base[idx]))
        values.insert(B, gtsam.imuBias.ConstantBias())
        f = imu_factor(gtsam.symbol("x", 0), gtsam.symbol("x", 1), B, pim)
        err = f.unwhitenedError(values)
        assert np.abs(err[:3]).max() < 5e-6      # rad (midpoint rule over 2 ms steps)
        assert np.abs(err[3:]).max() < 2e-4      # m, m/s (a wrong gravity or frame convention gives metres)


@pytest.mark.parametrize("trial", range(5))
def test_sole_orientation_jacobians(trial):
    """The flat-foot factor's analytic Jacobians against central differences on NavState's and Rot3's
    retractions, away from the solution (error up to ~1 rad); zero error at the solution; the factor's
    error is the whitened one."""
    from drs_smoother.factors.sole_orientation import (sole_orientation_error, sole_orientation_factor,
                                                       sole_orientation_in_surface)
    nav, o = _nav(), gtsam.Rot3.Expmap(RNG.normal(size=3))
    Rs, Rb = gtsam.Rot3.Expmap(RNG.normal(size=3)).matrix(), gtsam.Rot3.Expmap(RNG.normal(size=3)).matrix()
    J = [None, None]
    e = sole_orientation_error(nav, o, Rs, Rb, J)
    num = numerical_jacobians(lambda x, y: sole_orientation_error(x, y, Rs, Rb), [nav, o])
    np.testing.assert_allclose(J[0], num[0], atol=1e-8)
    np.testing.assert_allclose(J[1], num[1], atol=1e-8)
    o_true = sole_orientation_in_surface(Rs, nav.attitude().matrix(), Rb)
    np.testing.assert_allclose(sole_orientation_error(nav, o_true, Rs, Rb), np.zeros(3), atol=1e-12)
    values = gtsam.Values()
    values.insert(X, nav)
    values.insert(D, o)
    f = sole_orientation_factor(X, D, Rs, Rb, 0.02)
    assert f.error(values) == pytest.approx(0.5 * e @ e / 0.02 ** 2, rel=1e-9)
