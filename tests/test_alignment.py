"""Scores that mean something on a real robot: attitude errors that do not depend on the IMU's mounting, the
estimator's world aligned to the truth's (none / position / first / se3, against evo), a motion-capture velocity
that is noise, estimates that outrun the ground truth, and the iCub walk scored by `evaluate` and `study`."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from drs_smoother.alignment import default_alignment
from drs_smoother.cli import main
from drs_smoother.errors import DrsError
from drs_smoother.estimates import estimate_from_arrays, read_estimate_csv, write_estimate_csv
from drs_smoother.evaluation import (attitude_errors, groundtruth_at, reference_velocity, trajectory_errors,
                                     truth_overlap)
from drs_smoother.lie import so3_exp
from drs_smoother.logs import read_log
from drs_smoother.sim import SimConfig, simulate

ICUB = Path(__file__).resolve().parents[1] / "data" / "icub-walk-1m"


def test_a_pure_heading_error_of_a_rotated_imu_is_heading_and_no_tilt():
    """The IMU mounted turned 90 deg about two axes: an estimate off by 7 deg about the world's vertical scores 7 deg
    of heading and no tilt, roll or pitch (the body-frame Euler angles of R_true^T R_est call most of it roll)."""
    log = simulate(SimConfig(scenario="ship", duration_s=2.0, seed=1, imu_mount=(90.0, 90.0, 0.0, 0.0, 0.0, 0.0)))[0]
    truth = groundtruth_at(log.groundtruth, log.groundtruth.t)
    R_est = so3_exp(np.radians([0.0, 0.0, 7.0])) @ truth.R
    _, rpy, tilt = attitude_errors(R_est, truth.R)
    np.testing.assert_allclose(np.degrees(rpy[:, 2]), 7.0, atol=1e-9)
    assert np.degrees(np.abs(rpy[:, :2])).max() < 1e-9 and np.degrees(tilt).max() < 1e-5
    body = Rotation.from_matrix(np.swapaxes(truth.R, 1, 2) @ R_est).as_euler("xyz", degrees=True)
    assert np.abs(body[:, :2]).max() > 5.0                # what the body-frame angles made of it
    err = trajectory_errors(R_est, truth.v, truth.p, truth, align="none")
    assert np.allclose(np.degrees(err.rpy[:, 2]), 7.0) and np.degrees(err.tilt).max() < 1e-5
    # "first" aligns the heading away; "none" keeps it
    assert np.abs(trajectory_errors(R_est, truth.v, truth.p, truth, align="first").rpy[:, 2]).max() < 1e-9


def _turned_copy(seed=4):
    log = simulate(SimConfig(scenario="flat", duration_s=3.0, seed=seed))[0]
    truth = groundtruth_at(log.groundtruth, log.groundtruth.t)
    Rw, tw = so3_exp(np.array([0.0, 0.0, 1.1])), np.array([2.0, -1.0, 0.3])      # the same gravity: a turn
    noise = np.random.default_rng(seed).normal(scale=0.003, size=truth.p.shape)
    R_est = np.swapaxes(Rw, 0, 1) @ truth.R
    p_est = (truth.p - tw + noise) @ Rw            # the truth seen from a turned, shifted world, plus noise
    return log, truth, R_est, truth.v @ Rw, p_est


def test_se3_alignment_and_its_ate_match_evo():
    from evo.core import metrics, sync
    from evo.core.trajectory import PoseTrajectory3D
    log, truth, R_est, v_est, p_est = _turned_copy()
    err = trajectory_errors(R_est, v_est, p_est, truth, align="se3")
    ours = float(np.sqrt(np.mean(np.sum(err.dp_drift ** 2, axis=1))))
    quat = lambda R: Rotation.from_matrix(R).as_quat()[:, [3, 0, 1, 2]]           # noqa: E731
    ref = PoseTrajectory3D(truth.p, quat(truth.R), truth.t)
    est = PoseTrajectory3D(p_est, quat(R_est), truth.t)
    ref, est = sync.associate_trajectories(ref, est)
    est.align(ref, correct_scale=False)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    assert ours == pytest.approx(ape.get_statistic(metrics.StatisticsType.rmse), rel=1e-6)
    assert 0.004 < ours < 0.0065                         # the noise (3 mm per axis), not the turn and shift
    assert np.degrees(np.abs(err.rpy[:, 2])).max() < 0.5 and np.linalg.norm(err.dv, axis=1).max() < 5e-3


def test_first_pose_alignment_takes_out_the_start_only():
    log, truth, R_est, v_est, p_est = _turned_copy()
    err = trajectory_errors(R_est, v_est, p_est, truth, align="first")
    assert np.linalg.norm(err.dp_drift[0]) < 1e-12 and np.degrees(np.abs(err.rpy[0, 2])) < 1e-9
    raw = trajectory_errors(R_est, v_est, p_est, truth, align="none")
    assert np.degrees(np.abs(raw.rpy[:, 2])).min() > 60 and np.linalg.norm(raw.dp_drift, axis=1).min() > 1.0


def test_the_default_alignment_follows_what_the_log_observes():
    flat = simulate(SimConfig(scenario="flat", duration_s=2.0, seed=1))[0]
    ship = simulate(SimConfig(scenario="ship", duration_s=2.0, seed=1))[0]
    assert default_alignment(flat, False)[0] == "first" and default_alignment(flat, True)[0] == "none"
    assert default_alignment(ship, False)[0] == "position"                    # heading observable, position not
    assert default_alignment(replace(ship, foot_velocity=None), False)[0] == "none"   # v~d from the twist: both


def test_a_motion_capture_velocity_that_is_noise_is_replaced_by_the_positions_derivative():
    log = simulate(SimConfig(scenario="flat", duration_s=4.0, seed=2))[0]
    gt = log.groundtruth
    same, note = reference_velocity(gt)
    assert same is gt and note is None                                       # the simulator's exact velocity
    k = slice(None, None, 5)                                                  # motion capture at 100 Hz
    mocap = replace(gt, t=gt.t[k], p_world_base=gt.p_world_base[k], quat_world_base_wxyz=gt.quat_world_base_wxyz[k],
                    v_world_base=gt.v_world_base[k])
    stamps = mocap.t + np.random.default_rng(0).normal(scale=1.5e-3, size=len(mocap.t))  # jittery stamps
    v_fd = np.vstack([np.diff(mocap.p_world_base, axis=0) / np.diff(stamps)[:, None], [[0.0, 0.0, 0.0]]])
    v_fd[-1] = v_fd[-2]                                                        # a forward difference of them
    out, note = reference_velocity(replace(mocap, v_world_base=v_fd))
    gt = mocap
    assert note is not None and "positions' derivative" in note
    rms = lambda x: float(np.sqrt(np.mean(np.sum(x ** 2, axis=1))))         # noqa: E731
    assert rms(v_fd - gt.v_world_base) > 0.05 and rms(out.v_world_base - gt.v_world_base) < 0.02


def test_an_estimate_past_the_ground_truths_end_is_scored_on_the_overlap(tmp_path):
    log = simulate(SimConfig(scenario="flat", duration_s=3.0, seed=3))[0]
    gt = log.groundtruth
    t = np.arange(gt.t[0], gt.t[-1] + 0.02, 0.002)
    truth = groundtruth_at(gt, np.clip(t, gt.t[0], gt.t[-1]))
    est = estimate_from_arrays(t, truth.R, truth.v, truth.p)
    kept, note = truth_overlap(est, gt)
    assert len(kept.t) < len(t) and kept.t[-1] <= gt.t[-1] and "left out" in note
    with pytest.raises(DrsError, match="overlap"):
        truth_overlap(replace(est, t=est.t + 2.5), gt)


@pytest.fixture(scope="module")
def icub_filtered(tmp_path_factory):
    out = tmp_path_factory.mktemp("icub") / "e.csv"
    assert main(["filter", str(ICUB), "-o", str(out)]) == 0
    return out


def test_evaluate_on_the_icub_walk_agrees_with_an_independent_computation(icub_filtered, capsys):
    """Tilt from the gravity directions seen from the base, the final position error after turning and shifting the
    first pose onto the truth's, written here with scipy's slerp: within 0.01 deg and 1 mm of `evaluate`'s."""
    capsys.readouterr()
    assert main(["evaluate", str(ICUB), str(icub_filtered), "--json"]) == 0
    out = capsys.readouterr()
    got = json.loads(out.out)
    assert "aligned to the truth's by 'first'" in out.err and "positions' derivative" in out.err
    est, gt = read_estimate_csv(icub_filtered), read_log(ICUB).groundtruth
    R_t = Slerp(gt.t, Rotation.from_quat(gt.quat_world_base_wxyz[:, [1, 2, 3, 0]]))(est.t).as_matrix()
    p_t = np.stack([np.interp(est.t, gt.t, gt.p_world_base[:, c]) for c in range(3)], axis=1)
    R_e = Rotation.from_quat(est.quat_world_base_wxyz[:, [1, 2, 3, 0]]).as_matrix()
    cosang = np.einsum("ni,ni->n", R_e[:, 2, :], R_t[:, 2, :])
    after = est.t >= est.t[0] + 5.0
    tilt = np.degrees(np.sqrt(np.mean(np.arccos(np.clip(cosang[after], -1, 1)) ** 2)))
    yaw = lambda R: np.arctan2(R[1, 0], R[0, 0])                              # noqa: E731
    c, s = np.cos(yaw(R_t[0]) - yaw(R_e[0])), np.sin(yaw(R_t[0]) - yaw(R_e[0]))
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    final = np.linalg.norm(Rz @ (est.p_world_base[-1] - est.p_world_base[0]) + p_t[0] - p_t[-1])
    assert abs(got["rmse_tilt_deg"] - tilt) < 0.01 and abs(got["final_position_drift_m"] - final) < 1e-3
    assert got["rmse_tilt_deg"] < 1.0 and got["final_position_drift_m"] < 0.045
    assert got["rmse_v_m_s"] < 0.15 and got["ate_m"] < 0.05                   # against the positions' derivative


