"""Fast-moving platforms (docs/model.md, process model and camera base pose): a tilting platform
whose walk ends about 10 m from its rotation axis, and a ship deck whose roll and pitch centre is
about 19 m from the walk, 14 s each from the seed's initial errors (the filter starts at the true
position). v~d from surface.csv alone (its twist at the estimated contact point, at every IMU
step), or the rendered camera frames' base poses as measurements (15 Hz here, for the test's time).

Measured (velocity RMSE after 10 s; base position on the surface after 10 s with the camera):
platform 0.029 m/s from surface.csv alone, 0.021 m/s and 2 mm with the camera; deck 0.028 m/s,
0.021 m/s and 2 mm (the v~d held between 30 Hz foot_velocity.csv samples gave 0.106 and 0.034 m/s)."""
from dataclasses import replace

import numpy as np
import pytest

from drs_smoother.evaluation import groundtruth_at
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.sim.camera import CameraConfig
from drs_smoother.smoother.batch import smooth_batch
from drs_smoother.smoother.graph import SmootherConfig
from drs_smoother.sources import resolve_camera
from drs_smoother.vision.detect import detect_frames
from drs_smoother.vision.markers import marker_map
from filter_helpers import errors, rms, run_seed_case, seed_initial_state

DURATION_S = 14.0


@pytest.fixture(scope="module")
def logs():
    """{scenario: (log with foot_velocity.csv, the same log with the camera's detections instead)}.
    The camera sees only the surface and the walk on it is the same: the deck's frames are the
    platform's (checked on two frames), detected once."""
    out = {}
    aruco = None
    for scenario in ("platform", "deck"):
        log, extra = simulate(SimConfig(scenario=scenario, duration_s=DURATION_S, seed=1,
                                        camera=CameraConfig(rate_hz=15.0)))          # 15 Hz: the test's time
        frames = extra["frames"]
        if aruco is None:
            aruco, first = detect_frames(frames.t, (frames[i] for i in range(len(frames))),
                                         marker_map(log.metadata.markers))
            shown = (frames[5], frames[200])
        else:
            assert np.array_equal(frames[5], shown[0]) and np.array_equal(frames[200], shown[1])
        out[scenario] = (log, replace(log, foot_velocity=None, aruco=aruco))
    return out


@pytest.mark.parametrize("scenario", ["platform", "deck"])
def test_surface_csv_alone_gives_the_velocity_at_imu_rate(logs, scenario):
    log, _ = logs[scenario]
    res = run_seed_case(replace(log, foot_velocity=None), "proposed")
    t, dv, _ = errors(log, res)
    assert res.stats.fallback_steps > 0.99 * len(log.imu.t)
    assert rms(dv[t >= 10.0]) < 0.03
    # with the 30 Hz foot_velocity.csv carried between its samples by the surface's motion: as good
    t_f, dv_f, _ = errors(log, run_seed_case(log, "proposed"))
    assert rms(dv_f[t_f >= 10.0]) < 0.036


@pytest.mark.parametrize("scenario", ["platform", "deck"])
def test_the_camera_base_pose_puts_the_robot_on_the_surface(logs, scenario):
    log, camera_log = logs[scenario]
    resolved, source = resolve_camera(camera_log)
    assert source.poses == source.frames == len(resolved.camera_pose.t)
    res = run_seed_case(resolved, "proposed")
    assert res.stats.updates_camera == source.poses
    t, dv, rpy = errors(log, res)
    late = t >= 10.0
    dp = np.linalg.norm(res.p[0] - groundtruth_at(log.groundtruth, t).p, axis=1)   # = on the surface
    assert rms(dv[late]) < 0.03
    assert rms(dp[late]) < 0.05
    assert 0.3 < res.stats.nis_per_dof < 2.0
    # the batch smoother with the camera factors, from the same initial state
    cfg = SmootherConfig()
    sm = smooth_batch(resolved, cfg, seed_initial_state(resolved, cfg.filter), covariances=False)
    truth = groundtruth_at(log.groundtruth, sm.t)
    late_s = sm.t >= 10.0
    assert sm.stats.camera == source.poses
    assert rms(np.linalg.norm(sm.v - truth.v, axis=1)[late_s]) < 0.03
    assert rms(np.linalg.norm(sm.p - truth.p, axis=1)[late_s]) < 0.05
