"""The flat foot in the filter (FilterConfig.flat_feet, `filter --flat-feet`): the support sole's world rotation
Rf in the state. Its measurement rows by central differences of the innovation on the right-invariant error,
the invariant form (H the same for every state), the group-affine dynamics dRf/dt = w_s^ Rf and its
log-linear error, the retraction, the reset at a new support, and whole runs: the rotation follows the truth,
the streaming calls equal the log runner, the heading's variance is held through stances, settings refused."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from drs_smoother.errors import DrsError, SettingError
from drs_smoother.inekf import FilterConfig, OnlineFilter, run_filter
from drs_smoother.inekf import kernel
from drs_smoother.lie import so3_exp, so3_log
from drs_smoother.logs import read_log
from filter_helpers import streamed_estimates

ICUB = Path(__file__).resolve().parents[1] / "data" / "icub-walk-1m"
N_STATES = 15           # [R, v, p, d, f]: one contact column, then the flat foot's


def _random_rotation(rng):
    return so3_exp(rng.normal(size=3))


def _rows(R_hat, Rf_hat, bR, cov_rot, use_normal, n_s, tilt_var=1e-6, surface_var=1e-6, P=None):
    from drs_smoother.inekf.kinds.kinematics import plane_basis_of
    B = plane_basis_of(n_s)
    P = np.zeros((1, N_STATES, N_STATES)) if P is None else P[None]
    return kernel.flat_foot_models(R_hat[None], Rf_hat[None, None], P, 1, bR, cov_rot, tilt_var, use_normal,
                                   n_s, n_s.copy(), B, surface_var)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("use_normal", [False, True])
def test_the_rows_are_minus_h_times_the_error_by_central_differences(seed, use_normal):
    """z(xi) for the estimate Exp(xi) X of a true state whose kinematics are exact (the sole flat on the surface):
    dz/dxi at 0 is -H (Hartley's convention), in the base rotation's and the foot rotation's columns only."""
    rng = np.random.default_rng(seed)
    R, Rf = _random_rotation(rng), _random_rotation(rng)
    bR = R.T @ Rf                               # the sole's rotation in the base frame
    n_s = Rf[:, 2].copy()                       # the surface normal the sole lies on
    cov = np.eye(3) * 1e-4
    z0, H, _ = _rows(R, Rf, bR, cov, use_normal, n_s)
    np.testing.assert_allclose(z0, 0.0, atol=1e-12)
    eps = 1e-6
    J = np.zeros((z0.shape[1], N_STATES))
    for i in range(N_STATES):
        zs = []
        for s in (1.0, -1.0):
            xi = np.zeros(N_STATES)
            xi[i] = s * eps
            zs.append(_rows(so3_exp(xi[0:3]) @ R, so3_exp(xi[12:15]) @ Rf, bR, cov, use_normal, n_s)[0][0])
        J[:, i] = (zs[0] - zs[1]) / (2 * eps)
    np.testing.assert_allclose(J, -H[0], atol=1e-8)
    assert np.all(H[0][:, 3:12] == 0.0)


@pytest.mark.parametrize("use_normal", [False, True])
def test_the_innovation_is_unbiased_to_second_order_under_a_wide_heading(use_normal):
    """An unknown heading (0.4 rad; the base's and the sole's errors nearly equal: a sole taken from the base before
    the surface turned by 0.1 rad), truths drawn around the estimate (X = Exp(-xi) X^, xi ~ N(0, P)): the mean of
    the first-order innovation is biased by its second order (a fifth of the heading's one-sigma signal, in every
    sample); less its second-order mean (the rows' z under P) it is unbiased to a tenth of that."""
    rng = np.random.default_rng(12)
    R_hat, Rf_hat = _random_rotation(rng), so3_exp(np.array([0.05, -0.03, 0.8]))
    E = so3_exp(np.array([0.0, 0.1, 0.0]))                    # the surface's turn since the sole was taken
    T = np.zeros((6, 3))
    T[:3], T[3:] = np.eye(3), E                               # xi_f = E xi_R: the sole's error turned with it
    cov = np.diag([0.02, 0.02, 0.4]) ** 2
    Pg = T @ cov @ T.T + np.eye(6) * 1e-8
    P = np.zeros((N_STATES, N_STATES))
    P[np.ix_([0, 1, 2, 12, 13, 14], [0, 1, 2, 12, 13, 14])] = Pg
    raw, corrected = [], []
    for x in rng.multivariate_normal(np.zeros(6), Pg, size=20000):
        R, Rf = so3_exp(-x[:3]) @ R_hat, so3_exp(-x[3:]) @ Rf_hat       # a truth around the estimate
        bR, n_s = R.T @ Rf, Rf[:, 2].copy()                             # its exact kinematics and surface
        raw.append(_rows(R_hat, Rf_hat, bR, np.eye(3) * 1e-4, use_normal, n_s)[0][0])
        corrected.append(_rows(R_hat, Rf_hat, bR, np.eye(3) * 1e-4, use_normal, n_s, P=P)[0][0])
    bias_raw, bias = np.mean(raw, axis=0), np.mean(corrected, axis=0)
    signal = 0.4 * 0.1                                        # the heading's first-order signal, |xi| |turn|
    assert np.abs(bias_raw).max() > 0.15 * signal             # the second order: a fifth of the signal
    assert np.abs(bias).max() < 0.1 * np.abs(bias_raw).max(), (bias_raw, bias)


def test_the_rotation_rows_are_invariant():
    """H of the rotation rows is the same for every state ([-I at R, I at f]): the measurement is of the invariant
    form, its linearisation exact at any estimate."""
    rng = np.random.default_rng(5)
    Hs = []
    for _ in range(4):
        R, Rf = _random_rotation(rng), _random_rotation(rng)
        _, H, _ = _rows(R, Rf, _random_rotation(rng), np.eye(3) * 1e-4, False, np.array([0.0, 0.0, 1.0]))
        Hs.append(H[0])
    expected = np.zeros((3, N_STATES))
    expected[:, 0:3], expected[:, 12:15] = -np.eye(3), np.eye(3)
    for H in Hs:
        np.testing.assert_array_equal(H, expected)


def test_the_noise_is_the_kinematics_rotation_noise_in_the_world():
    rng = np.random.default_rng(6)
    R, Rf = _random_rotation(rng), _random_rotation(rng)
    A = rng.normal(size=(3, 3))
    cov = A @ A.T * 1e-4
    _, _, N = _rows(R, Rf, R.T @ Rf, cov, False, np.array([0.0, 0.0, 1.0]), tilt_var=2e-6)
    np.testing.assert_allclose(N[0], R @ cov @ R.T + 2e-6 * np.eye(3), atol=1e-15)


def test_the_dynamics_are_group_affine_and_the_error_log_linear():
    """f(Rf) = w^ Rf (the foot turning with the surface) satisfies f(ab) = f(a) b + a f(b) - a f(I) b, and the
    error of Rf^ = Exp(xi) Rf after the exact step Exp(w dt) is Exp(Exp(w dt) xi), whatever Rf: xi' = w^ xi."""
    from drs_smoother.lie import hat
    rng = np.random.default_rng(7)
    W = hat(rng.normal(size=3))
    a, b = _random_rotation(rng), _random_rotation(rng)
    f = lambda X: W @ X                                             # noqa: E731
    np.testing.assert_allclose(f(a @ b), f(a) @ b + a @ f(b) - a @ f(np.eye(3)) @ b, atol=1e-12)
    w, dt, xi = rng.normal(size=3), 0.01, rng.normal(size=3) * 0.1
    E = so3_exp(w * dt)
    for _ in range(3):
        Rf = _random_rotation(rng)
        err = so3_log((E @ so3_exp(xi) @ Rf) @ (E @ Rf).T)
        np.testing.assert_allclose(err, E @ xi, atol=1e-12)


def test_the_rotation_column_propagates_as_a_column_at_the_origin_turning_with_the_surface():
    """The propagation kernel on the flat foot's column (d = 0, no velocity, wl = w_s): its block of Phi is
    Exp(w_s dt) to O(dt^3), and it couples to nothing else (the covariance with the base rotation turns with it)."""
    rng = np.random.default_rng(8)
    R, v, p = _random_rotation(rng)[None], rng.normal(size=(1, 3)), rng.normal(size=(1, 3))
    d = np.zeros((1, 2, 3))
    d[0, 0] = rng.normal(size=3)
    A = rng.normal(size=(N_STATES, N_STATES))
    P0 = A @ A.T
    P = P0.copy()[None]
    w, dt = rng.normal(size=3), 1e-3
    zeros = np.zeros((1, 2, 3))
    wl = zeros.copy()
    wl[0, 1] = w
    kernel.propagate_isotropic(R, v, p, d, P, np.zeros(3), np.zeros(3), zeros, zeros, wl, dt, np.array([0, 0, -9.81]),
                               0.0, 0.0, 0.0)
    E = so3_exp(w * dt)
    np.testing.assert_allclose(P[0, 12:15, 12:15], E @ P0[12:15, 12:15] @ E.T, atol=1e-8 * np.abs(P0).max())
    np.testing.assert_allclose(P[0, 0:3, 12:15], P0[0:3, 12:15] @ E.T, atol=1e-8 * np.abs(P0).max())
    np.testing.assert_array_equal(d[0, 1], 0.0)


def test_the_retraction_turns_the_rotation_and_keeps_its_column_at_the_origin():
    rng = np.random.default_rng(9)
    R, v, p = _random_rotation(rng)[None], rng.normal(size=(1, 3)), rng.normal(size=(1, 3))
    d = np.zeros((1, 2, 3))
    d[0, 0] = rng.normal(size=3)
    Rf = _random_rotation(rng)[None, None].copy()
    delta = rng.normal(size=N_STATES) * 0.1
    ref = [a.copy() for a in (R, v, p, d[:, :1])]
    kernel.retract(ref[0], ref[1], ref[2], ref[3], np.empty((1, 0)), 0, delta[:12].copy(), np.empty((1, 0, 3, 3)))
    Rf0 = Rf[0, 0].copy()
    kernel.retract(R, v, p, d, np.empty((1, 0)), 0, delta, Rf)
    np.testing.assert_allclose(Rf[0, 0], so3_exp(delta[12:15]) @ Rf0, atol=1e-14)
    np.testing.assert_array_equal(d[0, 1], 0.0)
    for a, b in zip((R, v, p, d[:, :1]), ref):
        np.testing.assert_array_equal(a, b)


def test_a_new_support_takes_the_rotation_from_the_base():
    """reset_rotation: Rf = R^ bR_f, its error xi_R plus the kinematics noise: P_ff = P_RR + R cov R^T + tilt I,
    P_f. = P_R. (the identity of the error, as a re-initialised contact point's)."""
    rng = np.random.default_rng(10)
    R = _random_rotation(rng)[None]
    A = rng.normal(size=(N_STATES, N_STATES))
    P = (A @ A.T)[None].copy()
    P0 = P[0].copy()
    Rf = np.zeros((1, 1, 3, 3))
    bR, cov = _random_rotation(rng), np.diag([1e-4, 2e-4, 3e-4])
    kernel.reset_rotation(R, Rf, P, 1, bR, cov, 5e-6)
    np.testing.assert_allclose(Rf[0, 0], R[0] @ bR, atol=1e-15)
    np.testing.assert_allclose(P[0, 12:15, :12], P0[0:3, :12])
    np.testing.assert_allclose(P[0, 12:15, 12:15], P0[0:3, 0:3] + R[0] @ cov @ R[0].T + 5e-6 * np.eye(3), atol=1e-14)
    np.testing.assert_allclose(P[0], P[0].T)


@pytest.fixture(scope="module")
def rocking():
    from drs_smoother.sim import SimConfig, simulate
    log, _ = simulate(SimConfig(scenario="rocking-treadmill", duration_s=8.0, seed=11))
    return log


def test_the_rotation_follows_the_sole_on_a_rocking_surface(rocking):
    """At the end of a rocking-treadmill walk the state's sole rotation lies on the true surface (its normal within
    0.2 deg of the surface's: the simulated soles are flat on it) and agrees with the true base rotation times the
    sole's measured kinematics within 3 std of both (the simulated encoders give the sole's rotation ~0.7 deg of
    noise per sample)."""
    from drs_smoother.inekf import registers as rg
    from drs_smoother.inekf.inputs import kinematics_from_log, surface_at
    from drs_smoother.lie import quat_wxyz_to_rotation
    log = rocking
    cfg = FilterConfig(estimate_bias=False, flat_feet=True)
    f = OnlineFilter(log.metadata, cfg, robot=log.robot_model())
    kin = kinematics_from_log(log, f.noise["encoder"])
    f.run_log(log.without_groundtruth(), kin)
    st, si = f.state, f.registers.si
    foot, j = int(si[rg.I_SUP_CUR]), len(kin.t) - 1
    gt = log.groundtruth
    R_true = quat_wxyz_to_rotation(gt.quat_world_base_wxyz[np.searchsorted(gt.t, kin.t[j])])
    n_s = surface_at(log, kin.t[j:j + 1]).R[0][:, 2]
    assert np.degrees(np.arccos(min(1.0, st.Rf[0, 0][:, 2] @ n_s))) < 0.2
    err = so3_log(st.Rf[0, 0] @ (R_true @ kin.R_base_sole[j, foot]).T)
    std = np.sqrt(np.diag(st.P[0, 12:15, 12:15]) + np.diag(R_true @ kin.cov_rot[j, foot] @ R_true.T))
    assert np.all(np.abs(err) < 3 * std), (err, std)


def test_the_heading_variance_is_held_through_stances():
    """On a flat floor the heading is unobservable and the gyro's noise grows its variance (0.002 rad/s/sqrt(Hz)
    here); the sole's heading, measured by the kinematics and held on the floor with a turning density below the
    gyro's, slows that growth (from a known heading: 0.6 deg)."""
    from drs_smoother.inekf.config import InitialState
    from drs_smoother.lie import quat_wxyz_to_rotation
    from drs_smoother.sim import SimConfig, simulate
    log, _ = simulate(SimConfig(scenario="flat", duration_s=8.0, seed=12))
    gt, t0 = log.groundtruth, log.imu.t[0]
    i0 = np.searchsorted(gt.t, t0)
    P0 = np.diag([1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6])[None]
    init = InitialState(quat_wxyz_to_rotation(gt.quat_world_base_wxyz[i0])[None], gt.v_world_base[i0][None],
                        gt.p_world_base[i0][None], P0)
    base = FilterConfig(estimate_bias=False)
    held = replace(base, flat_feet=True, foot_turn_std_rad_sqrt_s=0.0005)
    a, b = (run_filter(log.without_groundtruth(), c, init) for c in (base, held))
    grown_a, grown_b = a.P_xi[0, -1, 2, 2] - 1e-4, b.P_xi[0, -1, 2, 2] - 1e-4
    assert 0 < grown_b < 0.8 * grown_a, (grown_a, grown_b)
    assert b.stats.updates_orientation >= a.stats.updates_orientation


def test_the_streaming_calls_equal_the_log_runner():
    """The iCub walk (joints through add_joints) streamed with the flat foot: every estimate at an IMU sample equals
    the log runner's."""
    log = read_log(ICUB).without_groundtruth()
    cfg = FilterConfig(estimate_bias=False, flat_feet=True)
    ref = run_filter(log, cfg)
    seen_t, seen_p, seen_R = streamed_estimates(OnlineFilter(log.metadata, cfg, robot=log.robot_model()), log)
    idx = np.searchsorted(ref.t, seen_t)
    np.testing.assert_allclose(seen_p, ref.p[0, idx], atol=1e-9)
    np.testing.assert_allclose(seen_R, ref.R[0, idx], atol=1e-9)
    assert not np.allclose(run_filter(log, replace(cfg, flat_feet=False)).p, ref.p, atol=1e-6)


def test_held_supports_take_the_rotation_again_when_they_resume():
    """Flags dropped in stance (the support foot held, then measured again: it may have turned in the air): with
    the flat foot the walk's sole rotation still lies on the surface at the end, and supports were held."""
    from drs_smoother.inekf.inputs import kinematics_from_log, surface_at
    from drs_smoother.sim import FalseContactConfig, SimConfig, simulate
    log, _ = simulate(SimConfig(scenario="rocking-treadmill", duration_s=8.0, seed=13,
                                 false_contacts=FalseContactConfig(share=0.05)))
    f = OnlineFilter(log.metadata, FilterConfig(estimate_bias=False, flat_feet=True), robot=log.robot_model())
    kin = kinematics_from_log(log, f.noise["encoder"])
    f.run_log(log.without_groundtruth(), kin)
    assert f.stats.contacts_held > 0
    n_s = surface_at(log, kin.t[-1:]).R[0][:, 2]
    assert np.degrees(np.arccos(min(1.0, f.state.Rf[0, 0][:, 2] @ n_s))) < 0.3


def test_settings_and_missing_rotations_are_refused():
    from drs_smoother.inekf.kinds.kinematics import KinematicsSample
    from drs_smoother.smoother.graph import SmootherConfig
    with pytest.raises(SettingError, match="FilterConfig.flat_feet"):
        FilterConfig(flat_feet=True, contacts="all")
    with pytest.raises(SettingError, match="FilterConfig.flat_feet.*smoother"):
        SmootherConfig(filter=FilterConfig(flat_feet=True))
    log = read_log(ICUB)
    p, cov = np.zeros((2, 3)), np.broadcast_to(np.eye(3) * 1e-4, (2, 3, 3))
    R = np.stack([np.eye(3), np.diag([1.0, 1.0, 1.01])])
    flat = OnlineFilter(log.metadata, FilterConfig(flat_feet=True, variant="position-only"))
    with pytest.raises(DrsError, match="R_base_sole of foot right: not a rotation"):
        flat.add_kinematics(0.0, KinematicsSample(p, None, cov, cov, None, R))
    with pytest.raises(DrsError, match=r"R_base_sole of foot left: not a rotation .*det -1"):     # a reflection
        flat.add_kinematics(0.0, KinematicsSample(p, None, cov, cov, None, -np.stack([np.eye(3)] * 2)))
    bad_cov = cov.copy()
    bad_cov[1, 0, 0] = np.nan
    with pytest.raises(DrsError, match="cov_rot of foot right: not a covariance"):
        flat.add_kinematics(0.0, KinematicsSample(p, None, cov, bad_cov, None, np.stack([np.eye(3)] * 2)))
    plain = OnlineFilter(log.metadata, FilterConfig(variant="position-only"))     # unused without it: not kept
    plain.add_kinematics(0.0, KinematicsSample(p, None, cov, cov, None, R))
    plain.add_kinematics(0.01, KinematicsSample(p, None, cov, cov, None))
    with pytest.raises(SettingError, match="foot_turn_std_rad_sqrt_s"):
        FilterConfig(foot_turn_std_rad_sqrt_s=0.0)
    log = read_log(ICUB)
    f = OnlineFilter(log.metadata, FilterConfig(flat_feet=True, variant="position-only"))
    with pytest.raises(DrsError, match="flat_feet needs the soles' rotations"):
        f.add_feet(0.0, np.zeros((2, 3)))


def test_the_command_line_runs_it(tmp_path):
    """`filter --flat-feet` is the flat foot's filter (the sidecar records it); with --contacts all, one line."""
    import json
    from drs_smoother.cli import main
    out = tmp_path / "e.csv"
    assert main(["filter", str(ICUB), "-o", str(out), "--flat-feet", "--no-bias"]) == 0
    side = json.loads((tmp_path / "e.json").read_text())
    assert side["options"]["flat_feet"] is True
    ref = run_filter(read_log(ICUB).without_groundtruth(), FilterConfig(estimate_bias=False, flat_feet=True))
    from drs_smoother.estimates import read_estimate_csv
    np.testing.assert_allclose(read_estimate_csv(out).p_world_base[-1], ref.p[0, -1], atol=1e-6)


def test_a_feet_csv_log_gives_the_rotations_or_is_refused_in_one_line(rocking, tmp_path, capsys):
    """feet.csv with the soles' quaternions runs the flat foot from them (finite, and not the estimate without it);
    without them `filter --flat-feet` is refused in one line naming the flag, and nothing is written."""
    from drs_smoother.cli import main
    from drs_smoother.lie import rotation_to_quat_wxyz
    from drs_smoother.logs import write_log
    from drs_smoother.streams import FeetStream
    log = rocking
    p, R = log.robot_model().sole_poses_batch(log.joints.q)
    with_quat = replace(log, joints=None, feet=FeetStream(log.joints.t, p, rotation_to_quat_wxyz(R)))
    cfg = FilterConfig(estimate_bias=False, flat_feet=True)
    a = run_filter(with_quat.without_groundtruth(), cfg)
    assert np.all(np.isfinite(a.p)) and not np.allclose(a.p, run_filter(with_quat.without_groundtruth(),
                                                                         replace(cfg, flat_feet=False)).p, atol=1e-6)
    no_quat = replace(with_quat, feet=FeetStream(log.joints.t, p, None))
    path = write_log(no_quat, tmp_path / "feet")
    capsys.readouterr()
    assert main(["filter", str(path), "-o", str(tmp_path / "e.csv"), "--flat-feet", "--variant", "position-only"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--flat-feet" in err[0] and "orientations" in err[0], err
    assert not (tmp_path / "e.csv").exists()
