"""Marker detection: camera frames -> cv2.aruco.ArucoDetector (sub-pixel corners) -> aruco.csv rows.

Unreadable image files and frames without any detection are counted and named in the
report, never made up; detections of ids the metadata does not list are kept in
aruco.csv (they are what the camera saw) and reported (the pose step ignores them).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np

from ..errors import LogFormatError
from ..streams import ArucoStream, WalkingLog
from .markers import CameraModel, MarkerMap, camera_model, marker_map


@dataclass
class DetectionReport:
    frames: int = 0
    detections: int = 0
    frames_without_detection: int = 0
    unreadable: list = field(default_factory=list)     # (file, reason)
    unknown_ids: dict = field(default_factory=dict)    # id -> detections
    seconds: float = 0.0

    def summary(self) -> str:
        fps = self.frames / self.seconds if self.seconds > 0 else float("inf")
        s = (f"{self.frames} frames, {self.detections} detections "
             f"({self.detections / max(self.frames, 1):.1f} per frame), "
             f"{self.frames_without_detection} frames without a marker, {fps:.0f} frames/s")
        if self.unreadable:
            s += f"; {len(self.unreadable)} unreadable image(s), first {self.unreadable[0][0]}: {self.unreadable[0][1]}"
        if self.unknown_ids:
            s += "; ids not in metadata markers (kept in aruco.csv, ignored by the pose): " + ", ".join(
                f"{i} x{n}" for i, n in sorted(self.unknown_ids.items()))
        return s


def make_detector(markers: MarkerMap):
    """cv2.aruco.ArucoDetector for the map's dictionary with sub-pixel corner refinement."""
    import cv2
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 4
    params.cornerRefinementMinAccuracy = 0.01
    return cv2.aruco.ArucoDetector(markers.aruco_dictionary(), params)


def detect_image(detector, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ids (n,) and corners (n, 4, 2) in pixels (OpenCV order) of one grey or colour image."""
    import cv2
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None or len(ids) == 0:
        return np.zeros(0, int), np.zeros((0, 4, 2))
    ids = ids.ravel().astype(int)
    order = np.argsort(ids, kind="stable")
    return ids[order], np.stack([np.asarray(c, float).reshape(4, 2) for c in corners])[order]


def detect_frames(t: np.ndarray, images: Iterable, markers: MarkerMap, names: Iterable[str] | None = None,
                  progress: Callable[[str, float], None] | None = None) -> tuple[ArucoStream, DetectionReport]:
    """Detect markers in each image (None or an exception message string: unreadable) at times t."""
    detector = make_detector(markers)
    known = set(int(i) for i in markers.ids)
    report = DetectionReport()
    rows_t, rows_id, rows_c = [], [], []
    names = list(names) if names is not None else [f"frame {i}" for i in range(len(t))]
    step = max(1, len(t) // 40)
    t0 = time.perf_counter()
    for i, (ti, image) in enumerate(zip(t, images)):
        report.frames += 1
        if image is None or isinstance(image, str):
            report.unreadable.append((names[i], image or "cannot be decoded as an image"))
            continue
        ids, corners = detect_image(detector, image)
        if len(ids) == 0:
            report.frames_without_detection += 1
        for mid, c in zip(ids, corners):
            if mid not in known:
                report.unknown_ids[int(mid)] = report.unknown_ids.get(int(mid), 0) + 1
            rows_t.append(ti)
            rows_id.append(mid)
            rows_c.append(c)
        report.detections += len(ids)
        if progress and i % step == 0:
            progress("detecting", i / len(t))
    report.seconds = time.perf_counter() - t0
    stream = ArucoStream(np.asarray(rows_t, float), np.asarray(rows_id, int),
                         np.asarray(rows_c, float).reshape(-1, 4, 2))
    return stream, report


def read_frame(path) -> np.ndarray | str:
    """The image at path (grey), or a one-line reason why it cannot be read."""
    import cv2
    if not path.is_file():
        return "file not found"
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    return "cannot be decoded as an image" if image is None else image


def detect_log(log: WalkingLog, progress: Callable[[str, float], None] | None = None
               ) -> tuple[ArucoStream, DetectionReport]:
    """Detect the markers in every frame of frames.csv."""
    if log.frames is None:
        raise LogFormatError(f"{log.folder / 'frames.csv' if log.folder else 'frames.csv'}: not found "
                             "(detect needs the camera frames)")
    markers = marker_map(log.metadata.markers)
    camera = camera_model(log.metadata.camera)
    folder = log.folder
    images = (_of_camera_size(read_frame(folder / f), f, camera) for f in log.frames.files)
    return detect_frames(log.frames.t, images, markers, log.frames.files, progress)


def _of_camera_size(image, name: str, camera: CameraModel):
    """The image, refused when its size is not the camera's (K and dist are for camera.width x height: the
    corners of another size's image give wrong poses)."""
    if isinstance(image, np.ndarray) and image.shape[:2] != (camera.height, camera.width):
        raise LogFormatError(f"{name}: {image.shape[1]} x {image.shape[0]} pixels, but metadata.json's camera is "
                             f"{camera.width} x {camera.height} (its K and dist are for that size)")
    return image
