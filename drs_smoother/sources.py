"""Where the estimators' v~d (the velocity of the support foot's contact point) comes from, chosen once
per log before any estimator runs:
1. foot_velocity.csv, when the log has it;
2. else the camera path (aruco.csv -> camera poses -> v~d, vision/), its noise taken from the camera
   path's own covariances (metadata noise 'foot_velocity');
3. else the surface twist at the estimated foot, inside the filter (counted as fallback steps).
The estimators take the log this returns; they refuse a log whose aruco.csv was not resolved.
"""
from __future__ import annotations

from dataclasses import replace

from .logs import WalkingLog


def resolve_contact_velocity(log: WalkingLog) -> tuple[WalkingLog, dict]:
    """(the log the estimators read, the camera path's figures for the report: empty without it)."""
    if log.foot_velocity is not None or log.aruco is None:
        return log, {}
    from .vision.contact_velocity import camera_foot_velocity
    cam = camera_foot_velocity(log)
    noise = {**log.metadata.noise, "foot_velocity": cam.noise_std()}
    info = {"camera_frames": cam.report.frames, "camera_poses": cam.report.poses,
            "camera_frames_without_pose": cam.report.frames - cam.report.poses,
            "camera_velocity_std": cam.noise_std(), "camera_report": cam.report.summary()}
    return replace(log, foot_velocity=cam.stream, metadata=replace(log.metadata, noise=noise)), info
