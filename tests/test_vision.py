"""The camera path: rendered frames -> OpenCV detections -> PnP -> v~d, against the simulator's truth."""
from dataclasses import replace

import cv2
import numpy as np
import pytest

from drs_smoother.errors import DrsError, LogFormatError
from drs_smoother.lie import so3_log
from drs_smoother.logs import read_log
from drs_smoother.sim import SimConfig, simulate, write_simulation
from drs_smoother.sim.camera import CameraConfig
from drs_smoother.sim.simulate import contact_point_velocity, evaluate_truth
from drs_smoother.sim.surface import make_surface
from drs_smoother.sources import resolve_camera
from drs_smoother.vision.contact_velocity import camera_foot_velocity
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
    # measured: 0.041 deg and 1.4 mm RMS, reprojection RMS at most 0.90 px (bounds ~1.5x)
    assert rms(rot_err) < 0.065 and rms(pos_err) < 0.0022, (rms(rot_err), rms(pos_err))
    assert np.all(poses.rms_px < 1.35), poses.rms_px.max()


def test_contact_point_velocity_against_truth(short):
    log, frames, _, aruco, _ = short
    cam = camera_foot_velocity(replace(log, aruco=aruco))
    surface = make_surface("rocking-treadmill", None)
    truth = evaluate_truth(surface, SimConfig().gait, cam.stream.t)
    err = (cam.stream.v_world - contact_point_velocity(surface, truth))[truth.in_contact]
    assert rms(err) < 0.0011, rms(err)            # m/s: 0.73 mm/s measured (foot_velocity.csv noise: 0.02)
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
    assert np.median(errs) < 0.4, errs             # deg: 0.27 measured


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
        resolve_camera(broken)
    # with foot_velocity.csv the estimators need no camera: it is left out, with a note
    kept, source = resolve_camera(replace(broken, foot_velocity=log.foot_velocity))
    assert kept.aruco is None and kept.camera_pose is None
    assert source.note().startswith("camera not used (v~d from foot_velocity.csv): metadata.json: 'camera'")
    bad_dict = replace(log.metadata, markers={**log.metadata.markers, "dictionary": "DICT_NOPE"})
    with pytest.raises(LogFormatError, match="markers.dictionary"):
        marker_map(bad_dict.markers)


def test_filter_fed_by_the_camera_meets_the_filter_thresholds(seed_runs):
    """Same log, v~d from foot_velocity.csv, or the rendered frames' base poses as measurements with
    v~d from the surface twist. Measured with the camera at 15 Hz (seed 1, 15 s): v after 5 s 0.021 m/s,
    yaw after 10 s 0.032 deg (bounds ~1.5x; 0.019 and 0.027 at 30 Hz); with foot_velocity.csv and no
    camera 0.033 m/s and 0.39 deg: the camera makes yaw observable directly."""
    log, extra = simulate(SimConfig(duration_s=15.0, seed=1, camera=CameraConfig(rate_hz=15.0)))   # (test time)
    # the camera changes nothing else in the log: the foot_velocity.csv run is the shared one
    assert np.array_equal(log.imu.gyro_base, seed_runs.log(1).imu.gyro_base)
    frames = extra["frames"]
    aruco, _ = detect_frames(frames.t, (frames[i] for i in range(len(frames))), marker_map(log.metadata.markers))
    noise = {k: v for k, v in log.metadata.noise.items() if k != "foot_velocity"}
    camera_log = replace(log, foot_velocity=None, aruco=aruco, metadata=replace(log.metadata, noise=noise))
    with pytest.raises(DrsError, match="aruco.csv: the camera's base poses have not been resolved"):
        run_seed_case(camera_log, "proposed")               # the estimators do not guess the camera's poses
    resolved, source = resolve_camera(camera_log)
    res_cam, res_fv = run_seed_case(resolved, "proposed"), seed_runs.filter(1)
    assert source.poses == len(frames) == res_cam.stats.updates_camera
    (t, dv_c, rpy_c), (_, dv_f, rpy_f) = errors(log, res_cam), errors(log, res_fv)
    after5, after10 = t >= 5.0, t >= 10.0
    assert rms(dv_c[after5]) < 0.03 and rms(rpy_c[after10, 2]) < 0.05
    assert rms(rpy_c[after5, 0]) < 0.093 and rms(rpy_c[after5, 1]) < 0.1
    assert rms(dv_c[after5]) < 0.8 * rms(dv_f[after5])
    assert rms(rpy_c[after10, 2]) < 0.2 * rms(rpy_f[after10, 2])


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
    assert rms(err) < 0.0015, rms(err)       # m/s: 0 on the static floor, 0.94 mm/s blurred on the belt