def test_the_study_on_the_icub_walk_runs_every_estimator_under_a_degree_and_a_half_of_tilt():
    from drs_smoother.study import StudyConfig, run_study
    from drs_smoother.sources import resolve_camera
    log, _ = resolve_camera(read_log(ICUB))
    gt, _ = reference_velocity(log.groundtruth)
    log = replace(log, groundtruth=gt)
    kind, _ = default_alignment(log, False)
    study = run_study(log, StudyConfig(scenario="icub", duration_s=12.0, trials=2, align=kind), workers=1)
    tilts = {}
    for r in study.results:
        assert not r.note.startswith("failed"), (r.estimator, r.note)
        tilts[r.estimator] = max(tilts.get(r.estimator, 0.0), r.summary["rmse_tilt_deg"])
        if r.estimator == "gtsam-legged-fls":     # indeterminate with a keyframe every 2 IMU samples: said, and run at 25 Hz
            assert "with a keyframe every 2 IMU samples" in r.note and "contacts at 25 Hz" in r.note, r.note
    assert len(tilts) == 7 and max(tilts.values()) < 1.5, tilts


def test_report_aligns_as_evaluate_does(icub_filtered, tmp_path, capsys):
    """`report --align se3` scores the estimate as `evaluate --align se3`: the alignment said, the same ATE."""
    assert main(["evaluate", str(ICUB), str(icub_filtered), "--json", "--align", "se3"]) == 0
    ate = json.loads(capsys.readouterr().out)["ate_m"]
    assert main(["report", str(ICUB), str(icub_filtered), "-o", str(tmp_path / "r.html"), "--align", "se3"]) == 0
    page = (tmp_path / "r.html").read_text()
    assert "aligned to the truth's</th><td>se3 (turned" in page and f"<td>{ate:.3f}</td>" in page
    assert ate < 0.02                                         # score_real.py's SE(3) ATE: 0.010 m
