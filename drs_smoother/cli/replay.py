"""`drs-smoother replay`."""
from __future__ import annotations

from ..errors import DrsError
from ..messages import warning
from .estimation import bias_of, noise_of, variant_of


def cmd_replay(args) -> int:
    variant_of(args)
    import json
    from ..inekf import FilterConfig
    from ..pipeline import contact_policy, estimate_bias, estimation_log, say_if_compiling, write_rerun
    from ..progress import Progress
    from ..replay import replay
    from ..smoother.graph import SmootherConfig
    log = estimation_log(args.log, args.variant, noise_of(args))
    say_if_compiling()              # (a compile during the stream would be timed as its latency)
    fcfg = FilterConfig(variant=args.variant, contacts=contact_policy(args.contacts, log), debounce_s=args.debounce,
                        estimate_bias=estimate_bias(args.variant, bias_of(args)))
    config = fcfg if args.estimator == "filter" else SmootherConfig(keyframe_hz=args.keyframe_rate, filter=fcfg)
    rerun_log = None
    if args.rerun:
        from ..atomic import check_outputs
        from ..logs import read_log
        from ..rerun_export import require_rerun
        require_rerun()
        check_outputs({"rerun": args.rerun}, inputs=[args.log])
        rerun_log = read_log(args.log)          # with its ground truth, read before the work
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
        write_rerun(args.rerun, rerun_log, rep.estimates, f"replay-{args.estimator}")
    return 0
