"""`drs-smoother report`."""
from __future__ import annotations

import sys
from pathlib import Path

from ..errors import DrsError
from ..messages import note, warning


def cmd_report(args) -> int:
    from ..atomic import check_outputs
    from ..log_checks import check_log
    from ..logs import read_log
    from ..report import DEFAULT_SETTLE_S, build_report, default_settle_s, load_runs, write_report
    from ..provenance import sidecar_path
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
