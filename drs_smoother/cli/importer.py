"""`drs-smoother import`."""
from __future__ import annotations

import sys

from ..messages import note


def cmd_import(args) -> int:
    from ..importers.common import parse_noise, parse_pose
    from ..logs import prepare_log_folder
    noise = parse_noise(args.noise)
    prepare_log_folder(args.out, args.force, inputs=(args.src, getattr(args, "urdf", None),
                                                     getattr(args, "topics", None)))
    if args.format == "gtsam-legged":
        from ..importers.gtsam_legged import import_gtsam_legged
        R, t = parse_pose(args.body_p_imu, "--body-p-imu") if args.body_p_imu else (None, None)
        report = import_gtsam_legged(args.src, args.out, R, t, noise)
    else:
        from ..importers.rosbag import import_rosbag, load_mapping
        flags = {k: getattr(args, k) for k in ("imu", "joints", "contacts", "groundtruth", "surface", "urdf",
                                               "imu_frame", "feet", "stamp", "belt_velocity", "wrenches")}
        flags["noise"] = noise or None
        report = import_rosbag(args.src, args.out, load_mapping(args.topics, flags))
    print(f"import {args.format}: {report.summary()} -> {report.out}", file=sys.stderr)
    for line in report.notes:
        note(line)
    return 0