def test_cli_simulate_camera_detect_filter(tmp_path, capsys):
    """The issue's command line: simulate --camera && detect && filter (the camera's base poses measured)."""
    from drs_smoother.cli import main
    log = tmp_path / "log"
    assert main(["simulate", str(log), "--camera", "--duration", "2", "--seed", "3"]) == 0
    assert (log / "frames.csv").is_file() and not (log / "foot_velocity.csv").exists()
    assert main(["detect", str(log)]) == 0
    assert (log / "aruco.csv").is_file()
    assert main(["filter", str(log), "-o", str(tmp_path / "est.csv")]) == 0
    err = capsys.readouterr().err
    assert "camera base pose measured in 60 of 60 frames" in err and "camera pose in" in err
    assert main(["simulate", str(tmp_path / "x"), "--keep-foot-velocity"]) != 0
    assert "--keep-foot-velocity: only with --camera" in capsys.readouterr().err
    assert main(["detect", str(tmp_path / "x")]) != 0           # not a log folder: one-line error


def _camera_pose_nees(log, frames, aruco):
    """pose.py's poses of the `short` log with, per frame: the NEES of [rvec, tvec] (OpenCV's
    X_c = R X_s + t, the parameters pose.py states its covariance in) against the true pose,
    the Jacobian of each frame's corner projections in [rvec, tvec] by central differences through
    SciPy's rotation vector (not cv2's Jacobian), and the marker centroids of the corner errors
    (detections minus true projections)."""
    from scipy.spatial.transform import Rotation
    from helpers import numerical_jacobian
    camera, markers = camera_model(log.metadata.camera), marker_map(log.metadata.markers)
    poses, report = estimate_camera_poses(aruco, camera, markers)
    assert report.poses == len(frames) and report.rejected_markers == 0 and report.unknown_detections == 0
    R, t = frames.pose_at(poses.t)
    rv = Rotation.from_matrix(R).as_rotvec()
    # the true rotation on the branch of OpenCV's rvec (|rvec| may exceed pi)
    ang = np.linalg.norm(rv, axis=1, keepdims=True)
    alt = rv * (1 - 2 * np.pi / ang)
    rv = np.where(np.linalg.norm(alt - poses.rvec, axis=1, keepdims=True)
                  < np.linalg.norm(rv - poses.rvec, axis=1, keepdims=True), alt, rv)
    e = np.hstack([poses.rvec - rv, poses.t_camera_surface - t])
    assert np.max(np.abs(e[:, :3])) < 0.05                   # same branch, small errors
    nees = np.einsum("ni,ni->n", e, np.linalg.solve(poses.cov, e[..., None])[..., 0])
    index, corners = markers.index_of(), markers.corners_surface()
    jacobians, centroids = [], []
    for n, rows in enumerate(frame_groups(aruco)):
        assert aruco.t[rows[0]] == poses.t[n]
        obj = corners[[index[int(i)] for i in aruco.ids[rows]]].reshape(-1, 3)
        J = numerical_jacobian(lambda x: camera.project(Rotation.from_rotvec(x[:3]).apply(obj) + x[3:]),
                               np.r_[poses.rvec[n], poses.t_camera_surface[n]], eps=1e-7)
        jacobians.append(J.reshape(-1, 2, 6))                  # (corners, 2, 6)
        truth = camera.project(Rotation.from_rotvec(rv[n]).apply(obj) + t[n]).reshape(-1, 4, 2)
        centroids.append((aruco.corners_px[rows] - truth).mean(axis=1))
    return poses, nees, jacobians, np.concatenate(centroids)


def test_camera_pose_nees_is_conservative_by_a_known_factor(short):
    """NEES of the true camera pose errors against pose.py's covariance (6 DOF, 90 frames): measured
    mean 1.83, every frame below chi2_6(0.99). The covariance is conservative by ~3.3x: s^2 is the PnP
    residual variance (0.19 px^2), dominated by corner errors within each marker (OpenCV's corners sit
    ~0.33 px inside the true ones) that move no pose. Bounded on both sides, so that an optimistic
    covariance, or one that grows more conservative, fails."""
    from scipy.stats import chi2
    log, frames, _, aruco, _ = short
    _, nees, _, _ = _camera_pose_nees(log, frames, aruco)
    assert 1.2 < nees.mean() < 2.8, nees.mean()
    assert np.mean(nees < chi2.ppf(0.99, 6)) >= 0.95


