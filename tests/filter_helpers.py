"""Shared set-ups of the filter tests: initial errors of the seed's experiment, error figures."""
import numpy as np

from drs_smoother.evaluation import euler_zyx, groundtruth_at
from drs_smoother.inekf import FilterConfig, InitialState, run_filter
from drs_smoother.inekf.filter import prior_covariance
from drs_smoother.lie import quat_wxyz_to_rotation, so3_exp

# 10 deg roll/pitch, 30 deg yaw (world-frame rotation vector) and 0.5 m/s velocity error
ROT_ERROR = np.deg2rad([10.0, -10.0, 30.0])
VEL_ERROR = 0.5 * np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0)


def seed_initial_state(log, config: FilterConfig, with_bias: bool = False) -> InitialState:
    gt = log.groundtruth
    R0 = quat_wxyz_to_rotation(gt.quat_world_base_wxyz[0])
    P0 = prior_covariance(config, R0, with_bias, gt.v_world_base[0], gt.p_world_base[0])
    return InitialState((so3_exp(ROT_ERROR) @ R0)[None], (gt.v_world_base[0] + VEL_ERROR)[None],
                        gt.p_world_base[0][None], P0[None], np.zeros((1, 6)) if with_bias else None)


def errors(log, result, trial=0):
    """t, |dv| (m/s), roll/pitch/yaw errors (deg) of R_true^T R_est."""
    truth = groundtruth_at(log.groundtruth, result.t)
    rpy = np.degrees(euler_zyx(np.swapaxes(truth.R, -1, -2) @ result.R[trial]))
    dv = np.linalg.norm(result.v[trial] - truth.v, axis=1)
    return result.t, dv, rpy


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def run_seed_case(log, variant):
    cfg = FilterConfig(variant=variant)
    return run_filter(log, cfg, seed_initial_state(log, cfg))


def truth_camera_poses(log, rate_hz: float = 30.0, rot_std: float = 0.002, pos_std: float = 0.01, seed: int = 3):
    """A BasePoseStream of the log's ground truth at rate_hz with noise of its stated covariance
    (a stand-in for the camera's base poses where rendering frames is not the point)."""
    from drs_smoother.streams import BasePoseStream
    rng = np.random.default_rng(seed)
    t = np.arange(log.imu.t[0] + 0.013, log.imu.t[-1], 1 / rate_hz)
    truth = groundtruth_at(log.groundtruth, t)
    cov = np.diag([rot_std] * 3 + [pos_std] * 3) ** 2
    noise = rng.multivariate_normal(np.zeros(6), cov, len(t))
    return BasePoseStream(t, so3_exp(noise[:, :3]) @ truth.R, truth.p + noise[:, 3:], np.repeat(cov[None], len(t), 0))


def streamed_estimates(f, log):
    """The log's rows sent to the streaming filter f in time order (joints through add_joints); its estimates
    (t (N,), p (N, 3), R (N, 3, 3) of trial 0) after each IMU sample once initialised, then flushed."""
    import numpy as np
    from drs_smoother.inekf.events import IMU
    from drs_smoother.inekf.filter import log_events, send
    seen_t, seen_p, seen_R = [], [], []
    times, kinds, rows = log_events(log, log.joints.t)
    for t, kind, r in zip(times.tolist(), kinds.tolist(), rows.tolist()):
        send(f, log, t, kind, r)
        if kind == IMU and f.state is not None:
            est = f.estimate()
            seen_t.append(est.t)
            seen_p.append(est.p[0].copy())
            seen_R.append(est.R[0].copy())
    f.flush()
    return np.array(seen_t), np.array(seen_p), np.array(seen_R)
