"""Kinematics readings referred to the keyframe: the IMU track and the window average against the truth."""
import numpy as np
import pytest

from drs_smoother.evaluation import groundtruth_at
from drs_smoother.inekf.inputs import kinematics_from_log, surface_at
from drs_smoother.inekf.contact_models.support_foot import support_schedule
from drs_smoother.lie import so3_log
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.sim.sensors import SensorConfig
from drs_smoother.smoother.kinematics_window import imu_track, window_measurement

NOISE_FREE = SensorConfig(gyro=0, accel=0, encoder=0, foot_velocity=0, surface_orientation=0, jitter_s=0)


@pytest.fixture(scope="module")
def clean():
    log = simulate(SimConfig(duration_s=3.0, seed=4, sensors=NOISE_FREE))[0]
    kin = kinematics_from_log(log, 1e-3)
    track = imu_track(log.imu.t, log.imu.gyro_base, log.imu.accel_base, kin.t)
    return log, kin, track


def test_imu_track_relative_motion_is_the_true_one(clean):
    """Over 20 ms: dR = R_k^T R_j and dp = R_k^T (p_j - p_k - v_k tau - g tau^2 / 2)."""
    log, kin, track = clean
    truth = groundtruth_at(log.groundtruth, kin.t)
    g = np.asarray(log.metadata.gravity)
    k = np.arange(100, len(kin.t), 37)
    j = k - 10
    tau = (kin.t[j] - kin.t[k])[:, None]
    dR_true = np.swapaxes(truth.R[k], -1, -2) @ truth.R[j]
    dR = np.swapaxes(track.R[k], -1, -2) @ track.R[j]
    assert np.max(np.linalg.norm(so3_log(np.swapaxes(dR_true, -1, -2) @ dR), axis=-1)) < 1e-6
    dp_true = np.einsum("nji,nj->ni", truth.R[k], truth.p[j] - truth.p[k] - truth.v[k] * tau - 0.5 * g * tau**2)
    dp = np.einsum("nji,nj->ni", track.R[k], track.p[j] - track.p[k] - track.v[k] * tau)
    assert np.max(np.abs(dp - dp_true)) < 1e-6


def test_window_average_is_the_keyframe_kinematics(clean):
    """Ten noise-free readings before each keyframe, referred to it: R_k^T (d_k - p_k - v_k tau) to 0.1 mm,
    and the averaged sole normal is the surface normal seen from the base."""
    log, kin, track = clean
    sched = support_schedule(kin.t, log.contacts.t, log.contacts.in_contact, 0.02)
    truth = groundtruth_at(log.groundtruth, kin.t)
    feet = log.groundtruth_feet
    n_s = surface_at(log, kin.t).normal
    g = np.asarray(log.metadata.gravity)
    checked = 0
    for k in range(200, len(kin.t), 25):
        idx = np.arange(k - 9, k + 1)
        f = sched.support[k]
        if f < 0 or np.any(sched.support[idx] != f) or np.any(sched.action[idx[1:]] != 0):
            continue
        d = np.stack([np.interp(kin.t[[idx[0], k]], feet.t, feet.p_world_sole[:, f, c]) for c in range(3)], axis=1)
        v_contact = (d[1] - d[0]) / (kin.t[k] - kin.t[idx[0]])
        w = window_measurement(track, kin.t, k, idx, kin.p_base_sole[idx, f], kin.cov_pos[idx, f], truth.R[k], g,
                               v_contact, kin.n_base_sole[idx, f], n_s[idx], np.ones(len(idx)))
        expected = truth.R[k].T @ (d[1] - truth.p[k] - truth.v[k] * w.tau_s)
        np.testing.assert_allclose(w.p_base_sole, expected, atol=1e-4)
        assert abs(w.tau_s + 4.5 * np.median(np.diff(kin.t))) < 1e-6
        assert np.linalg.norm(truth.R[k] @ w.n_base_sole - w.n_world_surface) < 1e-4
        C = kin.cov_pos[k, f] / 10                                       # independent readings: C / N
        np.testing.assert_allclose(w.cov, C, atol=0.02 * np.max(np.diag(C)))
        assert w.rot_var == pytest.approx(0.1) and w.n == 10
        checked += 1
    assert checked > 20


def test_keyframe_window_is_the_track_and_window_of_its_readings():
    """The graph's one-call window (keyframe_window: gathering, bias-corrected track over the IMU samples around
    the readings, the surface's normals) equals imu_track + window_measurement of the same readings, with and
    without sole normals, on a noisy log with an IMU bias."""
    from drs_smoother.inekf.histories import SurfaceHistory
    from drs_smoother.smoother.kinematics_window import keyframe_window
    log = simulate(SimConfig(duration_s=2.0, seed=7))[0]
    kin = kinematics_from_log(log, 1e-3)
    surface = SurfaceHistory(np.asarray(log.metadata.gravity))
    s = log.surface
    surface.extend(s.t, s.p_world_surface, s.quat_world_surface_wxyz, s.v_world_surface, s.w_world_surface)
    bias = np.array([0.01, -0.02, 0.005, 0.1, -0.05, 0.2])
    imu_t, gyro, accel = log.imu.t, log.imu.gyro_base, log.imu.accel_base
    g, extra, R_k, v_c = np.asarray(log.metadata.gravity), 1e-6 * np.eye(3), np.eye(3), np.array([0.1, 0.0, -0.02])
    for j, foot in ((300, 0), (517, 1), (800, 0)):
        idx = np.arange(j - 9, j + 1)
        t_q = np.append(kin.t[idx], kin.t[j])
        lo = max(int(np.searchsorted(imu_t, t_q.min(), side="right")) - 1, 0)
        hi = min(int(np.searchsorted(imu_t, t_q.max(), side="right")) + 1, len(imu_t))
        track = imu_track(imu_t[lo:hi], gyro[lo:hi] - bias[:3], accel[lo:hi] - bias[3:], t_q)
        rot_var = np.trace(kin.cov_rot[idx, foot], axis1=1, axis2=2) / 3 + 0.01
        ref = window_measurement(track, t_q, len(idx), np.arange(len(idx)), kin.p_base_sole[idx, foot],
                                 kin.cov_pos[idx, foot] + extra, R_k, g, v_c, kin.n_base_sole[idx, foot],
                                 surface.normals_at(kin.t[idx]), rot_var)
        got = keyframe_window(imu_t, gyro, accel, bias, kin.t, idx, j, foot, kin.p_base_sole, kin.cov_pos, extra, R_k,
                              g, v_c, kin.n_base_sole, kin.cov_rot, 0.01, surface)
        for name in ("p_base_sole", "cov", "tau_s", "n_base_sole", "n_world_surface", "rot_var"):
            np.testing.assert_allclose(getattr(got, name), getattr(ref, name), rtol=1e-12, atol=1e-15, err_msg=name)
        plain = keyframe_window(imu_t, gyro, accel, bias, kin.t, idx, j, foot, kin.p_base_sole, kin.cov_pos, extra, R_k,
                                g, v_c)
        np.testing.assert_allclose(plain.p_base_sole, ref.p_base_sole, rtol=1e-12, atol=1e-15)
        assert plain.n_base_sole is None and plain.n == got.n == 10
