"""evaluation.euler_zyx and evaluation.groundtruth_at against SciPy (independent references)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from drs_smoother.errors import DrsError
from drs_smoother.evaluation import euler_zyx, groundtruth_at
from drs_smoother.streams import GroundTruth


def _angle_between(Ra, Rb):
    """(N,) angle (rad) of Ra^T Rb, by SciPy."""
    return np.linalg.norm(Rotation.from_matrix(np.swapaxes(Ra, -1, -2) @ Rb).as_rotvec(), axis=-1)


# --------------------------------------------------------------------------- euler_zyx

def test_euler_zyx_equals_scipy_on_random_rotations():
    """SciPy's intrinsic 'ZYX' gives [yaw, pitch, roll] with R = Rz(yaw) Ry(pitch) Rx(roll);
    euler_zyx returns [roll, pitch, yaw]. Away from pitch = +-90 deg the angles are unique."""
    rot = Rotation.random(2000, random_state=np.random.default_rng(11))
    R = rot.as_matrix()
    ours = euler_zyx(R)
    ref = rot.as_euler("ZYX")[:, ::-1]
    assert np.all(np.abs(ref[:, 1]) < np.pi / 2)          # every sample has a unique answer
    np.testing.assert_allclose(ours, ref, atol=1e-9)
    # batched over leading axes the same
    np.testing.assert_allclose(euler_zyx(R.reshape(40, 50, 3, 3)), ours.reshape(40, 50, 3), atol=0)


def test_euler_zyx_on_known_angles():
    """Hand-built Rz(yaw) Ry(pitch) Rx(roll) with angles in the principal ranges."""
    rng = np.random.default_rng(12)
    rpy = np.column_stack([rng.uniform(-np.pi, np.pi, 500), rng.uniform(-1.5, 1.5, 500),
                           rng.uniform(-np.pi, np.pi, 500)])
    R = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
    np.testing.assert_allclose(euler_zyx(R), rpy, atol=1e-9)


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("offset_rad", [1e-2, 1e-4, 1e-6])
def test_euler_zyx_near_gimbal_lock_rebuilds_the_rotation(sign, offset_rad):
    """Near pitch = +-90 deg roll and yaw are only determined as a combination: compare the
    rotation rebuilt from the returned angles (by SciPy) with the input."""
    rng = np.random.default_rng(13)
    n = 300
    pitch = sign * (np.pi / 2 - offset_rad * rng.uniform(0.5, 1.5, n))
    ypr = np.column_stack([rng.uniform(-np.pi, np.pi, n), pitch, rng.uniform(-np.pi, np.pi, n)])
    R = Rotation.from_euler("ZYX", ypr).as_matrix()
    rpy = euler_zyx(R)
    rebuilt = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
    assert np.max(_angle_between(R, rebuilt)) < 1e-8
    np.testing.assert_allclose(rpy[:, 1], pitch, atol=1e-7)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_euler_zyx_at_gimbal_lock_rebuilds_the_rotation(sign):
    rng = np.random.default_rng(14)
    n = 200
    ypr = np.column_stack([rng.uniform(-np.pi, np.pi, n), np.full(n, sign * np.pi / 2),
                           rng.uniform(-np.pi, np.pi, n)])
    R = Rotation.from_euler("ZYX", ypr).as_matrix()
    rebuilt = Rotation.from_euler("ZYX", euler_zyx(R)[:, ::-1]).as_matrix()
    assert np.max(_angle_between(R, rebuilt)) < 1e-6


# --------------------------------------------------------------------------- groundtruth_at

def _smooth_groundtruth(n=300, seed=15):
    """A GroundTruth (logs.py) of n samples at irregular times: a smooth random rotation
    (sum of sinusoids in the rotation vector, up to ~0.2 rad between samples), random smooth
    p and v, and quaternions with random signs (both q and -q are valid in groundtruth.csv)."""
    rng = np.random.default_rng(seed)
    t = 2.0 + np.cumsum(rng.uniform(0.005, 0.015, n))
    amp, freq, phase = rng.normal(size=(3, 3)), rng.uniform(0.5, 2.0, (3, 3)), rng.uniform(0, 2 * np.pi, (3, 3))
    rotvec = np.stack([np.sum(amp[i] * np.sin(2 * np.pi * freq[i] * t[:, None] + phase[i]), axis=1)
                       for i in range(3)], axis=1)
    rot = Rotation.from_rotvec(rotvec)
    q_xyzw = rot.as_quat()
    q_wxyz = np.column_stack([q_xyzw[:, 3], q_xyzw[:, :3]]) * rng.choice([-1.0, 1.0], (n, 1))
    p = np.column_stack([np.sin(t), np.cos(2 * t), 0.1 * t]) + rng.normal(0, 0.01, (n, 3))
    v = np.column_stack([np.cos(t), -2 * np.sin(2 * t), np.full(n, 0.1)]) + rng.normal(0, 0.01, (n, 3))
    gt = GroundTruth(t, p, q_wxyz, v)
    step = _angle_between(rot.as_matrix()[:-1], rot.as_matrix()[1:])
    assert 0.05 < step.max() < 0.5                       # linear interpolation of matrices would show
    return gt, rot


def test_groundtruth_at_between_samples_is_interp_and_slerp():
    gt, rot = _smooth_groundtruth()
    rng = np.random.default_rng(16)
    t = np.sort(rng.uniform(gt.t[0], gt.t[-1], 1000))
    out = groundtruth_at(gt, t)
    np.testing.assert_array_equal(out.t, t)
    for k in range(3):
        np.testing.assert_allclose(out.p[:, k], np.interp(t, gt.t, gt.p_world_base[:, k]), atol=1e-12)
        np.testing.assert_allclose(out.v[:, k], np.interp(t, gt.t, gt.v_world_base[:, k]), atol=1e-12)
    R_ref = Slerp(gt.t, rot)(t).as_matrix()
    assert np.max(_angle_between(out.R, R_ref)) < 1e-10
    # the result is a rotation matrix
    np.testing.assert_allclose(np.swapaxes(out.R, -1, -2) @ out.R, np.broadcast_to(np.eye(3), out.R.shape),
                               atol=1e-12)


def test_groundtruth_at_sample_times_returns_the_samples():
    """Exactly at the stamps: all of them (gt.t itself) and a subset of them (the interpolating path)."""
    gt, rot = _smooth_groundtruth()
    R_samples = Rotation.from_quat(np.column_stack([gt.quat_world_base_wxyz[:, 1:],
                                                    gt.quat_world_base_wxyz[:, :1]])).as_matrix()
    full = groundtruth_at(gt, gt.t.copy())
    sub_idx = np.r_[0, np.sort(np.random.default_rng(17).choice(np.arange(1, len(gt.t) - 1), 40, replace=False)),
                    len(gt.t) - 1]
    sub = groundtruth_at(gt, gt.t[sub_idx])
    for out, idx in ((full, np.arange(len(gt.t))), (sub, sub_idx)):
        np.testing.assert_allclose(out.p, gt.p_world_base[idx], atol=1e-12)
        np.testing.assert_allclose(out.v, gt.v_world_base[idx], atol=1e-12)
        np.testing.assert_allclose(out.R, R_samples[idx], atol=1e-12)
        np.testing.assert_allclose(out.R, rot.as_matrix()[idx], atol=1e-12)


def test_groundtruth_at_outside_its_span_raises_with_the_span():
    """Documented: times must lie inside the ground truth's span (1e-9 s of slack at both ends);
    outside, a DrsError naming both spans; within the slack the end sample is held."""
    gt, _ = _smooth_groundtruth()
    inside = np.linspace(gt.t[0], gt.t[-1], 50)
    for bad in (np.r_[gt.t[0] - 1e-6, inside[1:]], np.r_[inside[:-1], gt.t[-1] + 1e-6],
                np.r_[gt.t[0] - 5.0, inside], gt.t[-1] + np.array([1.0, 2.0])):
        with pytest.raises(DrsError, match=r"groundtruth\.csv covers \[.*\] s, the estimate \[.*\] s"):
            groundtruth_at(gt, bad)
    edge = groundtruth_at(gt, np.array([gt.t[0] - 5e-10, gt.t[-1] + 5e-10]))
    np.testing.assert_allclose(edge.p, gt.p_world_base[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(edge.v, gt.v_world_base[[0, -1]], atol=1e-12)
    R_ends = Rotation.from_quat(np.column_stack([gt.quat_world_base_wxyz[[0, -1], 1:],
                                                 gt.quat_world_base_wxyz[[0, -1], :1]])).as_matrix()
    np.testing.assert_allclose(edge.R, R_ends, atol=1e-12)


def test_the_position_on_the_surface_is_the_error_in_the_surface_frame():
    """evaluate's position on the surface: estimate minus truth rotated into the surface frame, without
    alignment (a 10 cm error along the deck's x axis reads 0.1 m along surface x, whatever its yaw)."""
    from types import SimpleNamespace
    from drs_smoother.evaluation import TruthAt, surface_position_errors
    from drs_smoother.lie import rotation_to_quat_wxyz, so3_exp
    t = np.linspace(0.0, 10.0, 101)
    R_s = np.stack([so3_exp(np.array([0.1 * np.sin(x), 0.05, 0.3 * x])) for x in t])
    surface = SimpleNamespace(t=t, quat_world_surface_wxyz=rotation_to_quat_wxyz(R_s),
                              p_world_surface=np.c_[t, 2 * t, np.zeros_like(t)])
    truth = TruthAt(t, np.broadcast_to(np.eye(3), (101, 3, 3)), np.zeros((101, 3)), np.c_[t, t, t])
    offset = np.einsum("nij,j->ni", R_s, [0.1, 0.0, 0.0])         # 10 cm along surface x
    est = SimpleNamespace(t=t, p_world_base=truth.p + offset)
    out = surface_position_errors(est, truth, surface, settle_s=2.0)
    assert abs(out["rmse_p_surface_m"] - 0.1) < 1e-12
    np.testing.assert_allclose(out["rmse_p_surface_xyz_m"], [0.1, 0.0, 0.0], atol=1e-12)


def test_chi2_quantile_is_scipy_stats_chi2_ppf_bit_for_bit():
    from scipy.stats import chi2

    from drs_smoother.evaluation import chi2_quantile
    probs = np.array([1e-6, 0.025, 0.05, 0.5, 0.95, 0.975, 1 - 1e-6])
    for dof in (1, 5, 6, 9, 15, 60, 900):
        assert np.array_equal(chi2_quantile(probs, dof), chi2.ppf(probs, dof))
        assert chi2_quantile(0.95, dof) == chi2.ppf(0.95, dof)


@pytest.mark.parametrize("n, window, dt", [(50, 5, 0.01), (1000, 51, 0.002), (200, 11, 0.1), (7, 5, 1.0),
                                           (12, 11, 0.004)])
def test_the_quadratic_fit_derivative_is_scipys_savitzky_golay(n, window, dt):
    from scipy.signal import savgol_filter

    from drs_smoother.evaluation import quadratic_fit_derivative
    rng = np.random.default_rng(window)
    x = np.cumsum(rng.normal(size=(n, 3)), axis=0) + rng.normal(size=(n, 3))
    ours = quadratic_fit_derivative(x, window, dt)
    scipys = savgol_filter(x, window, 2, deriv=1, delta=dt, axis=0, mode="interp")
    assert np.allclose(ours, scipys, rtol=0, atol=1e-12 * np.abs(scipys).max())


def test_scoring_an_estimate_imports_neither_scipy_stats_nor_scipy_signal(tmp_path):
    """A second of imports at every command that scores (evaluate, report, demo, study): none of it is needed."""
    import subprocess
    import sys
    code = ("import sys, numpy as np; from drs_smoother.evaluation import chi2_band, reference_velocity, summarize; "
            "from drs_smoother.streams import GroundTruth; "
            "t = np.arange(0, 2, 0.01); p = np.stack([t, 0 * t, 0 * t], 1); q = np.tile([1.0, 0, 0, 0], (len(t), 1)); "
            "v = np.random.default_rng(0).normal(size=p.shape); "
            "gt, note = reference_velocity(GroundTruth(t, p, q, v)); chi2_band(6); assert note; "
            "print(sorted(m for m in sys.modules if m.startswith(('scipy.stats', 'scipy.signal'))))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip() == "[]"


def test_the_quadratic_fit_derivative_refuses_what_it_cannot_fit():
    from drs_smoother.evaluation import quadratic_fit_derivative
    x = np.zeros((20, 3))
    for bad_x, window in ((x, 6), (x, 1), (x, 21), (np.zeros(20), 5)):
        with pytest.raises(ValueError, match="odd window"):
            quadratic_fit_derivative(bad_x, window, 0.01)


def test_a_mocap_log_with_bunched_stamps_is_left_as_it_is_not_refused():
    """Stamps bunched 0.1 us apart: the median interval gives a window of 101 samples, but the regular grid over the
    log's span holds 91 points: too short to judge, the truth is kept (it used to fail inside the fit)."""
    from drs_smoother.evaluation import reference_velocity
    from drs_smoother.streams import GroundTruth
    t = np.r_[0, np.cumsum(np.r_[np.full(90, 0.001), np.full(20, 1e-7)])]
    p = np.stack([t, 0 * t, 0 * t], 1)
    gt = GroundTruth(t, p, np.tile([1.0, 0, 0, 0], (len(t), 1)), np.zeros_like(p))
    same, note = reference_velocity(gt)
    assert same is gt and note is None
