"""Camera pose in the surface frame from one frame's marker detections (OpenCV).

All known markers of a frame are used together. With two or more, the candidate poses are
SQPnP over every corner of the frame (and, with three or more markers, over all but one
marker, for each marker) and IPPE on each marker's own square (both of its solutions). The
four with the most markers within 3x the gate (3 px reprojection RMS) are refined by
Levenberg-Marquardt on those markers, then twice on the markers within the gate; the one
with the most markers within the gate wins (then the lowest truncated cost, a marker counting
at most the gate), and those markers are the inliers (two at least: with two markers that
disagree the frame has no pose). RANSAC over corners (the previous
method) lost 31-39 % of such frames: four corners of one small marker are a near-degenerate
minimal set. With one marker: IPPE_SQUARE on its square (of its two solutions the one with
the smaller reprojection error). Covariance of [rvec, tvec] (OpenCV's X_c = R X_s + t):
s^2 (J^T J)^-1 with J from cv2.projectPoints and s^2 the residual variance, floored at the
detector's pixel noise (a fit with as many parameters as residuals says nothing).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..streams import ArucoStream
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
    rejected_markers: int = 0      # markers whose reprojection exceeded the gate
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


def _marker_rms(obj, img, rvec, tvec, camera: CameraModel) -> np.ndarray:
    """Reprojection RMS (px) of each marker (4 consecutive corners) under one pose."""
    import cv2
    proj = cv2.projectPoints(obj, rvec, tvec, camera.K, camera.dist)[0].reshape(-1, 2)
    r2 = np.sum((proj - img) ** 2, axis=1).reshape(-1, 4)
    return np.sqrt(r2.mean(axis=1))


def _ippe_candidates(img_marker, R_sm, p_sm, camera: CameraModel, size_m: float):
    """Both IPPE solutions of one marker's square as camera-surface poses (rvec, tvec)."""
    import cv2
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(marker_corners_local(size_m), img_marker, camera.K, camera.dist,
                                             flags=cv2.SOLVEPNP_IPPE_SQUARE)
    out = []
    for i in range(n):
        R_cs = cv2.Rodrigues(rvecs[i])[0] @ R_sm.T
        out.append((cv2.Rodrigues(R_cs)[0].ravel(), tvecs[i].ravel() - R_cs @ p_sm))
    return out


REFINED_CANDIDATES = 4        # the best raw candidates refined per frame


def _refined(obj, img, rvec, tvec, camera: CameraModel, gate_px: float):
    """A candidate pose refined by Levenberg-Marquardt on the markers within 3x the gate, then twice on
    those within the gate: (rvec, tvec, inlier marker mask, truncated cost), or None."""
    import cv2
    for gate in (3.0 * gate_px, gate_px, gate_px):
        inliers = _marker_rms(obj, img, rvec, tvec, camera) < gate
        if not inliers.any():
            return None
        corner = np.repeat(inliers, 4)
        rvec, tvec = cv2.solvePnPRefineLM(obj[corner], img[corner], camera.K, camera.dist,
                                          np.asarray(rvec, float).reshape(3, 1).copy(),
                                          np.asarray(tvec, float).reshape(3, 1).copy())
        rvec, tvec = rvec.ravel(), tvec.ravel()
    rms = _marker_rms(obj, img, rvec, tvec, camera)
    return rvec, tvec, rms < gate_px, float(np.sum(np.minimum(rms, gate_px) ** 2))


def _multi_marker_pose(obj, img, rows, camera: CameraModel, markers: MarkerMap, gate_px: float):
    """(rvec, tvec, inlier marker mask) of a frame with two or more known markers (module docstring):
    the refined candidate with the most inlier markers, then the lowest truncated cost."""
    import cv2
    candidates = []
    n_m = len(rows)
    subsets = [np.ones(n_m, bool)] + ([~np.eye(n_m, dtype=bool)[k] for k in range(n_m)] if n_m >= 3 else [])
    for use in subsets:                              # all markers, and each one left out
        corner = np.repeat(use, 4)
        ok, rvec, tvec = cv2.solvePnP(obj[corner], img[corner], camera.K, camera.dist, flags=cv2.SOLVEPNP_SQPNP)
        if ok:
            candidates.append((rvec.ravel(), tvec.ravel()))
    for k, m in enumerate(rows):
        candidates += _ippe_candidates(img[4 * k:4 * k + 4], markers.R_surface_marker[m], markers.p_surface_marker[m],
                                       camera, markers.size_m)
    def raw_score(c):                                # before refinement: markers within 3x the gate, then cost
        rms = _marker_rms(obj, img, c[0], c[1], camera)
        return -int(np.count_nonzero(rms < 3.0 * gate_px)), float(np.sum(np.minimum(rms, 3.0 * gate_px) ** 2))
    best = None
    for rvec, tvec in sorted(candidates, key=raw_score)[:REFINED_CANDIDATES]:
        sol = _refined(obj, img, rvec, tvec, camera, gate_px)
        if sol is not None and (best is None or (sol[2].sum(), -sol[3]) > (best[2].sum(), -best[3])):
            best = sol
    return None if best is None or best[2].sum() < 2 else best[:3]      # one marker alone is no consensus


def solve_frame(ids: np.ndarray, corners: np.ndarray, camera: CameraModel, markers: MarkerMap,
                pixel_std: float = 0.3, gate_px: float = 3.0):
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
            cands = _ippe_candidates(img, markers.R_surface_marker[m], markers.p_surface_marker[m], camera,
                                     markers.size_m)
            if not cands:
                return None
            rvec, t = min(cands, key=lambda c: float(_marker_rms(obj, img, c[0], c[1], camera)[0]))
        else:
            sol = _multi_marker_pose(obj, img, rows, camera, markers, gate_px)
            if sol is None:
                return None
            rvec, t, inliers = sol
            rejected = int(np.count_nonzero(~inliers))
            corner = np.repeat(inliers, 4)
            obj, img = obj[corner], img[corner]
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
