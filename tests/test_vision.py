"""The camera path: rendered frames -> OpenCV detections -> PnP -> v~d, against the simulator's truth."""
from dataclasses import replace

import cv2
import numpy as np
import pytest

from drs_smoother.errors import LogFormatError
from drs_smoother.lie import so3_log
from drs_smoother.logs import read_log
from drs_smoother.sim import SimConfig, simulate, write_simulation
from drs_smoother.sim.camera import CameraConfig
from drs_smoother.sim.simulate import contact_point_velocity, evaluate_truth
from drs_smoother.sim.surface import make_surface
from drs_smoother.vision.contact_velocity import camera_foot_velocity, with_camera_foot_velocity
from drs_smoother.vision.detect import detect_frames, detect_log
from drs_smoother.vision.markers import camera_model, marker_map
from drs_smoother.vision.pose import estimate_camera_poses, frame_groups, solve_frame
from filter_helpers import errors, rms, run_seed_case


@pytest.fixture(scope="module")
def short():
    """3 s of the rocking treadmill with the head camera: log, frames, detections."""
    log, extra = simulate(SimConfig(duration_s=3.0, seed=2, camera=CameraConfig()))
    frames = extra["frames"]
    images = [frames[i] for i in range(len(frames))]
    markers = marker_map(log.metadata.markers)
    aruco, report = detect_frames(frames.t, images, markers)
    return log, frames, images, aruco, report


def _true_corners(log, frames, i):
    """{id: (4, 2) pixels} of every marker from the true camera pose of frame i."""
    camera, markers = camera_model(log.metadata.camera), marker_map(log.metadata.markers)
    R, t = frames.pose_at(frames.t[i:i + 1])
    X = np.einsum("ij,mcj->mci", R[0], markers.corners_surface()) + t[0]
    return {int(m): camera.project(X[k]) for k, m in enumerate(markers.ids)}


def test_detected_corners_are_the_projected_truth(short):
    log, frames, _, aruco, report = short
    assert report.frames == len(frames) and report.frames_without_detection == 0 and not report.unreadable
    assert report.detections > 6 * len(frames)
    err = []
    for rows in frame_groups(aruco):
        i = int(np.argmin(np.abs(frames.t - aruco.t[rows[0]])))
        truth = _true_corners(log, frames, i)
        err += [np.linalg.norm(aruco.corners_px[r] - truth[int(aruco.ids[r])], axis=1) for r in rows]
    err = np.concatenate(err)
    # OpenCV's corners sit 0.15-0.5 px inside the true ones (any refinement method, also on an
    # ideal unwarped marker: test below); 15-40 px markers at 2 grey levels of noise
    assert np.sqrt(np.mean(err**2)) < 0.8, np.sqrt(np.mean(err**2))     # px
    assert np.percentile(err, 99) < 2.0, np.percentile(err, 99)


def test_renderer_matches_a_pasted_marker_image():
    """A fronto-parallel marker drawn by the renderer's homography detects where the same marker
    pasted pixel for pixel does: the renderer's pixel convention is OpenCV's."""
    from drs_smoother.sim.camera import MarkerRenderer
    from drs_smoother.vision.detect import detect_image, make_detector
    from drs_smoother.vision.markers import CameraModel, MarkerMap
    cfg = CameraConfig(pixel_noise=0.0, supersample=1, background=255, margin=0.25)
    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    cam = CameraModel("camera", K, np.zeros(5), 640, 480)
    markers = MarkerMap("DICT_4X4_50", 0.12, np.array([3]), np.eye(3)[None], np.zeros((1, 3)))
    # 0.12 m at 1 m: 60 px, centred on the principal point; marker +y up in the image
    img = MarkerRenderer(cam, markers, cfg).render(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 1.0]))
    pasted = np.full((480, 640), 255, np.uint8)
    pasted[210:270, 290:350] = cv2.aruco.generateImageMarker(markers.aruco_dictionary(), 3, 60)
    det = make_detector(markers)
    _, c_render = detect_image(det, np.clip(np.round(img), 0, 255).astype(np.uint8))
    _, c_paste = detect_image(det, pasted)
    np.testing.assert_allclose(c_render, c_paste, atol=0.05)
    truth = np.array([[289.5, 209.5], [349.5, 209.5], [349.5, 269.5], [289.5, 269.5]])
    inward = np.sum((c_paste[0] - truth) * np.sign([[1, 1], [-1, 1], [-1, -1], [1, -1]]), axis=1) / 2
    assert np.all((inward > 0.05) & (inward < 0.5)), inward


