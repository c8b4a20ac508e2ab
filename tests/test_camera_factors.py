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
from drs_smoother.logs import BasePoseStream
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
    view._robot = log._robot
    kg, _, _ = prepare(view, SmootherConfig(filter=FilterConfig(estimate_bias=False)), None)
    assert kg.counts["camera"] == len(t_f)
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
