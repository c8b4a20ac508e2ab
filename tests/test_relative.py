"""Estimation relative to the surface from foot-mounted IMUs, without any surface data
(drs_smoother/relative.py, docs/model.md "Relative to the surface").

Measured (15 s, seed 1, foot IMUs at 400 Hz; after 10 s): velocity relative to the surface
0.034 m/s, tilt relative to it 0.13 deg, position drift from the start 0.03 m on the deck, the
ship, the platform and the rocking treadmill alike (the surface's motion is removed exactly);
the batch smoother 0.020 m/s. The seed's filter given the true surface motion: 0.028-0.034 m/s."""
from dataclasses import replace

import numpy as np
import pytest

from drs_smoother.evaluation import chi2_band, euler_zyx, nees, right_invariant_error
from drs_smoother.inekf import FilterConfig, InitialState, run_filter
from numpy_process import error_dynamics, transition
from drs_smoother.inekf.state import FilterState
from drs_smoother.lie import hat, so3_exp
from drs_smoother.relative import relative_case, relative_log, truth_in_relative_frame
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.sim.sensors import FootImuConfig, SensorConfig
from drs_smoother.smoother.batch import smooth_batch
from drs_smoother.smoother.graph import SmootherConfig
from filter_helpers import rms

NOISE_FREE = SensorConfig(gyro=0, accel=0, encoder=0, foot_velocity=0, surface_orientation=0, jitter_s=0)


def _without_surface(log):
    """What the relative estimator may see: no surface.csv, foot_velocity.csv or ground truth."""
    out = replace(log, surface=None, foot_velocity=None, groundtruth=None, groundtruth_feet=None)
    out._robot = log._robot
    return out


@pytest.mark.parametrize("scenario", ["deck", "platform"])
def test_the_virtual_imu_integrates_to_the_motion_relative_to_the_surface(scenario):
    """Noise-free: the relative log's IMU (the two IMUs' difference, gravity 0) dead-reckoned from the
    true relative state follows the base's motion in S' (mapped from surface.csv and the truth):
    the Euler, centripetal and Coriolis terms and the lever arm from the URDF are right."""
    log = simulate(SimConfig(scenario=scenario, duration_s=3.0, seed=1, sensors=NOISE_FREE,
                             foot_imu=FootImuConfig(gyro=0.0, accel=0.0)))[0]
    rel, frame = relative_log(_without_surface(log))
    t = rel.imu.t
    R_t, p_t, v_t = truth_in_relative_frame(log, frame, t)
    R, v, p = R_t[0], v_t[0], p_t[0]
    worst_v = worst_p = worst_R = 0.0
    for i in range(len(t) - 1):
        h = t[i + 1] - t[i]
        w = 0.5 * (rel.imu.gyro_base[i] + rel.imu.gyro_base[i + 1])
        acc = R @ so3_exp(0.5 * w * h) @ (0.5 * (rel.imu.accel_base[i] + rel.imu.accel_base[i + 1]))
        p, v, R = p + v * h + 0.5 * acc * h * h, v + acc * h, R @ so3_exp(w * h)
        worst_v = max(worst_v, float(np.linalg.norm(v - v_t[i + 1])))
        worst_p = max(worst_p, float(np.linalg.norm(p - p_t[i + 1])))
        worst_R = max(worst_R, float(np.linalg.norm(R_t[i + 1].T @ R - np.eye(3))))
    # measured over 3 s: deck 2 mm/s and 3 mm, platform 17 mm/s and 11 mm (its angular acceleration
    # of about 1 rad/s^2 seen through the 150 ms derivative of the foot gyro)
    assert worst_v < 0.03 and worst_p < 0.03 and worst_R < 2e-3
    # the relative log: no gravity, a still surface (the estimators then see no surface motion at all)
    assert rel.metadata.gravity.tolist() == [0.0, 0.0, 0.0] and not rel.surface.w_world_surface.any()


@pytest.fixture(scope="module")
def runs():
    """{scenario: (log, relative filter, the seed's filter given the true surface motion)}."""
    out = {}
    for scenario in ("deck", "ship", "rocking-treadmill"):
        log = simulate(SimConfig(scenario=scenario, duration_s=15.0, seed=1, foot_imu=FootImuConfig()))[0]
        rel, frame, cfg, init = relative_case(_without_surface(log), FilterConfig())
        out[scenario] = (log, frame, rel, init, run_filter(rel, cfg, init), run_filter(log, FilterConfig()))
    return out


def _relative_errors(log, frame, t, R, v, p):
    R_t, p_t, v_t = truth_in_relative_frame(log, frame, t)
    rpy = np.degrees(euler_zyx(np.swapaxes(R_t, -1, -2) @ R))
    return np.linalg.norm(v - v_t, axis=1), np.hypot(rpy[:, 0], rpy[:, 1]), np.linalg.norm(p - p_t, axis=1)


