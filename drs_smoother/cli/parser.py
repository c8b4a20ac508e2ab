"""The command line's parser: every command's flags."""
from __future__ import annotations

import argparse

from .args import (Parser, add_contact_flags, add_init_flag, add_rerun_flag, add_robust_contact_flags, add_sim_flags,
                   align_value, demo_duration, natural, nonnegative, peer_trials, positive)
from .demo import cmd_demo
from .detect import cmd_detect
from .evaluate import cmd_evaluate
from .filter import cmd_filter
from .importer import cmd_import
from .replay import cmd_replay
from .report import cmd_report
from .simulate import cmd_simulate
from .smooth import cmd_smooth
from .study import cmd_study
from .tune import cmd_tune


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="drs-smoother", description="State estimation for bipedal walking on dynamic rigid surfaces.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

    p = sub.add_parser("simulate", help="write a simulated walking log with ground truth",
                       description="Simulate a biped walking on a moving rigid surface and write a walking log "
                                   "(docs/formats.md) with ground truth.")
    p.add_argument("out", metavar="OUT", help="output log folder (new or empty; see --force)")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty folder: the log files already there are removed first")
    add_sim_flags(p)
    p.add_argument("--camera", action="store_true",
                   help="render the head camera's frames of ArUco markers on the surface (frames.csv + "
                        "frames/*.png, camera and markers in metadata.json); the camera then replaces "
                        "foot_velocity.csv (v~d from the surface's motion): run `detect` next")
    p.add_argument("--keep-foot-velocity", action="store_true", help="with --camera: also write foot_velocity.csv")
    p.add_argument("--camera-rate", type=positive(float), default=30.0, help="camera frame rate in Hz (default 30)")
    p.add_argument("--exposure", type=nonnegative, default=0.0,
                   help="exposure time in s for motion blur (default 0: none)")
    p.add_argument("--pixel-noise", type=nonnegative, default=2.0, help="image noise std in grey levels (default 2)")
    p.add_argument("--foot-imu", action="store_true",
                   help="also write foot_imu.csv: an IMU on each foot (its URDF frame and noise in metadata.json "
                        "robot.foot_imus), on its own clock")
    p.add_argument("--foot-imu-rate", type=positive(float), default=400.0,
                   help="with --foot-imu: its rate in Hz (default 400)")
    p.add_argument("--slip", type=natural, default=0, metavar="N",
                   help="N stance feet slide on the surface, flags up (default 0; each in its own stance; "
                        "groundtruth_slips.csv lists them)")
    p.add_argument("--slip-distance", default="3,10", metavar="MIN,MAX",
                   help="with --slip: each slide's length in cm, drawn in MIN-MAX (default 3,10)")
    p.add_argument("--slip-duration", type=positive(float), default=0.1,
                   help="with --slip: each slide's duration in s (default 0.1)")
    p.add_argument("--false-contacts", type=nonnegative, default=0.0, metavar="SHARE",
                   help="contact flags that lie: SHARE of each swing under a raised flag and as much of the stances "
                        "under a dropped one, in 20-60 ms bursts (default 0; at most 0.5; "
                        "groundtruth_false_contacts.csv lists them; late touchdowns: --contact-delay)")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("detect", help="detect the ArUco markers in a log's camera frames (writes aruco.csv)",
                       description="Read frames.csv and its images, detect the markers of metadata.json "
                                   "(cv2.aruco, sub-pixel corners) and write aruco.csv into the log; the "
                                   "estimators then measure the base's pose on the surface with it.")
    p.add_argument("log", metavar="LOG", help="walking-log folder with frames.csv")
    p.set_defaults(func=cmd_detect)

    from ..inekf import VARIANTS
    p = sub.add_parser("filter", help="run the invariant EKF over a walking log",
                       description="Run the right-invariant EKF (Gao & Gu's DRS filter or a baseline) over a "
                                   "walking log and write the estimate CSV.")
    p.add_argument("log", metavar="LOG", help="walking-log folder")
    p.add_argument("-o", "--output", required=True, metavar="EST.csv", help="estimate CSV to write")
    p.add_argument("--variant", default=None, choices=VARIANTS + ("relative",),
                   help="proposed (DRS process + position + orientation), position-only, "
                        "static-contact (Hartley et al.), relative (relative to the surface from the foot "
                        "IMUs, foot_imu.csv, without any surface data); default: proposed when the log's kinematics "
                        "give sole orientations, else position-only (said in a note)")
    p.add_argument("--tum", action="store_true", help="also write the TUM trajectory (EST.tum)")
    add_init_flag(p)
    add_rerun_flag(p)
    add_contact_flags(p)
    add_robust_contact_flags(p, smoother=False)
    p.set_defaults(func=cmd_filter)

    p = sub.add_parser("smooth", help="run the GTSAM factor-graph smoother over a walking log",
                       description="Smooth a walking log with the DRS factor graph (preintegrated IMU, "
                                   "contact-velocity foot motion, leg kinematics, support switching, normal "
                                   "alignment), initialised by the InEKF. Estimates at the keyframes.")
    p.add_argument("log", metavar="LOG", help="walking-log folder")
    p.add_argument("-o", "--output", required=True, metavar="EST.csv", help="estimate CSV to write")
    p.add_argument("--mode", default="batch", choices=["batch", "fixed-lag"],
                   help="batch (default: the whole log) or fixed-lag (iSAM2 over a window of --lag seconds, "
                        "restarted on the InEKF's prior; see --estimates)")
    p.add_argument("--estimates", default="online", choices=["online", "lagged"],
                   help="fixed-lag output: online (default: each keyframe's estimate when it is the newest, as a "
                        "robot has it at that time) or lagged (each keyframe's estimate when it leaves the window: "
                        "smoothed, available --lag seconds later)")
    p.add_argument("--lag", type=positive(float), default=None,
                   help="fixed-lag window in s (default 1.0; with --mode fixed-lag only)")
    p.add_argument("--keyframe-rate", type=positive(float), default=None,
                   help="keyframes per second (default 50; for fixed-lag each update must finish within a "
                        "keyframe period)")
    p.add_argument("--variant", default=None, choices=VARIANTS + ("relative",),
                   help="measurement model, as for filter")
    add_contact_flags(p)
    add_robust_contact_flags(p, smoother=True)
    p.add_argument("--no-cov", action="store_true", help="skip the marginal covariances (no std columns)")
    p.add_argument("--cov-every", type=positive(int), default=10, metavar="N",
                   help="fixed-lag: marginal covariance at every N-th keyframe, held between (default 10: "
                        "5 Hz at 50 Hz keyframes; each costs 7-20 ms)")
    p.add_argument("--tum", action="store_true", help="also write the TUM trajectory (EST.tum)")
    add_init_flag(p)
    add_rerun_flag(p)
    p.set_defaults(func=cmd_smooth)

    p = sub.add_parser("replay", help="stream a log through the online API in real time; latency table",
                       description="Stream a walking log through the online estimator (the streaming API) at "
                                   "its own time stamps, scaled by --speed, and report the latency of every "
                                   "measurement (mean, p99, max) and the deadline misses.")
    p.add_argument("log", metavar="LOG", help="walking-log folder")
    p.add_argument("--estimator", default="filter", choices=["filter", "fixed-lag"],
                   help="filter (the InEKF, default) or fixed-lag (the fixed-lag smoother with its InEKF front end)")
    p.add_argument("--speed", type=nonnegative, default=1.0, help="x real time (default 1; 0: as fast as possible)")
    p.add_argument("--deadline", type=positive(float), default=None, metavar="S",
                   help="latency deadline in s (default: one IMU period)")
    p.add_argument("--tolerance", type=nonnegative, default=0.0, metavar="S",
                   help="out-of-order tolerance in s: arrivals this much late are buffered (default 0)")
    p.add_argument("--lag", type=positive(float), default=1.0, help="fixed-lag window in s (default 1.0)")
    p.add_argument("--keyframe-rate", type=positive(float), default=50.0,
                   help="fixed-lag keyframes per second (default 50, as for smooth --mode fixed-lag)")
    p.add_argument("--variant", default=None, choices=VARIANTS, help="measurement model, as for filter")
    add_contact_flags(p)
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    add_rerun_flag(p)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("import", help="convert a recording (GTSAM legged CSV, ROS bag) into a walking log",
                       description="Convert a recording into a walking log (docs/formats.md).")
    formats = p.add_subparsers(dest="format", metavar="FORMAT", required=True)
    g = formats.add_parser("gtsam-legged", help="GTSAM's legged CSV logs (metadata.csv, imu.csv, contacts.csv)",
                           description="Convert a GTSAM legged CSV log (e.g. the legged_staircase example in the "
                                       "gtsam wheel) into a walking log with feet.csv.")
    g.add_argument("src", metavar="SRC", help="folder with metadata.csv, imu.csv and contacts.csv")
    g.add_argument("out", metavar="OUT", help="walking-log folder to write (new or empty; see --force)")
    g.add_argument("--force", action="store_true",
                   help="write into a non-empty folder: the log files already there are removed first")
    g.add_argument("--body-p-imu", metavar="X,Y,Z[,QW,QX,QY,QZ]", default=None,
                   help="the IMU's pose in the body frame of contacts.csv (GTSAM's body_P_imu; the staircase "
                        "example uses 0.30,0,0.15); default: the contact points are already in the IMU frame")
    r = formats.add_parser("rosbag", help="ROS 1 .bag, ROS 2 bag folder or .db3/.mcap file",
                           description="Convert a ROS bag (read with rosbags, no ROS installation) into a "
                                       "walking log. Topics by flag or by a YAML mapping (--topics); flags win.")
    r.add_argument("src", metavar="BAG", help="ROS 1 .bag, ROS 2 bag folder, or a .db3 / .mcap file")
    r.add_argument("out", metavar="OUT", help="walking-log folder to write (new or empty; see --force)")
    r.add_argument("--force", action="store_true",
                   help="write into a non-empty folder: the log files already there are removed first")
    r.add_argument("--topics", metavar="MAP.yaml", default=None,
                   help="YAML with keys imu, joints, contacts, wrenches, groundtruth, surface, urdf, imu_frame, feet, "
                        "stamp, noise")
    r.add_argument("--imu", metavar="TOPIC", help="sensor_msgs/Imu topic")
    r.add_argument("--joints", metavar="TOPIC", help="sensor_msgs/JointState topic")
    r.add_argument("--contacts", metavar="TOPIC", help="std_msgs *MultiArray topic: one 0/1 per foot, in --feet order")
    r.add_argument("--wrenches", metavar="NAME=TOPIC,...", default=None,
                   help="geometry_msgs/WrenchStamped topic per foot (sole frame): foot_wrench.csv, its force z the "
                        "normal force; without --contacts the contact flags are made from it")
    r.add_argument("--groundtruth", metavar="TOPIC", help="geometry_msgs/PoseStamped or nav_msgs/Odometry of the base")
    r.add_argument("--surface", metavar="TOPIC", help="PoseStamped or Odometry of the surface (default: static floor)")
    r.add_argument("--urdf", metavar="FILE", help="robot URDF (copied into the log)")
    r.add_argument("--imu-frame", dest="imu_frame", metavar="FRAME", help="URDF frame of the IMU")
    r.add_argument("--feet", metavar="NAME=FRAME,...", help="foot names and URDF sole frames, in contact-array order")
    r.add_argument("--belt-velocity", dest="belt_velocity", metavar="VX,VY,VZ", default=None,
                   help="treadmill belt velocity in the surface frame, m/s (metadata belt_velocity_surface); "
                        "write --belt-velocity=-0.4,0,0 for a leading minus")
    r.add_argument("--stamp", choices=["header", "bag"], default=None,
                   help="time stamps: message headers (default) or bag receive times")
    for q in (g, r):
        q.add_argument("--noise", metavar="KEY=V,...", default=None,
                       help="sensor noise for metadata.json, e.g. gyro=8e-4,accel=0.02,foot_position=0.03")
        q.set_defaults(func=cmd_import)

    p = sub.add_parser("evaluate", help="compare an estimate with ground truth",
                       description="RMSE of velocity, roll, pitch, yaw, position drift, convergence times "
                                   "and (with std columns) NEES of an estimate against groundtruth.csv.")
    p.add_argument("log", metavar="LOG", help="walking-log folder with groundtruth.csv")
    p.add_argument("estimate", metavar="EST.csv", help="estimate CSV")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--settle", type=nonnegative, default=5.0, help="RMSE after this many seconds (default 5)")
    p.add_argument("--align", default="auto", type=align_value,
                   help="align the estimate's world to the truth's before scoring: none, position (shift at the "
                        "--align-at time), first (yaw and position of the pose at that time), se3 (Umeyama, as "
                        "evo_ape -a); default auto: what the log leaves unobservable (none from the truth or where "
                        "the log observes heading and position, position on a rotating surface, first otherwise)")
    p.add_argument("--align-at", type=nonnegative, default=None, metavar="S",
                   help="the time (s from the estimate's start) of the pose that position and first align (default 0)")
    p.set_defaults(func=cmd_evaluate)

    from ..estimators import FILTER_VARIANTS
    p = sub.add_parser("tune", help="estimate a log's noise values (for metadata.json's noise block)",
                       description="Estimate the noise values of a log: the sensors' white noise (gyro, accel, "
                                   "encoder or foot_position, foot_velocity, surface_orientation) from each "
                                   "stream's noise floor, the contact point's slip density by maximising the "
                                   "filter's innovation likelihood; print them with the NIS per measurement "
                                   "before and after, and the noise block for metadata.json.")
    p.add_argument("log", metavar="LOG", help="walking-log folder")
    p.add_argument("--variant", default=None, choices=FILTER_VARIANTS,
                   help="the filter variant the values are for (default: as for filter)")
    add_contact_flags(p)                  # --contacts, --debounce, --noise (the values before), --bias/--no-bias
    p.add_argument("--no-check", action="store_true",
                   help="skip the likelihood check of each sensor value (x0.8 and x1.25; two filter runs per value)")
    p.add_argument("--json", action="store_true", help="print everything as one JSON object")
    p.add_argument("--write", action="store_true",
                   help="also put the noise block into LOG/metadata.json (the rest of the file kept)")
    p.set_defaults(func=cmd_tune)

    p = sub.add_parser("report", help="one self-contained HTML page of a run: errors, trajectories, NEES, contacts",
                       description="Write one HTML file (plotly.js inline: it opens without a network) with, per "
                                   "estimate, the errors against time (zoom, hide a trace), the trajectories with "
                                   "the surface's motion, NEES against its chi-square band, the contact timeline, "
                                   "the run's notes and warnings and the estimator options from each sidecar. "
                                   "Without groundtruth.csv: trajectories, contacts and notes.")
    p.add_argument("log", metavar="LOG", help="walking-log folder")
    p.add_argument("estimates", metavar="EST.csv", nargs="+", help="estimate CSVs (each with its EST.json if any)")
    p.add_argument("-o", "--output", required=True, metavar="REPORT.html", help="the HTML file to write")
    p.add_argument("--settle", type=nonnegative, default=None,
                   help="summary RMSE after this many seconds (default 5, or half the shortest estimate)")
    p.add_argument("--title", default=None, help="the page's title (default: the log folder's name)")
    from ..alignment import KINDS
    p.add_argument("--align", default="auto", choices=("auto",) + KINDS,
                   help="align each estimate's world to the truth's before scoring (as evaluate's --align; default "
                        "auto: what the log leaves unobservable)")
    p.set_defaults(func=cmd_report)

    from ..estimators import ESTIMATORS
    p = sub.add_parser("study", help="Monte Carlo study: every estimator from N random initial errors",
                       description="Simulate one log, draw N initial errors (rotation vector components "
                                   "uniform in +-roll/pitch and +-yaw, velocity of fixed magnitude in a random "
                                   "direction, position uniform per axis), run every estimator from each, and "
                                   "write results.csv / results.md (mean and spread per metric), trials.csv, "
                                   "curves.npz and study.png (the layout of Gao & Gu's Fig. 2).")
    p.add_argument("--trials", type=positive(int), default=100, help="number of trials (default 100)")
    from ..sim.surface import SCENARIOS
    p.add_argument("--scenario", default="rocking-treadmill", choices=list(SCENARIOS), help="surface motion, as for simulate")
    p.add_argument("--duration", type=positive(float), default=30.0, help="log length in s (default 30)")
    p.add_argument("--seed", type=natural, default=0, help="seed of the log and of the draws (default 0)")
    p.add_argument("--log", default=None, metavar="LOG",
                   help="a recorded log with groundtruth.csv (e.g. motion capture) instead of a simulated one: "
                        "the initial errors are drawn around its ground truth's first state (--scenario and "
                        "--duration then do not apply)")
    p.add_argument("--out", default="study_out", help="output folder (default: study_out)")
    p.add_argument("--estimators", default=None, metavar="A,B,...",
                   help=f"comma-separated subset of {','.join(ESTIMATORS)} (default: all)")
    p.add_argument("--workers", type=positive(int), default=None, help="local worker processes (default: all cores)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the trials on a Dask distributed cluster (e.g. tcp://host:8786; "
                        "pip install 'drs-smoother[cluster]')")
    p.add_argument("--yaw-deg", type=nonnegative, default=45.0, help="initial yaw error range +-deg (default 45)")
    p.add_argument("--roll-pitch-deg", type=nonnegative, default=10.0, help="roll/pitch range +-deg (default 10)")
    p.add_argument("--velocity", type=nonnegative, default=0.5, help="initial velocity error in m/s (default 0.5)")
    p.add_argument("--position", type=nonnegative, default=0.3, help="position error range +-m per axis (default 0.3)")
    p.add_argument("--peer-trials", type=peer_trials, default=20, metavar="N|all",
                   help="GTSAM's legged estimators (the references) run on the first N trials only (default 20; "
                        "all: every trial); the tables and figures say on how many")
    p.add_argument("--lag", type=positive(float), default=1.0, help="fixed-lag window in s (default 1.0)")
    p.add_argument("--settle", type=nonnegative, default=5.0, help="settling time in s for the RMSE (default 5)")
    p.set_defaults(func=cmd_study)

    p = sub.add_parser("demo", help="the main job: simulate Gao & Gu's rocking treadmill and evaluate",
                       description="Simulate Gao & Gu's rocking-treadmill walk (3 deg sin(1.5 pi t)), run the estimators, print the "
                                   "comparison and write the results.")
    p.add_argument("--out", default="demo_out", help="output folder (default: demo_out)")
    p.add_argument("--duration", type=demo_duration, default=30.0,
                   help="log length in s, more than the table's 5 s settling time (default 30)")
    p.set_defaults(func=cmd_demo)
    return parser
