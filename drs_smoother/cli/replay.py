"""`drs-smoother replay`."""
from __future__ import annotations

from ..errors import DrsError
from ..messages import warning
from .estimation import (contact_policy, estimate_bias, estimation_log, recording_log, rerun_output, resolve_variant,
                         write_rerun)


def cmd_replay(args) -> int:
    resolve_variant(args)
    import json
    from ..inekf import FilterConfig
    from ..progress import Progress
    from ..replay import replay
    from ..smoother.graph import SmootherConfig
    log = estimation_log(args.log, args.variant, args.noise)
    fcfg = FilterConfig(variant=args.variant, contacts=contact_policy(args, log), debounce_s=args.debounce,
                        estimate_bias=estimate_bias(args))
    config = fcfg if args.estimator == "filter" else SmootherConfig(keyframe_hz=args.keyframe_rate, filter=fcfg)
    if args.rerun:
        from ..atomic import check_outputs
        check_outputs(rerun_output(args), inputs=[args.log])
    rerun_log = recording_log(args)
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
        write_rerun(args, rerun_log, rep.estimates, f"replay-{args.estimator}")
    return 0