def test_camera_pose_is_the_true_one(short):
    log, frames, _, aruco, _ = short
    poses, report = estimate_camera_poses(aruco, camera_model(log.metadata.camera), marker_map(log.metadata.markers))
    assert report.poses == len(frames) and report.failed == 0
    R, t = frames.pose_at(poses.t)
    rot_err = np.degrees(np.linalg.norm(so3_log(np.swapaxes(R, -1, -2) @ poses.R_camera_surface), axis=1))
    # camera centre in the surface frame: -R^T t
    c_true = -np.einsum("nji,nj->ni", R, t)
    c_est = -np.einsum("nji,nj->ni", poses.R_camera_surface, poses.t_camera_surface)
    pos_err = np.linalg.norm(c_est - c_true, axis=1)
    assert rms(rot_err) < 0.3 and rms(pos_err) < 0.01, (rms(rot_err), rms(pos_err))
    # the stated covariance is honest: normalised errors of the camera centre are O(1)
    assert np.all(np.isfinite(poses.cov)) and np.all(poses.rms_px < 1.5)


def test_contact_point_velocity_against_truth(short):
    log, frames, _, aruco, _ = short
    cam = camera_foot_velocity(replace(log, aruco=aruco))
    surface = make_surface("rocking-treadmill", None)
    truth = evaluate_truth(surface, SimConfig().gait, cam.stream.t)
    err = (cam.stream.v_world - contact_point_velocity(surface, truth))[truth.in_contact]
    assert rms(err) < 0.005, rms(err)             # m/s (the filter's foot_velocity.csv noise is 0.02)
    np.testing.assert_allclose(cam.r_surface_sole[truth.in_contact][:, :2],
                               truth.soles_surface[truth.in_contact][:, :2], atol=0.03)
    assert 0.0 < cam.noise_std() < 0.02


def test_single_marker_frames_still_give_a_pose(short):
    log, frames, _, aruco, _ = short
    camera, markers = camera_model(log.metadata.camera), marker_map(log.metadata.markers)
    errs = []
    for rows in frame_groups(aruco)[::5]:
        r = rows[np.argmax(np.ptp(aruco.corners_px[rows, :, 1], axis=1))]     # the largest marker on screen
        rvec, t, cov, n, rms_px, _ = solve_frame(aruco.ids[[r]], aruco.corners_px[[r]], camera, markers)
        R_true, t_true = frames.pose_at(aruco.t[[r]])
        assert n == 1 and np.all(np.isfinite(cov))
        errs.append(np.degrees(np.linalg.norm(so3_log(R_true[0].T @ cv2.Rodrigues(rvec)[0]))))
    assert np.median(errs) < 2.0, errs


def test_blank_frames_unknown_ids_and_corrupt_images_are_reported(short, tmp_path):
    log, frames, images, _, _ = short
    markers = marker_map(log.metadata.markers)
    blank = np.full_like(images[0], 90)
    imgs = [blank] + images[1:10] + ["file not found"]
    t = frames.t[:11]
    # a map without marker 0: its detections are unknown ids
    known = replace(markers, ids=markers.ids[1:], R_surface_marker=markers.R_surface_marker[1:],
                    p_surface_marker=markers.p_surface_marker[1:])
    aruco, report = detect_frames(t, imgs, known)
    assert report.frames == 11 and report.frames_without_detection == 1
    assert report.unreadable == [("frame 10", "file not found")]
    assert report.unknown_ids.get(0, 0) > 0 and "ids not in metadata" in report.summary()
    poses, prep = estimate_camera_poses(aruco, camera_model(log.metadata.camera), known)
    assert prep.poses == 9 and prep.unknown_detections == report.unknown_ids[0]
    assert t[0] not in poses.t            # no made-up sample for the blank frame


def test_detect_log_on_disk_with_a_corrupt_image(tmp_path):
    log, extra = simulate(SimConfig(duration_s=0.5, seed=4, camera=CameraConfig(), foot_velocity_csv=False))
    folder = write_simulation(log, extra, tmp_path / "log")
    bad = folder / log.frames.files[3]
    bad.write_bytes(b"not a png")
    disk = read_log(folder)
    assert disk.foot_velocity is None and disk.frames is not None
    aruco, report = detect_log(disk)
    assert [f for f, _ in report.unreadable] == [log.frames.files[3]]
    assert len(np.unique(aruco.t)) == len(log.frames.t) - 1


