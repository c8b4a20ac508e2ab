"""`drs-smoother detect`."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

from ..errors import DrsError
from ..messages import note


def cmd_detect(args) -> int:
    from ..streams import ArucoStream
    from ..tables import write_table
    from ..logs import read_log
    from ..progress import Progress
    from ..vision.base_pose import camera_base_poses
    from ..vision.detect import detect_log
    log = read_log(args.log)
    progress = Progress("detect")
    aruco, report = detect_log(log, progress=progress)
    if report.frames and len(report.unreadable) == report.frames:
        name, reason = report.unreadable[0]
        raise DrsError(f"frames.csv: none of its {report.frames} images is readable (first {name}: {reason}); "
                       "aruco.csv not written")
    cam = None
    if len(aruco.t) and log.surface is not None:      # checked before anything is written (camera metadata)
        cam = camera_base_poses(replace(log, aruco=aruco))
    out = Path(args.log) / ArucoStream.FILE
    write_table(out, ArucoStream.columns({}), aruco.t, aruco.to_array({}), int_cols=1)
    progress.done(f": {report.summary()} -> {out}")
    if report.unreadable:
        for name, reason in report.unreadable[:5]:
            note(f"{name}: {reason} (frame skipped)")
    if len(aruco.t) and log.surface is None:
        note("no surface.csv: the camera's base poses (on the surface, in the world) are not computed")
    elif cam is not None:
        rot, pos = cam.std_summary()
        std = (f"; base pose std {math.degrees(rot):.3f} deg, {100 * pos:.2f} cm (median)" if cam.report.poses
               else "")
        note(f"{cam.report.summary()}{std}")
    if log.foot_velocity is not None:
        note("the log also has foot_velocity.csv: the estimators take v~d from it, the camera's base poses "
              "as measurements")
    return 0
