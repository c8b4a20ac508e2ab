"""The head camera of the simulator: ArUco markers on the surface, rendered into grayscale frames.

Each marker is a printed square (black ArUco pattern on a white margin) lying on the
surface plane. A plane seen through a pinhole is a homography, so a marker is drawn by
warping its texture with the homography of its four projected corners (exact for zero
distortion, the simulator's camera), at `supersample` times the resolution and
box-filtered down (anti-aliasing), from a texture pyramid level close to its size on
screen. Then optional motion blur (the mean of renders spread over the exposure) and
Gaussian pixel noise. Markers behind the camera are skipped; those partly outside the
image are cut by it (the detector then misses them), as a real camera would. The robot's
own body is not drawn (no occlusion).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..vision.markers import CameraModel, MarkerMap, marker_corners_local


@dataclass(frozen=True)
class CameraConfig:
    """Camera and marker settings of a simulated log."""

    rate_hz: float = 30.0
    offset_s: float = 0.011          # first frame time (s), camera clock
    width: int = 640
    height: int = 480
    focal_px: float = 500.0
    frame: str = "camera"            # URDF frame (OpenCV optical convention)
    pixel_noise: float = 2.0         # grey-level std
    exposure_s: float = 0.0          # > 0: motion blur over this exposure
    blur_samples: int = 5
    supersample: int = 2
    background: int = 90             # surface grey level
    marker_size_m: float = 0.15
    margin: float = 0.25             # white border per side, fraction of the marker size
    rails_y_m: float = 0.45          # marker rows at y = +-rails_y beside the walking line
    spacing_m: float = 0.4
    ahead_m: tuple[float, float] = (0.8, 2.6)   # first/last marker ahead of the base's x range

    def camera_model(self) -> CameraModel:
        K = np.array([[self.focal_px, 0.0, (self.width - 1) / 2], [0.0, self.focal_px, (self.height - 1) / 2],
                      [0.0, 0.0, 1.0]])
        return CameraModel(self.frame, K, np.zeros(5), self.width, self.height)


def marker_layout(config: CameraConfig, base_x_surface_m: np.ndarray) -> MarkerMap:
    """Two rows of markers beside the walking line, from just ahead of the robot's first
    position to beyond its last (in the surface frame), flat on the surface."""
    x0 = float(np.min(base_x_surface_m)) + config.ahead_m[0]
    x1 = float(np.max(base_x_surface_m)) + config.ahead_m[1]
    xs = np.arange(x0, x1 + 1e-9, config.spacing_m)
    p = np.array([[x, y, 0.0] for x in xs for y in (config.rails_y_m, -config.rails_y_m)])
    n = len(p)
    dictionary = next(d for d, size in (("DICT_4X4_50", 50), ("DICT_4X4_250", 250), ("DICT_4X4_1000", 1000))
                      if n <= size)
    return MarkerMap(dictionary, config.marker_size_m, np.arange(n), np.repeat(np.eye(3)[None], n, 0), p)


class MarkerRenderer:
    """Draws a MarkerMap into frames of a CameraModel."""

    def __init__(self, camera: CameraModel, markers: MarkerMap, config: CameraConfig):
        import cv2
        self.cv2 = cv2
        self.camera, self.markers, self.config = camera, markers, config
        scale = 1.0 + 2.0 * config.margin
        self.square_local = marker_corners_local(markers.size_m * scale)      # white square corners
        dictionary = markers.aruco_dictionary()
        cells = dictionary.markerSize + 2
        px = 40 * cells
        pad = int(round(px * config.margin))
        self.pyramids = []
        for mid in markers.ids:
            top = cv2.copyMakeBorder(cv2.aruco.generateImageMarker(dictionary, int(mid), px), pad, pad, pad, pad,
                                     cv2.BORDER_CONSTANT, value=255)
            levels = [top]
            while levels[-1].shape[0] > 24:
                levels.append(cv2.resize(levels[-1], None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA))
            self.pyramids.append(levels)

    def render(self, R_camera_surface: np.ndarray, t_camera_surface: np.ndarray) -> np.ndarray:
        """Noise-free float frame (height, width) for one camera pose X_c = R X_s + t."""
        cv2, cfg, S = self.cv2, self.config, self.config.supersample
        W, H = self.camera.width * S, self.camera.height * S
        img = np.full((H, W), float(cfg.background), dtype=np.float32)
        corners_s = self.markers.p_surface_marker[:, None] + np.einsum(
            "mij,cj->mci", self.markers.R_surface_marker, self.square_local)
        X = np.einsum("ij,mcj->mci", R_camera_surface, corners_s) + t_camera_surface
        for m in np.flatnonzero(np.all(X[:, :, 2] > 0.05, axis=1)):
            uv = self.camera.project(X[m]) * S + 0.5 * (S - 1)     # supersampled pixel centres
            x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 1
            x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 2
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
            if x1 <= x0 or y1 <= y0:
                continue
            side = np.max(np.linalg.norm(np.diff(np.vstack([uv, uv[:1]]), axis=0), axis=1))
            levels = self.pyramids[m]
            tex = next((lv for lv in reversed(levels) if lv.shape[0] >= side), levels[0])
            n = tex.shape[0]
            src = np.float32([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]])
            Hm = cv2.getPerspectiveTransform(src, np.float32(uv - [x0, y0]))
            size = (x1 - x0, y1 - y0)
            warped = cv2.warpPerspective(tex.astype(np.float32), Hm, size, flags=cv2.INTER_LINEAR,
                                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            alpha = cv2.warpPerspective(np.ones((n, n), np.float32), Hm, size, flags=cv2.INTER_LINEAR,
                                        borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            roi = img[y0:y1, x0:x1]
            roi[:] = roi * (1.0 - alpha) + warped
        if S > 1:
            img = cv2.resize(img, (self.camera.width, self.camera.height), interpolation=cv2.INTER_AREA)
        return img

    def frame(self, poses: list[tuple[np.ndarray, np.ndarray]], rng) -> np.ndarray:
        """uint8 frame: the mean of the renders at `poses` (one pose, or several over the exposure),
        plus pixel noise."""
        img = np.mean([self.render(R, t) for R, t in poses], axis=0)
        if self.config.pixel_noise > 0:
            img = img + rng.normal(0.0, self.config.pixel_noise, img.shape)
        return np.clip(np.round(img), 0, 255).astype(np.uint8)


def camera_poses_in_surface(R_world_base, p_world_base, R_world_surface, p_world_surface,
                            R_base_camera, p_base_camera):
    """(R, t) with X_camera = R X_surface + t, batched over leading axes."""
    R_wc = R_world_base @ R_base_camera
    p_wc = p_world_base + np.einsum("...ij,j->...i", R_world_base, p_base_camera)
    R_cw = np.swapaxes(R_wc, -1, -2)
    return R_cw @ R_world_surface, np.einsum("...ij,...j->...i", R_cw, p_world_surface - p_wc)


class CameraFrames:
    """The frames of a simulated log, rendered on demand (a 10-minute log does not fit in memory).

    Frame i is deterministic: its pixel noise comes from a generator seeded by (seed, i)."""

    def __init__(self, renderer: MarkerRenderer, t: np.ndarray, pose_at, seed: int):
        self.renderer, self.t, self.pose_at, self.seed = renderer, np.asarray(t, float), pose_at, seed
        self.files = tuple(f"frames/{i:06d}.png" for i in range(len(self.t)))

    def __len__(self) -> int:
        return len(self.t)

    def __getitem__(self, i: int) -> np.ndarray:
        cfg = self.renderer.config
        if cfg.exposure_s > 0:
            times = self.t[i] + np.linspace(-0.5, 0.5, cfg.blur_samples) * cfg.exposure_s
        else:
            times = self.t[i:i + 1]
        R, t = self.pose_at(times)
        return self.renderer.frame(list(zip(R, t)), np.random.default_rng([self.seed, 7, i]))
