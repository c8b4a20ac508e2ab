"""What `filter`, `smooth`, `replay` and `tune` share: the log an estimator runs on, its outputs checked,
its sidecar and recording written."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..errors import DrsError
from ..messages import note, said, warning


def with_noise(log, text: str | None):
    """The log with --noise's entries over its metadata's noise."""
    if not text:
        return log
    from ..importers.common import parse_noise
    meta = replace(log.metadata, noise={**log.metadata.noise, **parse_noise(text)})
    return replace(log, metadata=meta)


def estimation_log(path, variant: str, noise: str | None = None, relative_hint: bool = True):
    """The log an estimator runs on, without its ground truth (and with --noise over its noise): refused
    in one line when no estimate of it could be right (log_checks), with a note on what the estimate
    will not cover."""
    from ..log_checks import check_log
    from ..logs import read_log
    log = with_noise(read_log(path, groundtruth=False), noise)
    for line in check_log(log, uses_surface=variant != "static-contact", relative_hint=relative_hint):
        note(line)
    return log


def check_estimate_outputs(args) -> None:
    """-o (and the TUM file beside it) must be new files or files of no input of the run: checked before the work."""
    from ..atomic import check_outputs, is_direct
    from ..provenance import sidecar_path
    outputs = {"-o": args.output}
    direct = is_direct(args.output)
    if not direct:
        outputs["the estimate's sidecar"] = sidecar_path(args.output)
    if args.tum:
        if direct:
            raise DrsError(f"--tum: not with -o {args.output} (the TUM file goes beside the estimate file)")
        outputs["--tum"] = Path(args.output).with_suffix(".tum")
    from ..initial import init_input
    extra = [p for p in [init_input(args.init)] if p is not None and p.is_file()]
    check_outputs({**outputs, **rerun_output(args)}, inputs=[args.log, *extra])
    if not direct:                          # the log as this run reads it (before it is read), for the sidecar
        from ..provenance import log_fingerprint
        args.log_sha256 = log_fingerprint(args.log)


def rerun_output(args) -> dict:
    """{'--rerun': OUT.rrd} to check before the work (rerun-sdk must be there), or {} without the flag."""
    if not args.rerun:
        return {}
    from ..rerun_export import require_rerun
    require_rerun()
    return {"--rerun": args.rerun}


def recording_log(args):
    """For --rerun, the log with its ground truth, read before the work (a fault in it stops the run before
    any output is written); None without the flag."""
    if not args.rerun:
        return None
    from ..logs import read_log
    return read_log(args.log)


def write_rerun(args, log, est, name: str, frame=None) -> None:
    """--rerun OUT.rrd: the estimate with the log's ground truth (in a relative estimate's frame) and surface."""
    if log is None:
        return
    from ..rerun_export import write_rrd
    truth = None
    if frame is not None:
        from ..relative import truth_stream_in_relative_frame
        truth = None
        if log.groundtruth is not None:
            try:
                truth = truth_stream_in_relative_frame(log, frame.as_dict())      # S' is placed with surface.csv
            except DrsError as exc:
                note(f"--rerun: the truth is not drawn ({exc})")
        log = replace(log, surface=None, groundtruth=None, groundtruth_feet=None)
    note(f"--rerun: {write_rrd(args.rerun, log, est, name, truth)} (open it with `rerun {args.rerun}`)")


def drop_old_sidecar(output) -> None:
    """A previous run's EST.json goes once the new EST.csv is in place: if the new sidecar cannot be
    written, none is left to describe an estimate it does not belong to (a failed CSV write leaves
    both old files)."""
    from ..atomic import is_direct
    from ..provenance import sidecar_path
    if is_direct(output):                   # a device or a pipe has no sidecar
        return
    side = sidecar_path(output)
    if side.is_file():
        side.unlink()


def write_sidecar(args, estimator: str, est, camera, frame=None) -> None:
    """EST.json beside EST.csv: the source log, the estimator, its options (the command's flags), the
    frame of a relative estimate (relative.RelativeFrame), the notes and warnings the run printed."""
    from ..atomic import is_direct
    from ..provenance import write_sidecar
    if is_direct(args.output):              # no EST.json beside a device or a pipe
        return
    from ..provenance import log_fingerprint
    read = getattr(args, "log_sha256", None)
    if read is not None and log_fingerprint(args.log) != read:
        warning(f"{args.log} changed during the run: the sidecar vouches for the log as it was read at the start")
    options = {k: v for k, v in vars(args).items() if k not in ("func", "log", "output", "command", "log_sha256")}
    options["camera"] = "base poses" if camera is not None and not camera.skipped else "none"
    if frame is not None:
        options["frame"] = frame.as_dict()
    write_sidecar(args.output, args.log, estimator, options, est.t, messages=said(), fingerprint=read)


def contact_policy(args, log) -> str:
    """--contacts, or its default for the log: all with more than two feet (said in a note), else support."""
    if args.contacts is None:
        args.contacts = "all" if len(log.foot_names) > 2 else "support"      # (the sidecar records it)
        if args.contacts == "all":
            note(f"{len(log.foot_names)} feet: --contacts all (one contact column per foot on the ground; "
                  "--contacts support for a single support foot, Gao & Gu's contact model)")
    return args.contacts


def resolve_variant(args) -> str:
    """--variant, or the richest the log supports (estimators.variant_for_log, said in a note)."""
    if args.variant is None and not Path(args.log).is_dir():
        args.variant = "proposed"                # (reading the log says what is wrong with it)
    if args.variant is None:
        from ..estimators import variant_for_log
        args.variant, why = variant_for_log(args.log)          # (the sidecar records it)
        note(f"--variant {args.variant} ({why})")
    return args.variant


def estimate_bias(args) -> bool | None:
    """True with --bias, False with --no-bias, else None: the log's data decide (bias_choice.py). With
    --variant relative only --bias estimates them (the foot IMUs' biases are not modelled, and the
    virtual IMU's would turn with the joints)."""
    if args.variant == "relative":
        return bool(args.bias)
    return True if args.bias else False if args.no_bias else None


def filter_variant(variant: str) -> str:
    """The FilterConfig variant of a command's --variant (relative: proposed, on the relative log)."""
    return "proposed" if variant == "relative" else variant


def estimation_case(args, config):
    """(log, camera source, relative frame, initial state, filter config) an estimator runs: the log
    with its camera resolved, or for --variant relative the log in relative form (relative.py)."""
    from ..sources import resolve_camera
    if args.variant != "relative":
        log, source = resolve_camera(estimation_log(args.log, args.variant, args.noise))
        config = replace(config, contacts=contact_policy(args, log))
        init = None
        if not args.init and args.command in ("filter", "smooth"):
            from ..heading_search import searched_start
            init, found = searched_start(log, config)
            if found is not None:
                note(found.note())
        if args.init:
            from ..initial import initial_state, log_from, start_time
            spec, t_start = start_time(args.init)
            if t_start is not None:
                log = log_from(log, t_start)
                note(f"--init {args.init}: the run starts at t = {log.imu.t[0]:.3f} s")
            with_bias = bool(config.estimate_bias) if config.estimate_bias is not None else False   # (bias_choice)
            init = initial_state(spec, args.log, log, config, with_bias)
        return log, source, None, init, config
    if args.init:
        raise DrsError("--init: not with --variant relative (it starts from the first support sole, its frame)")
    from ..log_checks import check_specific_force
    from ..logs import read_log
    from ..relative import relative_case
    log = with_noise(read_log(args.log, groundtruth=False), args.noise)
    check_specific_force(log)
    if log.surface is not None or log.foot_velocity is not None or log.aruco is not None:
        note("--variant relative uses no surface.csv, foot_velocity.csv or camera: they are ignored")
    rel, frame, cfg, init = relative_case(log, replace(config, contacts=contact_policy(args, log)))
    note(f"estimates relative to the surface, in the frame of the {frame.foot} sole at "
          f"t = {frame.t0:.3f} s (origin at its point, heading along it; z: the surface normal)")
    return rel, None, frame, init, cfg


def warn_debounce(log, debounce_s: float) -> None:
    """A debounce shorter than the contact period delays every confirmed change by one sample."""
    import numpy as np
    t = log.contacts.t
    period = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    if debounce_s > 0 and period > debounce_s:
        note(f"contacts.csv has one sample every {period:.3f} s, longer than --debounce {debounce_s:g} s: "
              "each contact change is confirmed one sample late; use --debounce 0 for event-rate contacts")


def report_stats(stats, camera) -> None:
    """Data faults the estimator handled (stats.FilterStats), one line on stderr (never hidden); the
    camera path's figures when it gave the v~d (sources.CameraSource)."""
    notes = stats.notes()
    if notes:
        note("; ".join(notes))
    if camera is not None:
        note(camera.note())
