"""The camera's base pose in the smoother: every camera factor at the true state is zero on a noise-free log,
with frames between keyframes (referred to the keyframe after them through the IMU), the IMU mounted rotated and
offset, stamps with jitter. A wrong sign of the gravity term (about 2 mm at 20 ms), a frame referred to the
wrong keyframe or a rotation error in the wrong frame shows here."""
from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from drs_smoother.inekf import FilterConfig
from drs_smoother.streams import BasePoseStream
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.sim.sensors import SensorConfig
from drs_smoother.sim.simulate import evaluate_truth, mounted, scenario_surface
from drs_smoother.smoother.batch import prepare
from drs_smoother.smoother.graph import X, SmootherConfig

NOISE_FREE = dict(gyro=0.0, accel=0.0, encoder=0.0, foot_velocity=0.0, surface_orientation=0.0)


def _truth(config: SimConfig, t: np.ndarray):
    """The IMU frame's exact (R, p, v) in the world at times t."""
    m = mounted(evaluate_truth(scenario_surface(config), config.gait, t).base, config.imu_mount)
    return m.R, m.p, m.v


@pytest.mark.parametrize("mount", [None, (120.0, 90.0, 0.0, 0.05, -0.03, 0.1)])
def test_every_camera_factor_is_zero_at_the_true_state(mount):
    cfg = SimConfig(scenario="deck", duration_s=3.0, seed=5, imu_mount=mount,
                    sensors=SensorConfig(jitter_s=2e-4, **NOISE_FREE))
    log = simulate(cfg)[0]
    rng = np.random.default_rng(1)
    t_f = np.arange(0.1, 2.9, 1 / 30.0) + 0.0071 + rng.normal(0, 2e-4, 84)       # 30 Hz, between keyframes
    R_f, p_f, _ = _truth(cfg, t_f)
    cov = np.diag([1e-6] * 3 + [1e-6] * 3)
    view = replace(log, groundtruth=None, groundtruth_feet=None,
                   camera_pose=BasePoseStream(t_f, R_f, p_f, np.broadcast_to(cov, (len(t_f), 6, 6)).copy()))
    kg, _, _ = prepare(view, SmootherConfig(filter=FilterConfig(estimate_bias=False)), None)
    assert kg.counts.camera == len(t_f)
    values = gtsam.Values(kg.values)
    R_k, p_k, v_k = _truth(cfg, np.asarray(kg.t))
    for k in range(len(kg.t)):
        values.update(X(k), gtsam.NavState(gtsam.Rot3(R_k[k]), p_k[k], v_k[k]))
    errors = []
    for i in range(kg.graph.size()):
        f = kg.graph.at(i)
        if isinstance(f, gtsam.CustomFactor) and f.dim() == 6 and len(f.keys()) == 1:
            errors.append(f.unwhitenedError(values))
    errors = np.array(errors)
    assert len(errors) == len(t_f)
    taus = np.array([t_f[n] - kg.t[np.searchsorted(kg.t, t_f[n], side="right")] for n in range(len(t_f))])
    assert np.all(taus < 0) and np.min(taus) < -0.01             # frames referred to the keyframe after them
    assert np.abs(errors[:, 3:]).max() < 2e-6, np.abs(errors[:, 3:]).max()       # m (measured 5e-7; 4.8e-5 before b turned with R_k)
    assert np.abs(errors[:, :3]).max() < 1e-5, np.abs(errors[:, :3]).max()       # rad


@pytest.mark.parametrize("surface_std", [0.0, 0.002])
def test_the_base_pose_covariance_equals_a_monte_carlo_of_its_map(surface_std):
    """PnP noise of [rvec, tvec] and the surface's orientation noise pushed through the same map (camera in the
    surface -> base in the surface -> base in the world), 40000 draws: each 3x3 block of the covariance within
    10 % (Frobenius) of the draws'. The surface's origin 20 m from the camera (the deck's centre of roll): with
    its noise the position block is the surface's lever arm, and its cross block the sign of that lever arm."""
    from drs_smoother.lie import so3_exp, so3_log
    from drs_smoother.vision.base_pose import base_pose_in_world
    rng = np.random.default_rng(7)
    rvec, t_cs = np.array([2.1, -0.3, 0.4]), np.array([3.0, -1.0, 20.0])
    A = rng.normal(size=(6, 6))
    cov_pnp = (A @ A.T + np.eye(6)) * np.sqrt(np.outer(np.r_[[1e-7] * 3, [4e-7] * 3], np.r_[[1e-7] * 3, [4e-7] * 3]))
    cov_pnp = 0.5 * (cov_pnp + cov_pnp.T)
    R_ws, p_ws = so3_exp(np.array([0.05, -0.08, 1.2])), np.array([-12.0, -14.0, 0.3])
    R_bc, p_bc = so3_exp(np.array([-1.5, 0.1, -1.4])), np.array([0.1, 0.0, 0.4])
    R_wb, p_wb, cov = base_pose_in_world(rvec, t_cs, cov_pnp, R_ws, p_ws, R_bc, p_bc, surface_std)
    n = 40_000
    x = rng.multivariate_normal(np.r_[rvec, t_cs], cov_pnp, n)
    R_cs = so3_exp(x[:, :3])                                # cv2.Rodrigues' rotation vector
    R_sb = np.swapaxes(R_cs, -1, -2) @ R_bc.T
    p_sb = -np.einsum("nji,nj->ni", R_cs, R_bc.T @ p_bc + x[:, 3:])
    R_w = so3_exp(rng.normal(0, surface_std, (n, 3))) @ R_ws if surface_std else np.broadcast_to(R_ws, (n, 3, 3))
    err = np.hstack([so3_log(R_w @ R_sb @ R_wb.T), p_ws + np.einsum("nij,nj->ni", R_w, p_sb) - p_wb])
    mc = np.cov(err.T)
    for a in (slice(0, 3), slice(3, 6)):
        for b in (slice(0, 3), slice(3, 6)):
            scale = np.sqrt(np.linalg.norm(mc[a, a]) * np.linalg.norm(mc[b, b]))
            assert np.linalg.norm(cov[a, b] - mc[a, b]) < 0.1 * max(np.linalg.norm(mc[a, b]), 0.1 * scale), \
                (a, b, cov[a, b], mc[a, b])
    share = surface_std ** 2 * np.linalg.norm(R_ws @ p_sb[0]) ** 2
    assert (share > 10 * np.trace(cov_pnp[3:, 3:])) == bool(surface_std)       # the surface's noise dominates