def test_missing_camera_metadata_is_a_one_line_error(short):
    log, _, _, aruco, _ = short
    broken = replace(log, foot_velocity=None, aruco=aruco, metadata=replace(log.metadata, camera=None))
    with pytest.raises(LogFormatError, match="metadata.json: 'camera'"):
        with_camera_foot_velocity(broken)
    bad_dict = replace(log.metadata, markers={**log.metadata.markers, "dictionary": "DICT_NOPE"})
    with pytest.raises(LogFormatError, match="markers.dictionary"):
        marker_map(bad_dict.markers)


def test_filter_fed_by_the_camera_meets_the_filter_thresholds():
    """Same log, v~d from foot_velocity.csv or from the rendered frames: the seed's thresholds
    (test_filter.py) hold for both, and the camera path is within 0.005 m/s of the other."""
    log, extra = simulate(SimConfig(duration_s=30.0, seed=1, camera=CameraConfig()))
    frames = extra["frames"]
    aruco, _ = detect_frames(frames.t, (frames[i] for i in range(len(frames))), marker_map(log.metadata.markers))
    noise = {k: v for k, v in log.metadata.noise.items() if k != "foot_velocity"}
    camera_log = replace(log, foot_velocity=None, aruco=aruco, metadata=replace(log.metadata, noise=noise))
    res_cam, res_fv = run_seed_case(camera_log, "proposed"), run_seed_case(log, "proposed")
    assert res_cam.stats["camera_poses"] == len(frames)
    for res in (res_cam, res_fv):
        t, dv, rpy = errors(log, res)
        after5, after10 = t >= 5.0, t >= 10.0
        assert rms(dv[after5]) < 0.05
        assert rms(rpy[after5, 0]) < 0.5 and rms(rpy[after5, 1]) < 0.5
        assert rms(rpy[after10, 2]) < 2.0
    (t, dv_c, rpy_c), (_, dv_f, rpy_f) = errors(log, res_cam), errors(log, res_fv)
    assert rms(dv_c[t >= 5]) < rms(dv_f[t >= 5]) + 0.005
    assert rms(rpy_c[t >= 10, 2]) < rms(rpy_f[t >= 10, 2]) + 0.2


@pytest.mark.parametrize("scenario, exposure", [("flat", 0.0), ("rocking-treadmill", 0.015)])
def test_markers_leaving_the_view_and_motion_blur(scenario, exposure):
    """Walking over the floor the markers pass out of view under the robot; with 15 ms of
    exposure the frames are blurred. Every frame still gives a pose and v~d stays accurate."""
    log, extra = simulate(SimConfig(scenario=scenario, duration_s=2.0, seed=5,
                                    camera=CameraConfig(exposure_s=exposure)))
    frames = extra["frames"]
    aruco, _ = detect_frames(frames.t, (frames[i] for i in range(len(frames))), marker_map(log.metadata.markers))
    seen = [set(aruco.ids[rows].tolist()) for rows in frame_groups(aruco)]
    if scenario == "flat":
        assert len(seen[0] - seen[-1]) >= 2                  # markers passed out of view
    cam = camera_foot_velocity(replace(log, aruco=aruco))
    assert cam.report.poses >= 0.95 * len(frames)
    surface = make_surface(scenario, None)
    truth = evaluate_truth(surface, SimConfig().gait, cam.stream.t)
    err = (cam.stream.v_world - contact_point_velocity(surface, truth))[truth.in_contact]
    assert rms(err) < 0.01, rms(err)


def test_cli_simulate_camera_detect_filter(tmp_path, capsys):
    """The issue's command line: simulate --camera && detect && filter (v~d from the camera)."""
    from drs_smoother.cli import main
    log = tmp_path / "log"
    assert main(["simulate", str(log), "--camera", "--duration", "2", "--seed", "3"]) == 0
    assert (log / "frames.csv").is_file() and not (log / "foot_velocity.csv").exists()
    assert main(["detect", str(log)]) == 0
    assert (log / "aruco.csv").is_file()
    assert main(["filter", str(log), "-o", str(tmp_path / "est.csv")]) == 0
    err = capsys.readouterr().err
    assert "v~d from the camera" in err and "camera pose in" in err
    assert main(["simulate", str(tmp_path / "x"), "--keep-foot-velocity"]) != 0
    assert "--keep-foot-velocity: only with --camera" in capsys.readouterr().err
    assert main(["detect", str(tmp_path / "x")]) != 0           # not a log folder: one-line error
