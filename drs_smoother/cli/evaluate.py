"""`drs-smoother evaluate`: the scores of an estimate, printed."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..errors import DrsError
from ..messages import note, warning


def cmd_evaluate(args) -> int:
    import json
    from ..estimates import read_estimate_csv
    from ..evaluation import (estimate_errors, groundtruth_at, nees_from_std, scoring_case, summarize,
                             surface_position_errors, trajectory_metrics)
    from ..logs import read_log
    from ..provenance import estimate_frame, provenance_warnings
    log = read_log(args.log)
    if log.groundtruth is None:
        raise DrsError(f"{args.log}: groundtruth.csv missing: nothing to evaluate against")
    est = read_estimate_csv(args.estimate)
    kind, at_s, flag = _alignment_choice(args.align, args.align_at)
    if not est.t[0] + at_s <= est.t[-1]:
        raise DrsError(f"{flag} {at_s:g}: after the estimate's end ({args.estimate} covers "
                       f"{est.t[0]:.2f}-{est.t[-1]:.2f} s; it is counted from its start)")
    for line in provenance_warnings(args.estimate, args.log, est.t, log.imu.t):
        warning(line)
    frame = estimate_frame(args.estimate)
    truth = log.groundtruth
    if frame is not None:                      # a relative estimate: the truth in its frame
        from ..relative import truth_stream_in_relative_frame
        truth = truth_stream_in_relative_frame(log, frame)
        note(f"a relative estimate: the ground truth is mapped into its frame (the {frame['foot']} sole at "
              f"t = {float(frame['t0']):.3f} s, surface.csv)")
    est, truth, kind, notes = scoring_case(log, est, truth, args.estimate, frame is not None, kind)
    for line in notes:
        note(line + (" (--align none|position|first|se3 to choose)" if "aligned to the truth's" in line else ""))
    err = estimate_errors(est, truth, align_time_s=at_s, align=kind)
    summary = summarize(err, settle_s=args.settle, nees_values=nees_from_std(err, est))
    traj = trajectory_metrics(est, truth, align=err.alignment)
    if log.surface is not None and frame is None:
        aligned = replace(est, p_world_base=err.alignment.apply(est.R_world_base, est.v_world_base, est.p_world_base)[2])
        traj.update(surface_position_errors(aligned, groundtruth_at(log.groundtruth, est.t), log.surface, args.settle))
    if args.json:
        print(json.dumps({**summary.as_dict(), **traj}, indent=2))
    else:
        print(format_summary(summary, Path(args.estimate).name, traj))
    return 0


def _alignment_choice(align, align_at: float | None) -> tuple[str, float, str]:
    """(kind, time in s from the estimate's start, the flag that gave it) of evaluate's --align and --align-at; a
    number given to --align (the earlier form: the position aligned at that time) is --align position at it."""
    if isinstance(align, str):
        return align, 0.0 if align_at is None else align_at, "--align-at"
    return "position", float(align), "--align"


def format_summary(s, name: str, traj: dict | None = None) -> str:
    """A human-readable table of a Summary (and of evaluation.trajectory_metrics)."""
    rows = [
        ("velocity RMSE after settling", f"{s.rmse_v_m_s:.4f} m/s"),
        ("tilt RMSE after settling", f"{s.rmse_tilt_deg:.3f} deg"),
        ("roll / pitch RMSE after settling (world-frame error)", f"{s.rmse_roll_deg:.3f} / {s.rmse_pitch_deg:.3f} deg"),
        ("heading RMSE after settling", f"{s.rmse_yaw_deg:.3f} deg"),
        ("velocity RMSE, whole log", f"{s.rmse_v_all_m_s:.4f} m/s"),
        ("heading RMSE, whole log", f"{s.rmse_yaw_all_deg:.3f} deg"),
        ("final heading error", f"{s.final_yaw_error_deg:.3f} deg"),
        ("final position error", f"{s.final_position_drift_m:.3f} m"),
        ("final height error (vertical, + above)", f"{s.final_height_error_m:+.3f} m"),
        ("convergence: velocity < 0.1 m/s", f"{s.convergence_v_s:.2f} s"),
        ("convergence: tilt < 1 deg", f"{s.convergence_roll_pitch_s:.2f} s"),
        ("convergence: heading < 2 deg", f"{s.convergence_yaw_s:.2f} s"),
    ]
    if s.mean_nees_6dof is not None:
        rows += [("mean NEES (rotation+velocity, world frame, 6 DOF)", f"{s.mean_nees_6dof:.2f} (6 if consistent)"),
                 ("NEES samples within 95% bound", f"{100 * s.nees_within_95_fraction:.1f} %")]
    if traj is not None:
        rows += [("ATE (translation RMSE, aligned as above)", f"{traj['ate_m']:.3f} m"),
                 ("RPE (translation RMSE, 1 frame)", f"{1e3 * traj['rpe_m']:.3f} mm")]
        if "rmse_p_surface_m" in traj:
            x, y, z = traj["rmse_p_surface_xyz_m"]
            rows.append(("position on the surface, RMSE after settling",
                         f"{traj['rmse_p_surface_m']:.3f} m (surface x/y/z {x:.3f}/{y:.3f}/{z:.3f})"))
    w = max(len(r[0]) for r in rows)
    head = f"{name}: {s.duration_s:.1f} s, settled after {s.settle_s:g} s, aligned: {s.alignment}"
    return "\n".join([head] + [f"  {k:<{w}}  {v}" for k, v in rows])
