"""`drs-smoother study`."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..errors import DrsError, SettingError
from ..messages import note


def cmd_study(args) -> int:
    from ..progress import Progress
    from ..sim import SimConfig, simulate
    from ..study import InitialErrorSpec, StudyConfig, markdown_table, run_study, write_study
    from ..estimators import ESTIMATORS
    estimators = tuple(e.strip() for e in args.estimators.split(",")) if args.estimators is not None else ESTIMATORS
    config = StudyConfig(scenario=args.scenario, duration_s=args.duration, trials=args.trials, seed=args.seed,
                         errors=InitialErrorSpec(args.roll_pitch_deg, args.yaw_deg, args.velocity, args.position),
                         estimators=estimators, lag_s=args.lag, settle_s=args.settle,
                         peer_trials=args.peer_trials)
    if args.scheduler is not None:         # the flags checked before any work
        from ..study import check_scheduler_address
        check_scheduler_address(args.scheduler)
    from ..pipeline import say_if_compiling
    say_if_compiling(build=False)     # (a worker compiles it while the others run GTSAM's peers: study.py)
    progress = Progress("study")
    if args.log is None:
        _check_settle(args.settle, args.duration)
        log, _ = simulate(SimConfig(scenario=args.scenario, duration_s=args.duration, seed=args.seed),
                          progress=progress)
    else:                       # a recording with ground truth: the initial errors drawn around its first state
        from ..log_checks import check_log
        from ..logs import read_log
        from ..sources import resolve_camera
        log = read_log(args.log)
        if log.groundtruth is None:
            raise DrsError(f"--log: {args.log} has no groundtruth.csv: the study draws its initial errors around it")
        for line in check_log(log):
            note(line)
        log, _ = resolve_camera(log)
        from ..evaluation import reference_velocity
        gt, smoothed = reference_velocity(log.groundtruth)
        if smoothed:
            note(smoothed)
            log = replace(log, groundtruth=gt)
        config = replace(config, scenario=f"log {Path(args.log).name}",
                         duration_s=float(log.imu.t[-1] - log.imu.t[0]))
        _check_settle(args.settle, config.duration_s)
    from ..alignment import default_alignment
    kind, why = default_alignment(log, False)
    note(f"errors after aligning each estimate's world: {kind} ({why}; the trials start around the truth with "
         "random errors)")
    config = replace(config, align=kind)
    study = run_study(log, config, workers=args.workers, scheduler=args.scheduler, progress=progress)
    paths = write_study(study, Path(args.out), log)
    peers = config.reduced()
    progress.done(f": {args.trials} trials x {len(estimators)} estimators"
                  + (f" ({', '.join(peers)}: the first {config.peer_trials})" if peers else "")
                  + f" in {study.wall_s:.0f} s on {study.workers}")
    print(markdown_table(study))
    print("\n" + "\n".join(f"{k}: {v}" for k, v in paths.items()))
    notes = sorted({r.note for r in study.results if r.note})
    for line in notes[:5]:
        note(line)
    return 0


def _check_settle(settle_s: float, duration_s: float) -> None:
    """The errors are scored after settle_s: it must be shorter than the estimate."""
    if settle_s >= duration_s:
        raise SettingError("settle_s", f"{settle_s:g} s is longer than the estimate ({duration_s:.2f} s)")
