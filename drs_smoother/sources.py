"""Where the estimators' v~d (the velocity of the support foot's contact point) comes from, chosen once
per log before any estimator runs:
1. foot_velocity.csv, when the log has it;
2. else the camera path (aruco.csv -> camera poses -> v~d, vision/), its noise taken from the camera
   path's own covariances (metadata noise 'foot_velocity');
3. else the surface twist at the estimated foot, inside the filter (counted as fallback steps).
The estimators take the log this returns; they refuse a log whose aruco.csv was not resolved.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from .logs import WalkingLog


@dataclass(frozen=True)
class CameraSource:
    """The camera path's figures when it gave the v~d."""

    frames: int
    poses: int                  # frames with a camera pose
    velocity_std: float         # m/s, the v~d noise the estimators use
    report: str                 # the pose step's summary

    def note(self) -> str:
        return f"v~d from the camera (aruco.csv, std {self.velocity_std:.4f} m/s): {self.report}"


def resolve_contact_velocity(log: WalkingLog) -> tuple[WalkingLog, CameraSource | None]:
    """(the log the estimators read, the camera path's figures: None when it is not the source)."""
    if log.foot_velocity is not None or log.aruco is None:
        return log, None
    from .vision.contact_velocity import camera_foot_velocity
    cam = camera_foot_velocity(log)
    noise = {**log.metadata.noise, "foot_velocity": cam.noise_std()}
    source = CameraSource(cam.report.frames, cam.report.poses, cam.noise_std(), cam.report.summary())
    return replace(log, foot_velocity=cam.stream, metadata=replace(log.metadata, noise=noise)), source
