"""What the estimators take from a log's camera and where their v~d (the velocity of the support
foot's contact point) comes from, chosen once per log before any estimator runs:
- the camera (aruco.csv), when the log has it: the base's world pose at every frame with a marker
  pose (vision/base_pose.py), a measurement of the filter and a factor of the smoothers;
- v~d: foot_velocity.csv when the log has it (carried to each IMU step with the surface's motion
  since its sample), else the surface twist at the estimated contact point at every IMU step,
  inside the filter (counted as the steps that used the surface twist).
The estimators refuse a log whose aruco.csv was not resolved.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from .streams import WalkingLog


@dataclass(frozen=True)
class CameraSource:
    """The camera's figures when it gave base poses (or why it was left out)."""

    frames: int
    poses: int                  # frames with a base pose
    rotation_std_rad: float     # median over the frames
    position_std_m: float
    report: str                 # the pose step's summary
    skipped: str = ""           # why the camera was not used (a log with foot_velocity.csv)

    def note(self) -> str:
        if self.skipped:
            return f"camera not used (v~d from foot_velocity.csv): {self.skipped}"
        return (f"camera base pose measured in {self.poses} of {self.frames} frames (median std "
                f"{self.rotation_std_rad * 57.29577951308232:.2f} deg, {100 * self.position_std_m:.1f} cm): "
                f"{self.report}")


def resolve_camera(log: WalkingLog) -> tuple[WalkingLog, CameraSource | None]:
    """(the log the estimators read: with its camera base poses when it has aruco.csv, the camera's
    figures: None without a camera). A camera that cannot be used (no URDF, camera metadata missing)
    is an error, unless foot_velocity.csv gives v~d: then it is left out with a note."""
    if log.aruco is None:
        return log, None
    from .errors import LogFormatError
    from .vision.base_pose import camera_base_poses
    try:
        cam = camera_base_poses(log)
    except LogFormatError as exc:
        if log.foot_velocity is None:
            raise
        return replace(log, aruco=None), CameraSource(0, 0, float("nan"), float("nan"), "", str(exc))
    rot, pos = cam.std_summary()
    source = CameraSource(cam.report.frames, cam.report.poses, rot, pos, cam.report.summary())
    return replace(log, camera_pose=cam.stream), source