@pytest.mark.parametrize("scenario", ["deck", "ship", "rocking-treadmill"])
def test_relative_filter_targets_without_surface_data(runs, scenario):
    log, frame, rel, init, res, _ = runs[scenario]
    dv, tilt, dp = _relative_errors(log, frame, res.t, res.R[0], res.v[0], res.p[0])
    late = res.t >= 10.0
    assert rms(dv[late]) < 0.05          # velocity relative to the surface
    assert rms(tilt[late]) < 0.5         # tilt relative to the surface, deg
    assert rms(dp[late]) < 0.09          # position in S' (its gauge is the start)
    assert 0.5 < res.stats.nis_per_dof < 1.5


def test_from_the_seeds_initial_errors_plus_a_metre(runs):
    """Tilt 10 deg and 0.5 m/s off, and 1 m: tilt and velocity converge; the position in S' and the
    heading are its gauge (unobservable: the observability test below), so a metre of initial error
    stays a metre (the filter says so: its position std stays about 1 m) while the drift from it is
    that of the gauge start."""
    log, frame, rel, init, ref, _ = runs["deck"]
    cfg = FilterConfig()
    R0 = so3_exp(np.deg2rad([10.0, -10.0, 0.0])) @ init.R[0]
    v0 = init.v[0] + 0.5 * np.ones(3) / np.sqrt(3.0)
    p0 = init.p[0] + np.array([1.0, 0.0, 0.0])
    from drs_smoother.inekf.config import prior_covariance
    c = replace(cfg, init_std={**cfg.init_std, "roll_pitch": 0.2, "yaw": 1e-3, "p": 1.0})
    P0 = prior_covariance(c, R0, False, v0, p0)
    res = run_filter(rel, cfg, InitialState(R0[None], v0[None], p0[None], P0[None]))
    dv, tilt, dp = _relative_errors(log, frame, res.t, res.R[0], res.v[0], res.p[0])
    late = res.t >= 10.0
    assert rms(dv[late]) < 0.05 and rms(tilt[late]) < 0.5
    offset = res.p[0] - ref.p[0]
    assert np.linalg.norm(offset[late].mean(axis=0) - [1.0, 0.0, 0.0]) < 0.15
    assert rms(np.linalg.norm(offset[late] - offset[late].mean(axis=0), axis=1)) < 0.09
    assert res.std_world[0, -1, 6:9].min() > 0.9


def test_nees_over_20_trials_is_inside_the_chi2_band():
    """Independent sensor noise per trial (deck, 3 s), the initial velocity error drawn from the prior:
    over the observable directions (tilt relative to the surface, velocity relative to it: 5 DOF) the
    time-averaged ANEES is inside the 95 % band of 20 trials (measured 4.8; tilt 2.2 of 2, velocity 2.6
    of 3). Over all 9 (with heading and position in S', the gauge directions, whose covariance grows by
    the model's random walk) it is 6.3: not overconfident, conservative in the gauge."""
    rng = np.random.default_rng(11)
    cfg = FilterConfig(cov_every=25)
    trials, observable, full = 20, [], []
    sel = np.array([0, 1, 3, 4, 5])
    for k in range(trials):
        log = simulate(SimConfig(scenario="deck", duration_s=3.0, seed=200 + k, foot_imu=FootImuConfig()))[0]
        rel, frame, fcfg, init = relative_case(_without_surface(log), cfg)
        # the initial velocity error drawn from the prior around the true relative velocity (the rotation
        # and position errors are those of the first kinematics sample, which S' is defined by)
        v_true = truth_in_relative_frame(log, frame, rel.imu.t[:1])[2][0]
        v0 = v_true + rng.multivariate_normal(np.zeros(3), init.P0[0, 3:6, 3:6])
        res = run_filter(rel, fcfg, InitialState(init.R, v0[None], init.p, init.P0))
        idx = np.searchsorted(res.t, res.t_cov)
        R_t, p_t, v_t = truth_in_relative_frame(log, frame, res.t_cov)
        truth = type("T", (), {"R": R_t, "v": v_t, "p": p_t})
        e = right_invariant_error(res.R[0, idx], res.v[0, idx], res.p[0, idx], truth)
        P = res.P_xi[0][:, :9, :9]
        observable.append(nees(e[:, sel], P[:, sel][:, :, sel]))
        full.append(nees(e, P))
    anees = np.mean(observable, axis=0)
    lo, hi = chi2_band(5, trials)
    assert lo < anees.mean() < hi, f"time-averaged ANEES {anees.mean():.2f} outside [{lo:.2f}, {hi:.2f}]"
    assert np.max(anees) < 1.5 * hi
    assert np.mean(full) < chi2_band(9, trials)[1]


