"""`drs-smoother filter`."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..messages import note
from .estimation import (check_estimate_outputs, drop_old_sidecar, estimate_bias, estimation_case, filter_variant,
                         report_stats, recording_log, resolve_variant, warn_debounce, write_rerun, write_sidecar)


def cmd_filter(args) -> int:
    from ..estimates import write_estimate_csv, write_tum
    from ..inekf import FilterConfig, run_filter
    from ..inekf.filter import filter_estimate
    from ..progress import Progress
    check_estimate_outputs(args)
    resolve_variant(args)
    rerun_log = recording_log(args)
    config = FilterConfig(variant=filter_variant(args.variant), debounce_s=args.debounce,
                          estimate_bias=estimate_bias(args))
    log, source, frame, init, config = estimation_case(args, config)
    warn_debounce(log, args.debounce)
    progress = Progress(f"filter ({args.variant}, contacts: {config.contacts})")
    run_config = replace(config, cov_every=10 ** 9, std_every=1)                 # std columns
    if config.estimate_bias is None:
        from ..bias_choice import choose_bias_model
        choice = choose_bias_model(log, run_config, init, progress=progress)
        result = choice.result
        note(choice.note())
    else:
        result = run_filter(log, run_config, init, progress=progress)
    est = filter_estimate(result)
    out = write_estimate_csv(est, args.output)
    drop_old_sidecar(args.output)
    msg = f": {len(est.t)} estimates -> {out}"
    if args.tum:
        msg += f", TUM -> {write_tum(est, Path(args.output).with_suffix('.tum'))}"
    progress.done(msg)
    report_stats(result.stats if frame is None else replace(result.stats, fallback_steps=0), source)
    write_sidecar(args, "filter", est, source, frame)
    write_rerun(args, rerun_log, est, "filter", frame)
    return 0
