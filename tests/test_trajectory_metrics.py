"""ATE and RPE on the TUM export against evo (evo_ape / evo_rpe defaults), the field's reference tool."""
import numpy as np
import pytest

from drs_smoother.estimates import estimate_from_arrays, write_tum
from drs_smoother.evaluation import associate, trajectory_metrics
from drs_smoother.lie import quat_wxyz_to_rotation, rotation_to_quat_wxyz, so3_exp
from drs_smoother.streams import GroundTruth


def _trajectories():
    rng = np.random.default_rng(3)
    t_gt = np.arange(0.0, 5.0, 0.002)
    p = np.stack([0.4 * t_gt, 0.1 * np.sin(t_gt), 1.0 + 0.02 * np.sin(9 * t_gt)], axis=1)
    R = so3_exp(np.stack([0.05 * np.sin(3 * t_gt), 0.03 * np.cos(2 * t_gt), 0.2 * t_gt], axis=1))
    gt = GroundTruth(t_gt, p, rotation_to_quat_wxyz(R), np.zeros_like(p))
    # estimate at 50 Hz with its own clock, a drifting position and small rotation errors
    t_est = np.arange(0.0013, 5.0, 0.02)
    k = np.searchsorted(t_gt, t_est)
    p_est = p[k] + np.cumsum(rng.normal(0, 0.002, (len(k), 3)), axis=0)
    R_est = so3_exp(rng.normal(0, 0.01, (len(k), 3))) @ R[k]
    return gt, estimate_from_arrays(t_est, R_est, np.zeros_like(p_est), p_est)


def test_association_is_nearest_within_tolerance():
    i, j = associate(np.array([0.0, 0.0104, 0.5]), np.array([0.0, 0.002, 0.02]), 0.01)
    assert i.tolist() == [0, 1] and j.tolist() == [0, 1]          # 0.5 has no partner within 0.01 s


def test_ate_and_rpe_match_evo(tmp_path):
    evo_metrics = pytest.importorskip("evo.core.metrics")
    from evo.core import sync
    from evo.tools import file_interface
    gt, est = _trajectories()
    ours = trajectory_metrics(est, gt)
    gt_est = estimate_from_arrays(gt.t, quat_wxyz_to_rotation(gt.quat_world_base_wxyz), gt.v_world_base, gt.p_world_base)
    ref = file_interface.read_tum_trajectory_file(str(write_tum(gt_est, tmp_path / "gt.tum")))
    traj = file_interface.read_tum_trajectory_file(str(write_tum(est, tmp_path / "est.tum")))
    ref, traj = sync.associate_trajectories(ref, traj, max_diff=0.01)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, traj))
    rpe = evo_metrics.RPE(evo_metrics.PoseRelation.translation_part, delta=1, delta_unit=evo_metrics.Unit.frames,
                          all_pairs=False)
    rpe.process_data((ref, traj))
    assert ours["pairs"] == ref.num_poses
    assert ours["ate_m"] == pytest.approx(ape.get_statistic(evo_metrics.StatisticsType.rmse), rel=1e-6)
    assert ours["rpe_m"] == pytest.approx(rpe.get_statistic(evo_metrics.StatisticsType.rmse), rel=1e-5)