def _relative_unobservable(scenario: str) -> int:
    """Unobservable directions of the relative model over 2 s along the truth: A without gravity, H of
    the leg kinematics and of the sole normal against S''s z axis, the identity jump."""
    from drs_smoother.inekf.contact_models.support_foot import support_schedule
    cfg = SimConfig(scenario=scenario, duration_s=2.0, seed=0, sensors=NOISE_FREE, foot_imu=FootImuConfig(gyro=0.0, accel=0.0))
    log = simulate(cfg)[0]
    rel, frame = relative_log(_without_surface(log))
    t = rel.joints.t
    R_t, p_t, v_t = truth_in_relative_frame(log, frame, t)
    sched = support_schedule(t, log.contacts.t, log.contacts.in_contact, 0.02)
    rows, Phi = [], np.eye(12)
    for j in range(len(t)):
        if j > 0:
            st = FilterState(R_t[j - 1][None], v_t[j - 1][None], p_t[j - 1][None], np.zeros((1, 1, 3)), None,
                             np.zeros((1, 12, 12)))
            Phi = transition(error_dynamics(st, np.zeros((1, 1, 3)), np.zeros(3)), t[j] - t[j - 1], False)[0] @ Phi
        H = np.zeros((6, 12))
        H[0:3, 6:9], H[0:3, 9:12] = -np.eye(3), np.eye(3)
        H[3:6, 0:3] = hat(np.array([0.0, 0.0, 1.0]))
        rows.append(H @ Phi)
        assert sched.support[j] >= 0
    s = np.linalg.svd(np.vstack(rows), compute_uv=False)
    return 12 - int(np.sum(s > 1e-8 * s[0]))


@pytest.mark.parametrize("scenario", ["flat", "deck"])
def test_relative_observability_with_and_without_surface_rotation(scenario):
    """Relative to the surface the model has no gravity and is the same whether or not the surface
    rotates (the foot IMU removes its motion exactly; A without gravity and v~d does not depend on the
    trajectory, so this holds by structure, here along two of them): heading about the surface normal
    and position in S' (4 directions) are unobservable, the gauge its start fixes; velocity relative to
    the surface, tilt relative to it and the leg (d - p) are observable."""
    assert _relative_unobservable(scenario) == 4


def test_relative_batch_smoother(runs):
    log, frame, rel, init, res, _ = runs["deck"]
    sm = smooth_batch(rel, SmootherConfig(), init, covariances=False)
    dv, tilt, dp = _relative_errors(log, frame, sm.t, sm.R, sm.v, sm.p)
    late = sm.t >= 10.0
    assert rms(dv[late]) < 0.03 and rms(tilt[late]) < 0.5 and rms(dp[late]) < 0.09


def test_the_seeds_filter_given_the_true_surface_motion_beside_it(runs):
    """For the README's table: the seed's filter with surface.csv and foot_velocity.csv (world frame)."""
    for scenario, (log, frame, rel, init, res, seed_filter) in runs.items():
        from filter_helpers import errors
        t, dv, _ = errors(log, seed_filter)
        assert rms(dv[t >= 10.0]) < 0.05, scenario


def test_the_command_line_without_surface_csv(tmp_path, capsys):
    """simulate --foot-imu, surface.csv and foot_velocity.csv removed, filter and smooth --variant
    relative, then evaluate against the full log: the truth is mapped into the estimate's frame."""
    import json
    import shutil

    from drs_smoother.cli import main
    full, blind = tmp_path / "full", tmp_path / "blind"
    assert main(["simulate", str(full), "--scenario", "ship", "--duration", "4", "--foot-imu", "--seed", "4"]) == 0
    shutil.copytree(full, blind)
    (blind / "surface.csv").unlink()
    (blind / "foot_velocity.csv").unlink()
    capsys.readouterr()
    assert main(["filter", str(blind), "-o", str(blind / "est.csv")]) != 0        # the seed's needs the surface
    assert "surface.csv: missing" in capsys.readouterr().err
    for command in (["filter"], ["smooth", "--mode", "batch"]):
        out = tmp_path / f"{command[0]}.csv"
        assert main(command[:1] + [str(blind), "-o", str(out), "--variant", "relative"] + command[1:]) == 0
        err = capsys.readouterr().err
        assert "estimates relative to the surface, in the frame of the left sole" in err
        assert "used the surface twist" not in err
        frame = json.loads(out.with_suffix(".json").read_text())["options"]["frame"]
        assert frame["frame"] == "surface-relative" and frame["foot"] == "left"
        assert main(["evaluate", str(full), str(out), "--json", "--settle", "2"]) == 0
        res = capsys.readouterr()
        assert "mapped into its frame" in res.err
        assert json.loads(res.out)["rmse_v_m_s"] < 0.06


def test_late_contact_flags_never_pick_a_lifting_foot():
    """Contact flags 40 ms late (the simulator's contact delay; its double support lasts 0.1 s): the
    reference foot is the one farthest from the ends of its contact, never one the truth has lifted
    (a lag of up to half the double support is tolerated)."""
    from drs_smoother.relative import reference_feet
    from drs_smoother.sim.simulate import evaluate_truth
    from drs_smoother.sim.surface import make_surface
    sens = replace(NOISE_FREE, contact_delay_s=0.04)
    cfg = SimConfig(scenario="deck", duration_s=3.0, seed=1, sensors=sens, foot_imu=FootImuConfig(gyro=0.0, accel=0.0))
    log = simulate(cfg)[0]
    foot = reference_feet(log)
    truth = evaluate_truth(make_surface("deck"), cfg.gait, log.imu.t)
    assert truth.in_contact[np.arange(len(foot)), foot].all()
