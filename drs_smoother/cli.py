"""drs-smoother: thin subcommands that parse, call the library and print (the README's command table)."""
from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import replace
from pathlib import Path

from .errors import DrsError, SettingError
from .messages import clear, note, said, warning


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the flag and the problem), exit code 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _number(kind, text):
    """A finite number of the given kind, written plainly (no '1_000': Python's int and float accept it)."""
    from .logs import plain_number_text
    try:
        if not plain_number_text(text):
            raise ValueError
        v = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return v


def _finite(text):
    return _number(float, text)


def _natural(text):
    v = _number(int, text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return v


def _positive(kind):
    def parse(text):
        v = _number(kind, text)
        if v <= 0:
            raise argparse.ArgumentTypeError(f"must be positive, got {text}")
        return v
    return parse


def _nonnegative(text):
    v = _number(float, text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return v


def _sim_config(args):
    from .sim import SimConfig
    from .sim.sensors import SensorConfig
    sens = SensorConfig(imu_hz=args.imu_rate, joints_hz=args.imu_rate, contacts_hz=args.imu_rate,
                        jitter_s=args.jitter, contact_delay_s=args.contact_delay)
    if args.imu_bias:
        sens = replace(sens, gyro_bias=1e-4, accel_bias=1e-3, initial_gyro_bias=0.005, initial_accel_bias=0.05)
    if args.noise_free:
        sens = replace(sens, gyro=0.0, accel=0.0, encoder=0.0, foot_velocity=0.0, surface_orientation=0.0,
                       gyro_bias=0.0, accel_bias=0.0, initial_gyro_bias=0.0, initial_accel_bias=0.0)
    return SimConfig(scenario=args.scenario, duration_s=args.duration, seed=args.seed,
                     belt_speed_m_s=args.belt_speed, sensors=sens, heading_deg=args.heading,
                     imu_mount=_imu_mount(args.imu_mount))


def _imu_mount(text: str | None):
    """--imu-mount R,P,Y[,X,Y,Z] (deg, m) -> a 6-tuple, or None."""
    if text is None:
        return None
    parts = text.split(",")
    try:
        if len(parts) not in (3, 6):
            raise ValueError
        values = [_finite(x) for x in parts]
    except (ValueError, argparse.ArgumentTypeError):
        raise DrsError(f"--imu-mount: expected ROLL,PITCH,YAW[,X,Y,Z] (deg, m), got '{text}'") from None
    return tuple(values + [0.0] * (6 - len(values)))


def _add_sim_flags(p):
    from .sim.surface import SCENARIOS
    p.add_argument("--scenario", default="rocking-treadmill", choices=list(SCENARIOS),
                   help="surface motion (default: rocking-treadmill, pitch 3 deg sin(1.5 pi t))")
    p.add_argument("--duration", type=_positive(float), default=30.0, help="log length in s (default 30)")
    p.add_argument("--seed", type=_natural, default=0, help="random seed (default 0)")
    p.add_argument("--belt-speed", type=_finite, default=None, help="treadmill belt speed in m/s (default 0.4)")
    p.add_argument("--imu-rate", type=_positive(float), default=500.0, help="IMU, encoder and contact rate in Hz (default 500)")
    p.add_argument("--jitter", type=_nonnegative, default=2e-4, help="time-stamp jitter std in s of non-IMU streams (default 2e-4)")
    p.add_argument("--contact-delay", type=_nonnegative, default=0.0, help="contact detection delay in s (default 0)")
    p.add_argument("--imu-bias", action="store_true", help="add IMU biases with a random walk")
    p.add_argument("--imu-mount", default=None, metavar="R,P,Y[,X,Y,Z]",
                   help="mount the IMU rotated (roll, pitch, yaw in deg, the URDF's rpy) and offset (m) from the "
                        "URDF's imu frame: a frame imu_mounted added to a copy of the URDF, the log's imu_frame")
    p.add_argument("--heading", type=_finite, default=0.0,
                   help="turn the surface and the walk about the world's vertical by this many degrees (default 0: "
                        "the estimators' start, yaw 0, is then near the truth's)")
    p.add_argument("--noise-free", action="store_true", help="no sensor noise at all (for checks)")


def cmd_simulate(args) -> int:
    from .logs import read_log
    from .progress import Progress
    from .sim import simulate, write_simulation
    from .logs import prepare_log_folder
    progress = Progress("simulate")
    config = _sim_config(args)
    prepare_log_folder(args.out, args.force)
    if args.camera:
        from .sim.camera import CameraConfig
        config = replace(config, camera=CameraConfig(rate_hz=args.camera_rate, exposure_s=args.exposure,
                                                     pixel_noise=args.pixel_noise),
                         foot_velocity_csv=args.keep_foot_velocity)
    elif args.keep_foot_velocity:
        raise DrsError("--keep-foot-velocity: only with --camera")
    if args.foot_imu:
        from .sim.sensors import FootImuConfig
        config = replace(config, foot_imu=FootImuConfig(rate_hz=args.foot_imu_rate))
    log, extra = simulate(config, progress=progress)
    out = write_simulation(log, extra, args.out, progress=progress)
    read_log(out)  # the written log must read back
    cam = f", {len(log.frames.t)} camera frames (run `drs-smoother detect {out}` next)" if args.camera else ""
    progress.done(f": {args.scenario}, {args.duration:g} s, seed {args.seed}{cam} -> {out}")
    return 0


def cmd_detect(args) -> int:
    from .logs import ArucoStream, read_log, write_table
    from .progress import Progress
    from .vision.base_pose import camera_base_poses
    from .vision.detect import detect_log
    log = read_log(args.log)
    progress = Progress("detect")
    aruco, report = detect_log(log, progress=progress)
    out = Path(args.log) / ArucoStream.FILE
    write_table(out, ArucoStream.columns({}), aruco.t, aruco.to_array({}), int_cols=1)
    progress.done(f": {report.summary()} -> {out}")
    if report.unreadable:
        for name, reason in report.unreadable[:5]:
            note(f"{name}: {reason} (frame skipped)")
    if len(aruco.t) and log.surface is None:
        note("no surface.csv: the camera's base poses (on the surface, in the world) are not computed")
    elif len(aruco.t):
        cam = camera_base_poses(replace(log, aruco=aruco))
        rot, pos = cam.std_summary()
        std = (f"; base pose std {math.degrees(rot):.3f} deg, {100 * pos:.2f} cm (median)" if cam.report.poses
               else "")
        note(f"{cam.report.summary()}{std}")
    if log.foot_velocity is not None:
        note("the log also has foot_velocity.csv: the estimators take v~d from it, the camera's base poses "
              "as measurements")
    return 0


def cmd_filter(args) -> int:
    from .estimates import write_estimate_csv, write_tum
    from .inekf import FilterConfig, run_filter
    from .inekf.filter import filter_estimate
    from .progress import Progress
    _check_estimate_outputs(args)
    _resolve_variant(args)
    rerun_log = _rerun_log(args)
    config = FilterConfig(variant=_filter_variant(args.variant), debounce_s=args.debounce,
                          estimate_bias=_estimate_bias(args))
    log, source, frame, init, config = _estimation_case(args, config)
    _warn_debounce(log, args.debounce)
    progress = Progress(f"filter ({args.variant}, contacts: {config.contacts})")
    run_config = replace(config, cov_every=10 ** 9, std_every=1)                 # std columns
    if config.estimate_bias is None:
        from .bias_choice import choose_bias_model
        choice = choose_bias_model(log, run_config, init, progress=progress)
        result = choice.result
        note(choice.note())
    else:
        result = run_filter(log, run_config, init, progress=progress)
    est = filter_estimate(result)
    out = write_estimate_csv(est, args.output)
    _drop_old_sidecar(args.output)
    msg = f": {len(est.t)} estimates -> {out}"
    if args.tum:
        msg += f", TUM -> {write_tum(est, Path(args.output).with_suffix('.tum'))}"
    progress.done(msg)
    _report_stats(result.stats if frame is None else replace(result.stats, fallback_steps=0), source)
    _write_sidecar(args, "filter", est, source, frame)
    _write_rerun(args, rerun_log, est, "filter", frame)
    return 0


def cmd_smooth(args) -> int:
    from .estimates import write_estimate_csv, write_tum
    from .inekf import FilterConfig
    from .progress import Progress
    from .smoother.batch import smooth_batch, smoother_estimate
    from .smoother.fixed_lag import smooth_fixed_lag
    from .smoother.graph import SmootherConfig
    _check_estimate_outputs(args)
    _resolve_variant(args)
    rerun_log = _rerun_log(args)
    if args.mode == "batch" and args.estimates != "online":
        raise DrsError("--estimates: only with --mode fixed-lag (the batch smoother has one estimate per keyframe)")
    rate = args.keyframe_rate or SmootherConfig.keyframe_hz
    fcfg = FilterConfig(variant=_filter_variant(args.variant), debounce_s=args.debounce,
                        estimate_bias=_estimate_bias(args))
    log, source, frame, init, fcfg = _estimation_case(args, fcfg)
    _warn_debounce(log, args.debounce)
    progress = Progress(f"smooth ({args.mode})")
    if fcfg.estimate_bias is None:
        from .bias_choice import choose_bias_model
        from .inekf.config import default_initial_state
        if init is None:
            init = default_initial_state(log, fcfg, False)
        choice = choose_bias_model(log, replace(fcfg, cov_every=10 ** 9, std_every=10 ** 9), init, progress=progress)
        log, fcfg, init = choice.log, choice.config, choice.init
        note(choice.note())
    config = SmootherConfig(keyframe_hz=rate, filter=fcfg)
    if args.mode == "batch":
        result = smooth_batch(log, config, init, covariances=not args.no_cov, progress=progress)
    else:
        result = smooth_fixed_lag(log, config, args.lag, init, covariances=not args.no_cov, progress=progress,
                                  cov_every=args.cov_every, estimates=args.estimates)
    est = smoother_estimate(result)
    out = write_estimate_csv(est, args.output)
    _drop_old_sidecar(args.output)
    s = result.stats
    if args.mode == "batch":
        work = (f"{s['iterations']} Levenberg-Marquardt iterations (error {s['initial_error']:.4g} -> "
                f"{s['final_error']:.4g}), solve {s['optimize_s']:.1f} s, covariances {s['covariance_s']:.1f} s")
    else:
        work = (f"lag {s['lag_s']:g} s, update mean {1e3 * s['update_mean_s']:.1f} ms, "
                f"p99 {1e3 * s['update_p99_s']:.1f} ms, max {1e3 * s['update_max_s']:.1f} ms, "
                f"{s['iterations_mean']:.2f} iterations per update")
    msg = (f": {s['keyframes']} keyframes, front end {s['front_end_s']:.1f} s, graph {s['graph_s']:.1f} s, "
           f"{work} -> {out}")
    if args.tum:
        msg += f", TUM -> {write_tum(est, Path(args.output).with_suffix('.tum'))}"
    progress.done(msg)
    if s.get("passes") == 2:
        note(f"the start's position prior is wide (the log observes the position): solved twice, the second time with "
             f"the front end restarted from the first solve's start (final error {s['first_final_error']:.4g} -> "
             f"{s['final_error']:.4g})")
    if args.mode == "batch" and not s["converged"]:
        note(f"Levenberg-Marquardt stopped at its {s['iterations']}-iteration cap before converging "
              f"(relative decrease still above {config.relative_tolerance:g})")
    _report_stats(s["front_end"] if frame is None else replace(s["front_end"], fallback_steps=0), source)
    _write_sidecar(args, f"smooth {args.mode}", est, source, frame)
    _write_rerun(args, rerun_log, est, f"smooth-{args.mode}", frame)
    return 0


def _with_noise(log, text: str | None):
    """The log with --noise's entries over its metadata's noise."""
    if not text:
        return log
    from .importers.common import parse_noise
    meta = replace(log.metadata, noise={**log.metadata.noise, **parse_noise(text)})
    return replace(log, metadata=meta)


def _estimation_log(path, variant: str, noise: str | None = None, relative_hint: bool = True):
    """The log an estimator runs on, without its ground truth (and with --noise over its noise): refused
    in one line when no estimate of it could be right (log_checks), with a note on what the estimate
    will not cover."""
    from .log_checks import check_log
    from .logs import read_log
    log = _with_noise(read_log(path, groundtruth=False), noise)
    for line in check_log(log, uses_surface=variant != "static-contact", relative_hint=relative_hint):
        note(line)
    return log


def _check_estimate_outputs(args) -> None:
    """-o (and the TUM file beside it) must be new files or files of no input of the run: checked before the work."""
    from .atomic import check_outputs
    from .provenance import sidecar_path
    outputs = {"-o": args.output}
    if Path(args.output).is_file() or not Path(args.output).exists():
        outputs["the estimate's sidecar"] = sidecar_path(args.output)
    if args.tum:
        outputs["--tum"] = Path(args.output).with_suffix(".tum")
    from .initial import init_input
    extra = [p for p in [init_input(args.init)] if p is not None and p.is_file()]
    check_outputs({**outputs, **_rerun_output(args)}, inputs=[args.log, *extra])


def _rerun_output(args) -> dict:
    """{'--rerun': OUT.rrd} to check before the work (rerun-sdk must be there), or {} without the flag."""
    if not args.rerun:
        return {}
    from .rerun_export import require_rerun
    require_rerun()
    return {"--rerun": args.rerun}


def _rerun_log(args):
    """For --rerun, the log with its ground truth, read before the work (a fault in it stops the run before
    any output is written); None without the flag."""
    if not args.rerun:
        return None
    from .logs import read_log
    return read_log(args.log)


def _write_rerun(args, log, est, name: str, frame=None) -> None:
    """--rerun OUT.rrd: the estimate with the log's ground truth (in a relative estimate's frame) and surface."""
    if log is None:
        return
    from .rerun_export import write_rrd
    truth = None
    if frame is not None:
        from .relative import truth_stream_in_relative_frame
        truth = None
        if log.groundtruth is not None:
            try:
                truth = truth_stream_in_relative_frame(log, frame.as_dict())      # S' is placed with surface.csv
            except DrsError as exc:
                note(f"--rerun: the truth is not drawn ({exc})")
        log = replace(log, surface=None, groundtruth=None, groundtruth_feet=None)
    note(f"--rerun: {write_rrd(args.rerun, log, est, name, truth)} (open it with `rerun {args.rerun}`)")


def _drop_old_sidecar(output) -> None:
    """A previous run's EST.json goes once the new EST.csv is in place: if the new sidecar cannot be
    written, none is left to describe an estimate it does not belong to (a failed CSV write leaves
    both old files)."""
    from .provenance import sidecar_path
    side = sidecar_path(output)
    if side.is_file() and (Path(output).is_file() or not Path(output).exists()):
        side.unlink()


def _write_sidecar(args, estimator: str, est, camera, frame=None) -> None:
    """EST.json beside EST.csv: the source log, the estimator, its options (the command's flags), the
    frame of a relative estimate (relative.RelativeFrame), the notes and warnings the run printed."""
    from .provenance import write_sidecar
    options = {k: v for k, v in vars(args).items() if k not in ("func", "log", "output", "command")}
    options["camera"] = "base poses" if camera is not None and not camera.skipped else "none"
    if frame is not None:
        options["frame"] = frame.as_dict()
    write_sidecar(args.output, args.log, estimator, options, est.t, messages=said())


def _contact_policy(args, log) -> str:
    """--contacts, or its default for the log: all with more than two feet (said in a note), else support."""
    if args.contacts is None:
        args.contacts = "all" if len(log.foot_names) > 2 else "support"      # (the sidecar records it)
        if args.contacts == "all":
            note(f"{len(log.foot_names)} feet: --contacts all (one contact column per foot on the ground; "
                  "--contacts support for a single support foot, Gao & Gu's contact model)")
    return args.contacts


def _resolve_variant(args) -> str:
    """--variant, or the richest the log supports (estimators.variant_for_log, said in a note)."""
    if args.variant is None and not Path(args.log).is_dir():
        args.variant = "proposed"                # (reading the log says what is wrong with it)
    if args.variant is None:
        from .estimators import variant_for_log
        args.variant, why = variant_for_log(args.log)          # (the sidecar records it)
        note(f"--variant {args.variant} ({why})")
    return args.variant


def _estimate_bias(args) -> bool | None:
    """True with --bias, False with --no-bias, else None: the log's data decide (bias_choice.py). With
    --variant relative only --bias estimates them (the foot IMUs' biases are not modelled, and the
    virtual IMU's would turn with the joints)."""
    if args.variant == "relative":
        return bool(args.bias)
    return True if args.bias else False if args.no_bias else None


def _filter_variant(variant: str) -> str:
    """The FilterConfig variant of a command's --variant (relative: proposed, on the relative log)."""
    return "proposed" if variant == "relative" else variant


def _estimation_case(args, config):
    """(log, camera source, relative frame, initial state, filter config) an estimator runs: the log
    with its camera resolved, or for --variant relative the log in relative form (relative.py)."""
    from .sources import resolve_camera
    if args.variant != "relative":
        log, source = resolve_camera(_estimation_log(args.log, args.variant, args.noise))
        config = replace(config, contacts=_contact_policy(args, log))
        init = None
        if not args.init and args.command in ("filter", "smooth"):
            from .heading_search import searched_start
            init, found = searched_start(log, config)
            if found is not None:
                note(found.note())
        if args.init:
            from .initial import initial_state, log_from, start_time
            spec, t_start = start_time(args.init)
            if t_start is not None:
                log = log_from(log, t_start)
                note(f"--init {args.init}: the run starts at t = {log.imu.t[0]:.3f} s")
            with_bias = bool(config.estimate_bias) if config.estimate_bias is not None else False   # (bias_choice)
            init = initial_state(spec, args.log, log, config, with_bias)
        return log, source, None, init, config
    if args.init:
        raise DrsError("--init: not with --variant relative (it starts from the first support sole, its frame)")
    from .log_checks import check_specific_force
    from .logs import read_log
    from .relative import relative_case
    log = _with_noise(read_log(args.log, groundtruth=False), args.noise)
    check_specific_force(log)
    if log.surface is not None or log.foot_velocity is not None or log.aruco is not None:
        note("--variant relative uses no surface.csv, foot_velocity.csv or camera: they are ignored")
    rel, frame, cfg, init = relative_case(log, replace(config, contacts=_contact_policy(args, log)))
    note(f"estimates relative to the surface, in the frame of the {frame.foot} sole at "
          f"t = {frame.t0:.3f} s (origin at its point, heading along it; z: the surface normal)")
    return rel, None, frame, init, cfg


def _warn_debounce(log, debounce_s: float) -> None:
    """A debounce shorter than the contact period delays every confirmed change by one sample."""
    import numpy as np
    t = log.contacts.t
    period = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    if debounce_s > 0 and period > debounce_s:
        note(f"contacts.csv has one sample every {period:.3f} s, longer than --debounce {debounce_s:g} s: "
              "each contact change is confirmed one sample late; use --debounce 0 for event-rate contacts")


def _report_stats(stats, camera) -> None:
    """Data faults the estimator handled (stats.FilterStats), one line on stderr (never hidden); the
    camera path's figures when it gave the v~d (sources.CameraSource)."""
    notes = stats.notes()
    if notes:
        note("; ".join(notes))
    if camera is not None:
        note(camera.note())


def cmd_import(args) -> int:
    from .importers.common import parse_noise, parse_pose
    from .logs import prepare_log_folder
    noise = parse_noise(args.noise)
    prepare_log_folder(args.out, args.force, inputs=(args.src, getattr(args, "urdf", None),
                                                     getattr(args, "topics", None)))
    if args.format == "gtsam-legged":
        from .importers.gtsam_legged import import_gtsam_legged
        R, t = parse_pose(args.body_p_imu, "--body-p-imu") if args.body_p_imu else (None, None)
        report = import_gtsam_legged(args.src, args.out, R, t, noise)
    else:
        from .importers.rosbag import import_rosbag, load_mapping
        flags = {k: getattr(args, k) for k in ("imu", "joints", "contacts", "groundtruth", "surface", "urdf",
                                               "imu_frame", "feet", "stamp", "belt_velocity")}
        flags["noise"] = noise or None
        report = import_rosbag(args.src, args.out, load_mapping(args.topics, flags))
    print(f"import {args.format}: {report.summary()} -> {report.out}", file=sys.stderr)
    for line in report.notes:
        note(line)
    return 0


def cmd_replay(args) -> int:
    _resolve_variant(args)
    import json
    from .inekf import FilterConfig
    from .progress import Progress
    from .replay import replay
    from .smoother.graph import SmootherConfig
    log = _estimation_log(args.log, args.variant, args.noise)
    fcfg = FilterConfig(variant=args.variant, contacts=_contact_policy(args, log), debounce_s=args.debounce,
                        estimate_bias=_estimate_bias(args))
    config = fcfg if args.estimator == "filter" else SmootherConfig(keyframe_hz=args.keyframe_rate, filter=fcfg)
    if args.rerun:
        from .atomic import check_outputs
        check_outputs(_rerun_output(args), inputs=[args.log])
    rerun_log = _rerun_log(args)
    progress = Progress(f"replay ({args.estimator}, speed {args.speed:g})")
    rep = replay(log, args.estimator, args.speed, args.deadline, args.tolerance, config, args.lag, progress=progress,
                 keep_estimates=bool(args.rerun))
    progress.done("")
    for line in rep.warnings:
        warning(line)
    print(json.dumps(rep.as_dict(), indent=2) if args.json else rep.table())
    if args.rerun:
        if rep.estimates is None:
            raise DrsError("--rerun: the estimator gave no estimate (no recording written)")
        _write_rerun(args, rerun_log, rep.estimates, f"replay-{args.estimator}")
    return 0


def cmd_evaluate(args) -> int:
    import json
    from .estimates import read_estimate_csv
    from .evaluation import (estimate_errors, groundtruth_at, nees_from_std, scoring_case, summarize,
                             surface_position_errors, trajectory_metrics)
    from .logs import read_log
    from .provenance import estimate_frame, provenance_warnings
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
        from .relative import truth_stream_in_relative_frame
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


def _align_value(text: str):
    """evaluate --align: auto, an alignment.KINDS name, or (the earlier form) a time in s."""
    from .alignment import KINDS
    if text in KINDS + ("auto",):
        return text
    try:
        return _nonnegative(text)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"one of auto, {', '.join(KINDS)}, or a time in s ({exc})") from None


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


def cmd_tune(args) -> int:
    _resolve_variant(args)
    import json
    from .inekf import FilterConfig
    from .progress import Progress
    from .sources import resolve_camera
    from .tuning import format_result, tune
    log, _ = resolve_camera(_estimation_log(args.log, args.variant, relative_hint=False))
    own = dict(log.metadata.noise)              # the block is the log's own noise with the tuned values
    log = _with_noise(log, args.noise)
    config = FilterConfig(variant=args.variant, contacts=_contact_policy(args, log), debounce_s=args.debounce,
                          estimate_bias=_estimate_bias(args))
    progress = Progress("tune")
    if config.estimate_bias is None:          # the values are for the model the filter's default keeps
        from .bias_choice import choose_bias_model
        choice = choose_bias_model(log, replace(config, cov_every=10 ** 9, std_every=10 ** 9))
        log, config = choice.log, choice.config
        note(choice.note())
    res = tune(log, config, check=not args.no_check, progress=progress, own_noise=own)
    progress.done(f": {res.evaluations} filter runs")
    if args.json:
        print(json.dumps({"noise": res.noise_block(), "before": res.before, "how": res.how,
                          "nis_before": res.nis_before, "nis_after": res.nis_after,
                          "loglik_before": res.loglik_before, "loglik_after": res.loglik_after,
                          "checks": {k: list(v) for k, v in res.checks.items()}, "kept": res.kept}, indent=2))
    else:
        print(format_result(res))
        print("\nmetadata.json:\n" + json.dumps({"noise": res.noise_block()}, indent=2))
    if args.write:
        note(f"--write: {_write_noise_block(Path(args.log) / 'metadata.json', res.noise_block())}: its noise block "
             "replaced (everything else kept)")
    return 0


def _write_noise_block(path: Path, noise: dict) -> Path:
    """metadata.json with its 'noise' replaced, written whole (a temporary file renamed over it)."""
    import json
    from .atomic import atomic_open
    meta = json.loads(path.read_text())
    meta["noise"] = noise
    with atomic_open(path, "w") as fh:
        json.dump(meta, fh, indent=2)
        fh.write("\n")
    return path


def cmd_report(args) -> int:
    from .atomic import check_outputs
    from .log_checks import check_log
    from .logs import read_log
    from .report import DEFAULT_SETTLE_S, build_report, default_settle_s, load_runs, write_report
    from .provenance import sidecar_path
    sidecars = [sidecar_path(e) for e in args.estimates if sidecar_path(e).is_file()]
    check_outputs({"-o": args.output}, inputs=[args.log, *args.estimates, *sidecars])
    log = read_log(args.log)
    runs = load_runs(log, args.log, args.estimates, args.align)
    title = args.title or f"drs-smoother report: {Path(args.log).resolve().name}"
    try:
        log_notes = check_log(log)
    except DrsError as exc:                 # the page still shows the log: the reason is one of its notes
        log_notes = [f"no estimator of the world frame can run on this log as it stands: {exc}"]
        warning(log_notes[0])
    for run in runs:
        for line in run.warnings:
            warning(f"{run.name}: {line}")
    settle = args.settle
    if settle is None:
        settle = default_settle_s(runs)
        if settle < DEFAULT_SETTLE_S:
            note(f"--settle: {settle:g} s, half the shortest estimate (5 s unless an estimate is shorter than 10 s)")
    page = build_report(log, runs, title, log_notes=log_notes, settle_s=settle)
    out = write_report(args.output, page)
    extra = "" if log.groundtruth is not None else " (no groundtruth.csv: trajectories, contacts and notes only)"
    print(f"report: {len(runs)} estimate{'s' if len(runs) != 1 else ''} -> {out}{extra}", file=sys.stderr)
    return 0


def cmd_study(args) -> int:
    from .progress import Progress
    from .sim import SimConfig, simulate
    from .study import InitialErrorSpec, StudyConfig, markdown_table, run_study, write_study
    from .estimators import ESTIMATORS
    estimators = tuple(args.estimators.split(",")) if args.estimators else ESTIMATORS
    config = StudyConfig(scenario=args.scenario, duration_s=args.duration, trials=args.trials, seed=args.seed,
                         errors=InitialErrorSpec(args.roll_pitch_deg, args.yaw_deg, args.velocity, args.position),
                         estimators=estimators, lag_s=args.lag, settle_s=args.settle)
    progress = Progress("study")
    if args.log is None:
        log, _ = simulate(SimConfig(scenario=args.scenario, duration_s=args.duration, seed=args.seed),
                          progress=progress)
    else:                       # a recording with ground truth: the initial errors drawn around its first state
        from .log_checks import check_log
        from .logs import read_log
        from .sources import resolve_camera
        log = read_log(args.log)
        if log.groundtruth is None:
            raise DrsError(f"--log: {args.log} has no groundtruth.csv: the study draws its initial errors around it")
        for line in check_log(log):
            note(line)
        log, _ = resolve_camera(log)
        from .evaluation import reference_velocity
        gt, smoothed = reference_velocity(log.groundtruth)
        if smoothed:
            note(smoothed)
            log = replace(log, groundtruth=gt)
        config = replace(config, scenario=f"log {Path(args.log).name}",
                         duration_s=float(log.imu.t[-1] - log.imu.t[0]))
    from .alignment import default_alignment
    kind, why = default_alignment(log, False)
    note(f"errors after aligning each estimate's world: {kind} ({why}; the trials start around the truth with "
         "random errors)")
    config = replace(config, align=kind)
    study = run_study(log, config, workers=args.workers, scheduler=args.scheduler, progress=progress)
    paths = write_study(study, Path(args.out), log)
    progress.done(f": {args.trials} trials x {len(estimators)} estimators in {study.wall_s:.0f} s on {study.workers}")
    print(markdown_table(study))
    print("\n" + "\n".join(f"{k}: {v}" for k, v in paths.items()))
    notes = sorted({r.note for r in study.results if r.note})
    for line in notes[:5]:
        note(line)
    return 0


def _demo_duration(text):
    """The demo's table gives RMSE after 5 s: a log must be longer than that."""
    v = _number(float, text)
    if v <= 5.0:
        raise argparse.ArgumentTypeError(f"must be longer than the table's 5 s settling time, got {text}")
    return v


def cmd_demo(args) -> int:
    from .demo import run_demo
    run_demo(Path(args.out), duration_s=args.duration)
    return 0


def _add_rerun_flag(p) -> None:
    p.add_argument("--rerun", default=None, metavar="OUT.rrd",
                   help="also write a Rerun recording: base, feet, surface, estimated and true trajectories over "
                        "time (needs rerun-sdk: pip install 'drs-smoother[rerun]')")


def _add_init_flag(p) -> None:
    p.add_argument("--init", default=None, metavar="SPEC",
                   help="where to start instead of roll/pitch from the accelerometer, yaw 0, v = 0, p = 0: "
                        "groundtruth (groundtruth.csv at the first IMU sample), estimate:EST.csv (that "
                        "estimate's row there, its std columns as the prior), either with @T to start the run "
                        "at T s, or yaw=DEG[,x=M,y=M,z=M]")


def _add_contact_flags(p) -> None:
    """--contacts and --debounce: the contact policy of the filter (and of a smoother's graph); --noise;
    --bias / --no-bias."""
    from .inekf.config import POLICIES
    bias = p.add_mutually_exclusive_group()
    bias.add_argument("--bias", action="store_true",
                      help="estimate the IMU's gyro and accelerometer biases, random walks from metadata.json's "
                           "gyro_bias/accel_bias or 1e-4 rad/s/sqrt(Hz) and 1e-3 m/s^2/sqrt(Hz) (default without "
                           "--bias/--no-bias: the bias-free and the bias filter both run, a still start's biases "
                           "read off, and the model the log's innovation likelihood favours is kept, said in a note; "
                           "with --variant relative: none without --bias)")
    bias.add_argument("--no-bias", action="store_true", help="do not estimate IMU biases (the state of Gao & Gu's DRS filter)")
    p.add_argument("--debounce", type=_nonnegative, default=0.02, help="contact debounce time in s (default 0.02)")
    p.add_argument("--noise", default=None, metavar="KEY=VALUE,...",
                   help="override metadata.json's noise entries for this run (keys as there: gyro, accel, "
                        "gyro_bias, accel_bias, encoder, foot_velocity, surface_orientation, ...; densities per "
                        "sqrt(Hz), stds per sample)")
    p.add_argument("--contacts", default=None, choices=POLICIES,
                   help="contact columns: support (Gao & Gu's single-support-foot model: one support foot, a jump "
                        "at a switch; the default with one or two feet) or all (one column per foot on the ground, added at touchdown, "
                        "removed at lift-off; the default with more than two feet)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="drs-smoother", description="State estimation for bipedal walking on dynamic rigid surfaces.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("simulate", help="write a simulated walking log with ground truth",
                       description="Simulate a biped walking on a moving rigid surface and write a walking log "
                                   "(docs/formats.md) with ground truth.")
    p.add_argument("out", metavar="OUT", help="output log folder (new or empty; see --force)")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty folder: the log files already there are removed first")
    _add_sim_flags(p)
    p.add_argument("--camera", action="store_true",
                   help="render the head camera's frames of ArUco markers on the surface (frames.csv + "
                        "frames/*.png, camera and markers in metadata.json); the camera then replaces "
                        "foot_velocity.csv (v~d from the surface's motion): run `detect` next")
    p.add_argument("--keep-foot-velocity", action="store_true", help="with --camera: also write foot_velocity.csv")
    p.add_argument("--camera-rate", type=_positive(float), default=30.0, help="camera frame rate in Hz (default 30)")
    p.add_argument("--exposure", type=_nonnegative, default=0.0,
                   help="exposure time in s for motion blur (default 0: none)")
    p.add_argument("--pixel-noise", type=_nonnegative, default=2.0, help="image noise std in grey levels (default 2)")
    p.add_argument("--foot-imu", action="store_true",
                   help="also write foot_imu.csv: an IMU on each foot (its URDF frame and noise in metadata.json "
                        "robot.foot_imus), on its own clock")
    p.add_argument("--foot-imu-rate", type=_positive(float), default=400.0,
                   help="with --foot-imu: its rate in Hz (default 400)")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("detect", help="detect the ArUco markers in a log's camera frames (writes aruco.csv)",
                       description="Read frames.csv and its images, detect the markers of metadata.json "
                                   "(cv2.aruco, sub-pixel corners) and write aruco.csv into the log; the "
                                   "estimators then measure the base's pose on the surface with it.")
    p.add_argument("log", metavar="LOG", help="walking-log folder with frames.csv")
    p.set_defaults(func=cmd_detect)

    from .inekf import VARIANTS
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
    _add_init_flag(p)
    _add_rerun_flag(p)
    _add_contact_flags(p)
    p.set_defaults(func=cmd_filter)

    p = sub.add_parser("smooth", help="run the GTSAM factor-graph smoother over a walking log",
                       description="Smooth a walking log with the DRS factor graph (preintegrated IMU, "
                                   "contact-velocity foot motion, leg kinematics, support switching, normal "
                                   "alignment), initialised by the InEKF. Estimates at the keyframes.")
    p.add_argument("log", metavar="LOG", help="walking-log folder")
    p.add_argument("-o", "--output", required=True, metavar="EST.csv", help="estimate CSV to write")
    p.add_argument("--mode", default="batch", choices=["batch", "fixed-lag"],
                   help="batch (default: the whole log) or fixed-lag (GTSAM's IncrementalFixedLagSmoother, iSAM2; "
                        "see --estimates)")
    p.add_argument("--estimates", default="online", choices=["online", "lagged"],
                   help="fixed-lag output: online (default: each keyframe's estimate when it is the newest, as a "
                        "robot has it at that time) or lagged (each keyframe's estimate when it leaves the window: "
                        "smoothed, available --lag seconds later)")
    p.add_argument("--lag", type=_positive(float), default=1.0, help="fixed-lag window in s (default 1.0)")
    p.add_argument("--keyframe-rate", type=_positive(float), default=None,
                   help="keyframes per second (default 50; for fixed-lag each update must finish within a "
                        "keyframe period)")
    p.add_argument("--variant", default=None, choices=VARIANTS + ("relative",),
                   help="measurement model, as for filter")
    _add_contact_flags(p)
    p.add_argument("--no-cov", action="store_true", help="skip the marginal covariances (no std columns)")
    p.add_argument("--cov-every", type=_positive(int), default=10, metavar="N",
                   help="fixed-lag: marginal covariance at every N-th keyframe, held between (default 10: "
                        "5 Hz at 50 Hz keyframes; each costs 7-20 ms)")
    p.add_argument("--tum", action="store_true", help="also write the TUM trajectory (EST.tum)")
    _add_init_flag(p)
    _add_rerun_flag(p)
    p.set_defaults(func=cmd_smooth)

    p = sub.add_parser("replay", help="stream a log through the online API in real time; latency table",
                       description="Stream a walking log through the online estimator (the streaming API) at "
                                   "its own time stamps, scaled by --speed, and report the latency of every "
                                   "measurement (mean, p99, max) and the deadline misses.")
    p.add_argument("log", metavar="LOG", help="walking-log folder")
    p.add_argument("--estimator", default="filter", choices=["filter", "fixed-lag"],
                   help="filter (the InEKF, default) or fixed-lag (the fixed-lag smoother with its InEKF front end)")
    p.add_argument("--speed", type=_nonnegative, default=1.0, help="x real time (default 1; 0: as fast as possible)")
    p.add_argument("--deadline", type=_positive(float), default=None, metavar="S",
                   help="latency deadline in s (default: one IMU period)")
    p.add_argument("--tolerance", type=_nonnegative, default=0.0, metavar="S",
                   help="out-of-order tolerance in s: arrivals this much late are buffered (default 0)")
    p.add_argument("--lag", type=_positive(float), default=1.0, help="fixed-lag window in s (default 1.0)")
    p.add_argument("--keyframe-rate", type=_positive(float), default=50.0,
                   help="fixed-lag keyframes per second (default 50, as for smooth --mode fixed-lag)")
    p.add_argument("--variant", default=None, choices=VARIANTS, help="measurement model, as for filter")
    _add_contact_flags(p)
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    _add_rerun_flag(p)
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
                   help="YAML with keys imu, joints, contacts, groundtruth, surface, urdf, imu_frame, feet, stamp, noise")
    r.add_argument("--imu", metavar="TOPIC", help="sensor_msgs/Imu topic")
    r.add_argument("--joints", metavar="TOPIC", help="sensor_msgs/JointState topic")
    r.add_argument("--contacts", metavar="TOPIC", help="std_msgs *MultiArray topic: one 0/1 per foot, in --feet order")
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
    p.add_argument("--settle", type=_nonnegative, default=5.0, help="RMSE after this many seconds (default 5)")
    p.add_argument("--align", default="auto", type=_align_value,
                   help="align the estimate's world to the truth's before scoring: none, position (shift at the "
                        "--align-at time), first (yaw and position of the pose at that time), se3 (Umeyama, as "
                        "evo_ape -a); default auto: what the log leaves unobservable (none from the truth or where "
                        "the log observes heading and position, position on a rotating surface, first otherwise)")
    p.add_argument("--align-at", type=_nonnegative, default=None, metavar="S",
                   help="the time (s from the estimate's start) of the pose that position and first align (default 0)")
    p.set_defaults(func=cmd_evaluate)

    from .estimators import FILTER_VARIANTS
    p = sub.add_parser("tune", help="estimate a log's noise values (for metadata.json's noise block)",
                       description="Estimate the noise values of a log: the sensors' white noise (gyro, accel, "
                                   "encoder or foot_position, foot_velocity, surface_orientation) from each "
                                   "stream's noise floor, the contact point's slip density by maximising the "
                                   "filter's innovation likelihood; print them with the NIS per measurement "
                                   "before and after, and the noise block for metadata.json.")
    p.add_argument("log", metavar="LOG", help="walking-log folder")
    p.add_argument("--variant", default=None, choices=FILTER_VARIANTS,
                   help="the filter variant the values are for (default: as for filter)")
    _add_contact_flags(p)                  # --contacts, --debounce, --noise (the values before), --bias/--no-bias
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
    p.add_argument("--settle", type=_nonnegative, default=None,
                   help="summary RMSE after this many seconds (default 5, or half the shortest estimate)")
    p.add_argument("--title", default=None, help="the page's title (default: the log folder's name)")
    from .alignment import KINDS
    p.add_argument("--align", default="auto", choices=("auto",) + KINDS,
                   help="align each estimate's world to the truth's before scoring (as evaluate's --align; default "
                        "auto: what the log leaves unobservable)")
    p.set_defaults(func=cmd_report)

    from .estimators import ESTIMATORS
    p = sub.add_parser("study", help="Monte Carlo study: every estimator from N random initial errors",
                       description="Simulate one log, draw N initial errors (rotation vector components "
                                   "uniform in +-roll/pitch and +-yaw, velocity of fixed magnitude in a random "
                                   "direction, position uniform per axis), run every estimator from each, and "
                                   "write results.csv / results.md (mean and spread per metric), trials.csv, "
                                   "curves.npz and study.png (the layout of Gao & Gu's Fig. 2).")
    p.add_argument("--trials", type=_positive(int), default=100, help="number of trials (default 100)")
    from .sim.surface import SCENARIOS
    p.add_argument("--scenario", default="rocking-treadmill", choices=list(SCENARIOS), help="surface motion, as for simulate")
    p.add_argument("--duration", type=_positive(float), default=30.0, help="log length in s (default 30)")
    p.add_argument("--seed", type=_natural, default=0, help="seed of the log and of the draws (default 0)")
    p.add_argument("--log", default=None, metavar="LOG",
                   help="a recorded log with groundtruth.csv (e.g. motion capture) instead of a simulated one: "
                        "the initial errors are drawn around its ground truth's first state (--scenario and "
                        "--duration then do not apply)")
    p.add_argument("--out", default="study_out", help="output folder (default: study_out)")
    p.add_argument("--estimators", default=None, metavar="A,B,...",
                   help=f"comma-separated subset of {','.join(ESTIMATORS)} (default: all)")
    p.add_argument("--workers", type=_positive(int), default=None, help="local worker processes (default: all cores)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the trials on a Dask distributed cluster (e.g. tcp://host:8786; "
                        "pip install 'drs-smoother[cluster]')")
    p.add_argument("--yaw-deg", type=_nonnegative, default=45.0, help="initial yaw error range +-deg (default 45)")
    p.add_argument("--roll-pitch-deg", type=_nonnegative, default=10.0, help="roll/pitch range +-deg (default 10)")
    p.add_argument("--velocity", type=_nonnegative, default=0.5, help="initial velocity error in m/s (default 0.5)")
    p.add_argument("--position", type=_nonnegative, default=0.3, help="position error range +-m per axis (default 0.3)")
    p.add_argument("--lag", type=_positive(float), default=1.0, help="fixed-lag window in s (default 1.0)")
    p.add_argument("--settle", type=_nonnegative, default=5.0, help="settling time in s for the RMSE (default 5)")
    p.set_defaults(func=cmd_study)

    p = sub.add_parser("demo", help="the main job: simulate Gao & Gu's rocking treadmill and evaluate",
                       description="Simulate Gao & Gu's rocking-treadmill walk (3 deg sin(1.5 pi t)), run the estimators, print the "
                                   "comparison and write the results.")
    p.add_argument("--out", default="demo_out", help="output folder (default: demo_out)")
    p.add_argument("--duration", type=_demo_duration, default=30.0,
                   help="log length in s, more than the table's 5 s settling time (default 30)")
    p.set_defaults(func=cmd_demo)
    return parser


FLAG_OF = {                     # errors.SettingError's settings -> the flags that set them
    "FilterConfig.contacts": "--contacts", "FilterConfig.variant": "--variant", "variant": "--variant",
    "SimConfig.duration_s": "--duration", "SimConfig.scenario": "--scenario", "SimConfig.belt_speed_m_s": "--belt-speed",
    "StudyConfig.estimators": "--estimators", "StudyConfig.trials": "--trials", "replay.estimator": "--estimator",
    "replay.speed": "--speed", "smooth_fixed_lag.estimates": "--estimates", "settle_s": "--settle", "align": "--align",
    "init": "--init",
}


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    clear()
    try:
        code = args.func(args)
        sys.stdout.flush()          # a reader gone away (`| head`) is found here, not at exit
        return code
    except DrsError as exc:
        text = exc.named(FLAG_OF.get(exc.setting, exc.setting)) if isinstance(exc, SettingError) else str(exc)
        print(f"drs-smoother {args.command}: error: {text}", file=sys.stderr)
        return 1
    except BrokenPipeError:     # the reader of stdout went away (`| head`): nothing to say to it
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())   # (Python's own flush at exit too)
        return 1
    except OSError as exc:      # a full disk, a folder without write permission: that file is left as it was
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"drs-smoother {args.command}: error: {where}{exc.strerror or exc} (that file left as it was)",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("drs-smoother: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