def test_camera_pose_covariance_has_the_right_shape(short):
    """pose.py's covariance is s^2 (J^T J)^-1 in [rvec, tvec] (J here by other code); it is not
    optimistic; and with s^2 replaced by the noise that moves a pose (4 x the variance of a
    marker's mean corner error, the detections against the true projections) the NEES of the
    true pose errors is inside the chi-square band (measured: mean 6.2, 99 % below chi2_6(0.99))."""
    from scipy.stats import chi2
    log, frames, _, aruco, _ = short
    poses, nees, jacobians, centroids = _camera_pose_nees(log, frames, aruco)
    # cov = s^2 (J^T J)^-1 over the corners PnP kept, s^2 = max(sum r^2 / (2 N - 6), 0.3^2): pose.py
    # does not report RANSAC's inlier corners, so also try each set with one corner left out
    s2, dropped = np.empty(len(nees)), 0
    for n, J in enumerate(jacobians):
        A = np.einsum("cki,ckj->ij", J, J)
        for drop in [None] + list(range(len(J))):
            A_c = A if drop is None else A - J[drop].T @ J[drop]
            s2[n] = np.trace(poses.cov[n] @ A_c) / 6
            N = len(J) - (drop is not None)
            if (np.abs(poses.cov[n] - s2[n] * np.linalg.inv(A_c)).max() < 1e-4 * np.abs(poses.cov[n]).max()
                    and abs(s2[n] / max(poses.rms_px[n] ** 2 * N / (2 * N - 6), 0.3 ** 2) - 1) < 1e-4):
                dropped += drop is not None
                break
        else:
            raise AssertionError(f"frame {n}: the covariance is not s^2 (J^T J)^-1")
    assert dropped <= 0.1 * len(nees), dropped                         # measured: 5 of 90 frames
    # not optimistic (measured: mean NEES 1.83, every frame below chi2_6(0.99))
    assert nees.mean() < 2 * 6 and np.mean(nees < chi2.ppf(0.99, 6)) >= 0.85, nees.mean()
    sigma2 = 4 * np.mean(centroids ** 2)                               # px^2 per corner coordinate
    nees_pose_noise = nees * s2 / sigma2
    assert 0.5 * 6 < nees_pose_noise.mean() < 2 * 6, nees_pose_noise.mean()
    assert np.mean(nees_pose_noise < chi2.ppf(0.99, 6)) >= 0.85


def _marker_scene(rng, n_markers=10, size_m=0.15, f_px=500.0, spread_m=2.0):
    """A wide camera (640x480, f 500 px, distorted) and 15 cm markers on the surface plane, each at its
    own yaw, spread over 4 x 4 m."""
    from drs_smoother.lie import so3_exp
    from drs_smoother.vision.markers import CameraModel, MarkerMap
    K = np.array([[f_px, 0, 320], [0, f_px, 240], [0, 0, 1.0]])
    camera = CameraModel("cam", K, np.array([0.02, -0.01, 0, 0, 0]), 640, 480)
    R = np.stack([so3_exp(np.array([0, 0, y])) for y in rng.uniform(-np.pi, np.pi, n_markers)])
    p = np.c_[rng.uniform(-spread_m, spread_m, (n_markers, 2)), np.zeros(n_markers)]
    return camera, MarkerMap("DICT_4X4_100", size_m, np.arange(n_markers), R, p)


def _oblique_view(rng, camera, markers, noise_px=0.8):
    """A camera 2-4 m away looking at the markers obliquely (tilt 11-52 deg): the ids and noisy corners
    of the markers it sees whole (at least four), the true R, t (X_c = R X_s + t), the markers' sides."""
    while True:
        tilt, az, dist = rng.uniform(0.2, 0.9), rng.uniform(-np.pi, np.pi), rng.uniform(2.0, 4.0)
        centre = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)]) * dist
        centre[:2] += rng.uniform(-0.5, 0.5, 2)
        z = -centre / np.linalg.norm(centre)
        x = np.cross([0, 0, 1.0], z)
        x /= np.linalg.norm(x)
        R = np.c_[x, np.cross(z, x), z].T
        t = -R @ centre
        X = np.einsum("ij,mcj->mci", R, markers.corners_surface()) + t
        uv = camera.project(X)
        seen = np.all((uv[..., 0] > 5) & (uv[..., 0] < 635) & (uv[..., 1] > 5) & (uv[..., 1] < 475), axis=1)
        if seen.sum() >= 4:
            side = np.linalg.norm(uv[seen][:, 0] - uv[seen][:, 1], axis=1)
            return markers.ids[seen], uv[seen] + rng.normal(0, noise_px, uv[seen].shape), R, t, side


