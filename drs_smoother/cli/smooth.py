"""`drs-smoother smooth`."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..errors import DrsError
from ..messages import note
from .estimation import (check_estimate_outputs, drop_old_sidecar, estimate_bias, estimation_case, filter_variant,
                         report_stats, recording_log, resolve_variant, warn_debounce, write_rerun, write_sidecar)


def cmd_smooth(args) -> int:
    from ..estimates import write_estimate_csv, write_tum
    from ..inekf import FilterConfig
    from ..progress import Progress
    from ..smoother.batch import smooth_batch, smoother_estimate
    from ..smoother.fixed_lag import smooth_fixed_lag
    from ..smoother.graph import SmootherConfig
    check_estimate_outputs(args)
    resolve_variant(args)
    rerun_log = recording_log(args)
    if args.mode == "batch" and args.estimates != "online":
        raise DrsError("--estimates: only with --mode fixed-lag (the batch smoother has one estimate per keyframe)")
    rate = args.keyframe_rate or SmootherConfig.keyframe_hz
    fcfg = FilterConfig(variant=filter_variant(args.variant), debounce_s=args.debounce,
                        estimate_bias=estimate_bias(args))
    log, source, frame, init, fcfg = estimation_case(args, fcfg)
    warn_debounce(log, args.debounce)
    progress = Progress(f"smooth ({args.mode})")
    if fcfg.estimate_bias is None:
        from ..bias_choice import choose_bias_model
        from ..inekf.config import default_initial_state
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
    drop_old_sidecar(args.output)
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
    report_stats(s["front_end"] if frame is None else replace(s["front_end"], fallback_steps=0), source)
    write_sidecar(args, f"smooth {args.mode}", est, source, frame)
    write_rerun(args, rerun_log, est, f"smooth-{args.mode}", frame)
    return 0
