#!/usr/bin/env python3
"""The flat foot in the filter as points of the sole: does it hold the heading better than the seed's model?

A flat foot that stands still on the surface keeps every point of its sole on the same material point, so
its full orientation is in the state when several sole points are contact columns (`FilterConfig(contacts=
"all")`: SE_{2+K}(3), one column per point in contact, each moving with the surface): the multi-contact
InEKF's group-affine model unchanged, the points' kinematics p_q = p_f + bR_f o_q with Jacobian
J_q = J_pos - [bR_f o_q]x J_rot (checked against Pinocchio in tests/test_flat_foot_points.py). Printed per
log: heading RMSE after --settle s, final heading and position error (`evaluate`'s), for the default filter
(the support foot, the sole/surface normal), the all-contacts policy with one point per foot, and with
2 or 4 points per foot (position only, and with the normal alignment). No foot_velocity.csv: an offset point
moves with the surface's twist at the point, not at the sole (the filter's v~d from surface.csv).
Usage: python scripts/flat_foot_points.py LOG [LOG ...] [--half-length 0.05] [--half-width 0.03] [--settle 2]
"""
from __future__ import annotations

import argparse
import json
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from drs_smoother.cli import main
from drs_smoother.estimates import write_estimate_csv
from drs_smoother.inekf import FilterConfig, run_filter
from drs_smoother.inekf.config import resolve_noise
from drs_smoother.inekf.inputs import Kinematics
from drs_smoother.lie import hat
from drs_smoother.logs import read_log
from drs_smoother.streams import ContactStream


def sole_point_kinematics(p_imu_sole, R_imu_sole, J_pos, J_rot, offsets_sole_m, encoder_std_rad: float):
    """Per sample and (foot, point), foot-major, in the IMU (base) frame: positions (N, F Q, 3), sole
    normals, encoder covariances of the position and the rotation, and J_pos of the points, from the soles'
    p_imu_sole (N, F, 3), R_imu_sole (N, F, 3, 3), J_pos, J_rot (N, F, 3, nq) (robot.sole_kinematics_batch)
    and the points' offsets in the sole frame (Q, 3, metres)."""
    o = np.asarray(offsets_sole_m, float)
    r = np.einsum("nfab,qb->nfqa", R_imu_sole, o)                        # bR_f o_q (N, F, Q, 3)
    pts = p_imu_sole[:, :, None] + r
    Jq = J_pos[:, :, None] - hat(r) @ J_rot[:, :, None]                  # (N, F, Q, 3, nq)
    N, F, Q = r.shape[:3]
    flat = lambda a: a.reshape((N, F * Q) + a.shape[3:])                 # noqa: E731
    n = np.broadcast_to(R_imu_sole[:, :, None, :, 2], (N, F, Q, 3))
    s2 = encoder_std_rad ** 2
    Jr = np.broadcast_to(J_rot[:, :, None], Jq.shape)
    return (flat(pts), flat(np.ascontiguousarray(n)), flat(s2 * Jq @ np.swapaxes(Jq, -1, -2)),
            flat(s2 * Jr @ np.swapaxes(Jr, -1, -2)), flat(Jq))


def point_log(log, offsets_sole_m, encoder_std_rad: float):
    """The log with each foot replaced by its sole points (flags repeated, no foot_velocity.csv) and their
    inputs.Kinematics."""
    p, R, Jp, Jr = log.robot_model().sole_kinematics_batch(log.joints.q)
    Q = len(offsets_sole_m)
    kin = Kinematics(log.joints.t, *sole_point_kinematics(p, R, Jp, Jr, offsets_sole_m, encoder_std_rad))
    names = tuple(f"{foot}{q}" for foot in log.foot_names for q in range(Q))
    contacts = ContactStream(log.contacts.t, np.repeat(log.contacts.in_contact, Q, axis=1))
    return replace(log, metadata=replace(log.metadata, foot_names=names), contacts=contacts, foot_velocity=None,
                   joints=None, foot_force=None, foot_wrench=None, _robot=None), kin


def scores(log_dir: Path, est: Path, settle: float) -> dict:
    import contextlib
    import io
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        main(["evaluate", str(log_dir), str(est), "--settle", str(settle), "--json"])
    return json.loads(out.getvalue())


def main_() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="+", type=Path)
    ap.add_argument("--half-length", type=float, default=0.05, help="toe/heel points' distance from the sole (m)")
    ap.add_argument("--half-width", type=float, default=0.03, help="the 4 points' lateral distance (m)")
    ap.add_argument("--settle", type=float, default=2.0)
    args = ap.parse_args()
    a, b = args.half_length, args.half_width
    cases = {"default (support foot, normal)": None,
             "all contacts, 1 point, normal": ([(0, 0, 0)], "proposed"),
             "2 points, position only": ([(a, 0, 0), (-a, 0, 0)], "position-only"),
             "4 points, position only": ([(a, b, 0), (a, -b, 0), (-a, b, 0), (-a, -b, 0)], "position-only"),
             "4 points, normal": ([(a, b, 0), (a, -b, 0), (-a, b, 0), (-a, -b, 0)], "proposed")}
    print(f"{'log':28s} {'case':32s} yaw RMSE [deg]  final yaw [deg]  final pos [m]")
    with tempfile.TemporaryDirectory() as tmp:
        for path in args.logs:
            log = read_log(path).without_groundtruth()
            cfg = FilterConfig(estimate_bias=False, cov_every=10 ** 9, std_every=10 ** 9)
            enc = resolve_noise(log, cfg)["encoder"]
            for name, case in cases.items():
                if case is None:
                    res = run_filter(log, cfg)
                else:
                    plog, kin = point_log(log, case[0], enc)
                    res = run_filter(plog, replace(cfg, contacts="all", variant=case[1]), kinematics=kin)
                est = write_estimate_csv(res.estimate(), Path(tmp) / "e.csv")
                s = scores(path, est, args.settle)
                print(f"{path.name:28s} {name:32s} {s['rmse_yaw_deg']:14.3f}  {s['final_yaw_error_deg']:15.3f}  "
                      f"{s['final_position_drift_m']:13.4f}")


if __name__ == "__main__":
    main_()