def test_multi_marker_pose_in_wide_views_with_small_markers_and_an_outlier():
    """Four or more 13-30 px markers at varied yaw, 0.8 px corner noise, and in every third frame one
    marker's detection 25 px off (a misdetection): a pose in at least 98 % of the frames (measured
    100 %; RANSAC over corners, the previous method, gave one in 60 % of such frames without the
    misdetections); camera centre error p90 2.7 cm at 2-4 m (4.4 cm with a marker rejected; bounds
    1.5x), the bad marker rejected and no other."""
    rng = np.random.default_rng(0)
    n, got, sides = 240, 0, []
    errors_m = {True: [], False: []}
    exact_rejections = 0
    for i in range(n):
        camera, markers = _marker_scene(rng)
        ids, corners, R, t, side = _oblique_view(rng, camera, markers)
        sides += list(side)
        bad = i % 3 == 0
        if bad:
            corners[0] += 25.0
        sol = solve_frame(ids, corners, camera, markers)
        if sol is None or sol[4] > 3.0:
            continue
        got += 1
        exact_rejections += int(sol[5] == int(bad))
        R_est = cv2.Rodrigues(sol[0])[0]
        errors_m[bad].append(np.linalg.norm(R_est.T @ sol[1] - R.T @ t))
    assert 10 < np.percentile(sides, 10) and np.percentile(sides, 90) < 32          # the markers are small
    assert got >= 0.98 * n, got
    assert np.percentile(errors_m[False], 90) < 0.04 and np.percentile(errors_m[True], 90) < 0.065
    assert exact_rejections >= 0.98 * n, exact_rejections


def test_detect_validates_before_it_writes_and_refuses_a_log_without_one_readable_image(tmp_path, capsys):
    """camera.K's focal lengths 0: refused, and the aruco.csv already there is left as it was (it was replaced
    before the check); every image empty (0 bytes): one line naming the first, no traceback, nothing written."""
    import json
    from cli_helpers import fail_line
    from drs_smoother.cli import main
    log, extra = simulate(SimConfig(duration_s=0.5, seed=4, camera=CameraConfig(), foot_velocity_csv=False))
    folder = write_simulation(log, extra, tmp_path / "log")
    assert main(["detect", str(folder)]) == 0
    rows = (folder / "aruco.csv").read_text().splitlines()
    (folder / "aruco.csv").write_text("\n".join(rows[:-1]) + "\n")      # not what detect would write again
    before = (folder / "aruco.csv").read_bytes()
    meta = json.loads((folder / "metadata.json").read_text())
    meta["camera"]["K"][0][0] = 0.0
    (folder / "metadata.json").write_text(json.dumps(meta))
    assert "focal lengths must be positive" in fail_line(capsys, "detect", folder)
    assert (folder / "aruco.csv").read_bytes() == before
    empty = write_simulation(log, extra, tmp_path / "empty")
    for name in log.frames.files:
        (empty / name).write_bytes(b"")
    line = fail_line(capsys, "detect", empty)
    assert "none of its" in line and "images is readable" in line and not (empty / "aruco.csv").exists()


def test_detect_refuses_images_of_another_size_than_the_camera(tmp_path, capsys):
    """Frames of another size than metadata.json's camera gave poses 2.75 m off: one line naming the image."""
    import cv2
    from cli_helpers import fail_line
    log, extra = simulate(SimConfig(duration_s=0.3, seed=4, camera=CameraConfig(), foot_velocity_csv=False))
    folder = write_simulation(log, extra, tmp_path / "log")
    name = log.frames.files[2]
    image = cv2.imread(str(folder / name), cv2.IMREAD_GRAYSCALE)
    h, w = image.shape
    cv2.imwrite(str(folder / name), cv2.resize(image, (w // 2, h // 2)))
    line = fail_line(capsys, "detect", folder)
    assert f"{name}: {w // 2} x {h // 2} pixels, but metadata.json's camera is {w} x {h}" in line, line
    assert not (folder / "aruco.csv").exists()


def test_a_marker_twice_in_one_frame_of_aruco_csv_is_refused(tmp_path):
    """Duplicated aruco.csv rows counted one marker twice in the PnP: the two rows are named."""
    from drs_smoother.cli import main
    log, extra = simulate(SimConfig(duration_s=0.3, seed=4, camera=CameraConfig(), foot_velocity_csv=False))
    folder = write_simulation(log, extra, tmp_path / "log")
    assert main(["detect", str(folder)]) == 0
    lines = (folder / "aruco.csv").read_text().splitlines()
    (folder / "aruco.csv").write_text("\n".join(lines[:6] + [lines[5]] + lines[6:]) + "\n")
    with pytest.raises(LogFormatError, match=r"aruco.csv: rows 5 and 6 \(lines 6, 7\): marker \d+ twice at t = "):
        read_log(folder)
