"""Camera pose in the surface frame from one frame's marker detections (cv2.solvePnP).

All known markers of a frame are used together: with two or more, RANSAC
(`solvePnPRansac`, SQPnP minimal solver, 3 px) and Levenberg-Marquardt refinement on the
inliers; with one, IPPE_SQUARE on the marker's own square (of its two solutions the one
with the smaller reprojection error). Covariance of [rvec, tvec] (OpenCV's X_c = R X_s + t):
s^2 (J^T J)^-1 with J from cv2.projectPoints and s^2 the residual variance, floored at
the detector's pixel noise (a fit with as many parameters as residuals says nothing).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..logs import ArucoStream
from .markers import CameraModel, MarkerMap, marker_corners_local


@dataclass(frozen=True)
class CameraPoses:
    """Per frame with a pose: X_camera = R X_surface + t."""

    t: np.ndarray            # (N,)
    R_camera_surface: np.ndarray  # (N, 3, 3)
    t_camera_surface: np.ndarray  # (N, 3)
    rvec: np.ndarray         # (N, 3) OpenCV rotation vector of R
    cov: np.ndarray          # (N, 6, 6) of [rvec, tvec]
    n_markers: np.ndarray    # (N,) markers used
    rms_px: np.ndarray       # (N,) reprojection RMS


@dataclass
class PoseReport:
    frames: int = 0
    poses: int = 0
    single_marker: int = 0
    no_known_marker: int = 0
    failed: int = 0
    rejected_markers: int = 0      # RANSAC outliers
    unknown_detections: int = 0

    def summary(self) -> str:
        s = (f"camera pose in {self.poses} of {self.frames} frames ({self.single_marker} from a single marker); "
             f"{self.no_known_marker} frames without a known marker")
        if self.failed:
            s += f", {self.failed} PnP failures or reprojection RMS over the limit"
        if self.rejected_markers:
            s += f", {self.rejected_markers} marker detections rejected as outliers"
        if self.unknown_detections:
            s += f", {self.unknown_detections} detections of ids not in metadata ignored"
        return s


def frame_groups(aruco: ArucoStream) -> list[np.ndarray]:
    """Row indices of each frame (rows sharing a time stamp)."""
    if len(aruco.t) == 0:
        return []
    starts = np.flatnonzero(np.r_[True, np.diff(aruco.t) != 0])
    return np.split(np.arange(len(aruco.t)), starts[1:])


def _covariance(obj, img, rvec, tvec, camera: CameraModel, pixel_std: float):
    import cv2
    proj, J = cv2.projectPoints(obj, rvec, tvec, camera.K, camera.dist)
    r = proj.reshape(-1, 2) - img
    J = J[:, :6]
    dof = max(r.size - 6, 1)
    s2 = max(float(np.sum(r * r)) / dof, pixel_std ** 2)
    return s2 * np.linalg.inv(J.T @ J), float(np.sqrt(np.mean(np.sum(r * r, axis=1))))


def solve_frame(ids: np.ndarray, corners: np.ndarray, camera: CameraModel, markers: MarkerMap,
                pixel_std: float = 0.3, ransac_px: float = 3.0):
    """(rvec, tvec, cov, n_used, rms_px, n_rejected) for one frame's known markers, or None."""
    import cv2
    index = markers.index_of()
    keep = [k for k, i in enumerate(ids) if int(i) in index]
    if not keep:
        return None
    rows = [index[int(ids[k])] for k in keep]
    obj = markers.corners_surface()[rows].reshape(-1, 3)
    img = corners[keep].reshape(-1, 2).astype(float)
    rejected = 0
    try:
        if len(keep) == 1:
            m = rows[0]
            local = marker_corners_local(markers.size_m)
            n, rvecs, tvecs, errs = cv2.solvePnPGeneric(local, img, camera.K, camera.dist,
                                                        flags=cv2.SOLVEPNP_IPPE_SQUARE)
            if n == 0:
                return None
            best = int(np.argmin(np.ravel(errs)))
            R_cm = cv2.Rodrigues(rvecs[best])[0]
            R_sm, p_sm = markers.R_surface_marker[m], markers.p_surface_marker[m]
            R_cs = R_cm @ R_sm.T
            t = tvecs[best].ravel() - R_cs @ p_sm
            rvec = cv2.Rodrigues(R_cs)[0].ravel()
        else:
            ok, rvec, t, inliers = cv2.solvePnPRansac(obj, img, camera.K, camera.dist, flags=cv2.SOLVEPNP_SQPNP,
                                                      reprojectionError=ransac_px, confidence=0.999,
                                                      iterationsCount=100)
            if not ok or inliers is None or len(inliers) < 4:
                return None
            inl = np.sort(inliers.ravel())
            rejected = len(keep) - len(np.unique(inl // 4))
            obj, img = obj[inl], img[inl]
            rvec, t = cv2.solvePnPRefineLM(obj, img, camera.K, camera.dist, rvec, t)
            rvec, t = rvec.ravel(), t.ravel()
    except cv2.error:
        return None
    cov, rms = _covariance(obj, img, rvec, t, camera, pixel_std)
    return rvec, np.asarray(t, float).ravel(), cov, len(keep) - rejected, rms, rejected


def estimate_camera_poses(aruco: ArucoStream, camera: CameraModel, markers: MarkerMap, pixel_std: float = 0.3,
                          max_rms_px: float = 3.0) -> tuple[CameraPoses, PoseReport]:
    """Camera poses of every frame in aruco.csv that has a usable detection."""
    import cv2
    report = PoseReport()
    known = set(int(i) for i in markers.ids)
    out = {k: [] for k in ("t", "R", "t_cs", "rvec", "cov", "n", "rms")}
    for rows in frame_groups(aruco):
        report.frames += 1
        ids = aruco.ids[rows]
        report.unknown_detections += int(sum(int(i) not in known for i in ids))
        if not any(int(i) in known for i in ids):
            report.no_known_marker += 1
            continue
        sol = solve_frame(ids, aruco.corners_px[rows], camera, markers, pixel_std)
        if sol is None or sol[4] > max_rms_px:
            report.failed += 1
            continue
        rvec, t, cov, n, rms, rejected = sol
        report.rejected_markers += rejected
        report.poses += 1
        report.single_marker += int(n == 1)
        for key, val in zip(out, (aruco.t[rows[0]], cv2.Rodrigues(rvec)[0], t, rvec, cov, n, rms)):
            out[key].append(val)
    if not out["t"]:
        empty = np.zeros((0, 3))
        return CameraPoses(np.zeros(0), np.zeros((0, 3, 3)), empty, empty, np.zeros((0, 6, 6)),
                           np.zeros(0, int), np.zeros(0)), report
    return CameraPoses(np.asarray(out["t"]), np.stack(out["R"]), np.stack(out["t_cs"]), np.stack(out["rvec"]),
                       np.stack(out["cov"]), np.asarray(out["n"]), np.asarray(out["rms"])), report
