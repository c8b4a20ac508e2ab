"""The camera model and the marker map of a log's metadata.json (docs/formats.md).

camera: {"frame", "K" 3x3, "dist" (k1 k2 p1 p2 [k3]), "width", "height"}, the frame in
OpenCV's optical convention (z forward, x right, y down). markers: {"dictionary" (a
cv2.aruco DICT_* name), "size" (black square side, m), "poses": {id: {"p", "q" wxyz}}}:
each marker's centre and orientation in the surface frame, lying in its own x-y plane,
corners in OpenCV's order from its (-x, +y) corner.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import LogFormatError
from ..lie import quat_wxyz_to_rotation


@dataclass(frozen=True)
class CameraModel:
    frame: str
    K: np.ndarray       # (3, 3)
    dist: np.ndarray    # (5,)
    width: int
    height: int

    def project(self, X_camera: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) of camera-frame points (..., 3) through K and the distortion."""
        import cv2
        pts = np.asarray(X_camera, float).reshape(-1, 3)
        uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.K, self.dist)
        return uv.reshape(np.shape(X_camera)[:-1] + (2,))

    def to_metadata(self) -> dict:
        return {"frame": self.frame, "K": self.K.tolist(), "dist": self.dist.tolist(),
                "width": self.width, "height": self.height}


@dataclass(frozen=True)
class MarkerMap:
    dictionary: str
    size_m: float
    ids: np.ndarray              # (M,) int
    R_surface_marker: np.ndarray  # (M, 3, 3)
    p_surface_marker: np.ndarray  # (M, 3)

    def corners_surface(self) -> np.ndarray:
        """(M, 4, 3) black-square corners in the surface frame, OpenCV order."""
        return self.p_surface_marker[:, None] + np.einsum("mij,cj->mci", self.R_surface_marker,
                                                          marker_corners_local(self.size_m))

    def index_of(self) -> dict[int, int]:
        return {int(i): k for k, i in enumerate(self.ids)}

    def aruco_dictionary(self):
        import cv2
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    def to_metadata(self) -> dict:
        from ..lie import rotation_to_quat_wxyz
        q = rotation_to_quat_wxyz(self.R_surface_marker)
        return {"dictionary": self.dictionary, "size": self.size_m,
                "poses": {str(int(i)): {"p": self.p_surface_marker[k].tolist(), "q": q[k].tolist()}
                          for k, i in enumerate(self.ids)}}


def marker_corners_local(size_m: float) -> np.ndarray:
    """(4, 3) corners of a marker in its own frame: (-x,+y), (+x,+y), (+x,-y), (-x,-y)."""
    a = 0.5 * size_m
    return np.array([[-a, a, 0.0], [a, a, 0.0], [a, -a, 0.0], [-a, -a, 0.0]])


def _number(value, where: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise LogFormatError(f"metadata.json: {where}: expected a number, got {value!r}") from None
    if not np.isfinite(x):
        raise LogFormatError(f"metadata.json: {where}: expected a finite number, got {value!r}")
    return x


def _matrix(value, shape, where: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise LogFormatError(f"metadata.json: {where}: expected numbers of shape {shape}") from None
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise LogFormatError(f"metadata.json: {where}: expected finite numbers of shape {shape}, got {a.shape}")
    return a


def camera_model(meta_camera: dict | None) -> CameraModel:
    """CameraModel from metadata 'camera' (one-line errors naming the key)."""
    if not isinstance(meta_camera, dict):
        raise LogFormatError("metadata.json: 'camera' is needed for frames.csv/aruco.csv (K, dist, width, height, frame)")
    for key in ("frame", "K", "width", "height"):
        if key not in meta_camera:
            raise LogFormatError(f"metadata.json: camera.{key} is missing")
    K = _matrix(meta_camera["K"], (3, 3), "camera.K")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise LogFormatError(f"metadata.json: camera.K: focal lengths must be positive, got {K[0, 0]}, {K[1, 1]}")
    dist = np.asarray(meta_camera.get("dist", [0.0] * 5), dtype=float).ravel()
    if dist.size not in (4, 5, 8) or not np.all(np.isfinite(dist)):
        raise LogFormatError(f"metadata.json: camera.dist: expected 4, 5 or 8 finite numbers, got {dist.size}")
    w, h = _number(meta_camera["width"], "camera.width"), _number(meta_camera["height"], "camera.height")
    if w < 1 or h < 1 or w != int(w) or h != int(h):
        raise LogFormatError(f"metadata.json: camera.width/height: positive integers expected, got {w:g} x {h:g}")
    return CameraModel(str(meta_camera["frame"]), K, dist, int(w), int(h))


def marker_map(meta_markers: dict | None) -> MarkerMap:
    """MarkerMap from metadata 'markers' (one-line errors naming the key)."""
    import cv2
    if not isinstance(meta_markers, dict):
        raise LogFormatError("metadata.json: 'markers' is needed for aruco.csv (dictionary, size, poses)")
    name = meta_markers.get("dictionary")
    if not isinstance(name, str) or not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
        raise LogFormatError(f"metadata.json: markers.dictionary: not a cv2.aruco dictionary name: {name!r}")
    size = _number(meta_markers.get("size"), "markers.size")
    if size <= 0:
        raise LogFormatError(f"metadata.json: markers.size: must be positive, got {size:g}")
    poses = meta_markers.get("poses")
    if not isinstance(poses, dict) or not poses:
        raise LogFormatError("metadata.json: markers.poses: expected a non-empty {id: {p, q}} object")
    ids, R, p = [], [], []
    for key, pose in poses.items():
        try:
            mid = int(key)
        except ValueError:
            raise LogFormatError(f"metadata.json: markers.poses: id {key!r} is not an integer") from None
        if not isinstance(pose, dict) or "p" not in pose or "q" not in pose:
            raise LogFormatError(f"metadata.json: markers.poses.{key}: expected {{'p': [x,y,z], 'q': [qw,qx,qy,qz]}}")
        p.append(_matrix(pose["p"], (3,), f"markers.poses.{key}.p"))
        q = _matrix(pose["q"], (4,), f"markers.poses.{key}.q")
        if abs(np.linalg.norm(q) - 1.0) > 1e-3:
            raise LogFormatError(f"metadata.json: markers.poses.{key}.q: not a unit quaternion (norm {np.linalg.norm(q):.4f})")
        R.append(quat_wxyz_to_rotation(q / np.linalg.norm(q)))
        ids.append(mid)
    n_dict = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)).bytesList.shape[0]
    bad = [i for i in ids if not 0 <= i < n_dict]
    if bad:
        raise LogFormatError(f"metadata.json: markers.poses: id {bad[0]} is outside {name} (0..{n_dict - 1})")
    return MarkerMap(name, size, np.asarray(ids, int), np.asarray(R), np.asarray(p))
