"""`drs-smoother tune`."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..messages import note
from .estimation import bias_of, noise_of, variant_of


def cmd_tune(args) -> int:
    variant_of(args)
    import json
    from ..inekf import FilterConfig
    from ..pipeline import contact_policy, estimate_bias, estimation_log, say_if_compiling, with_noise
    from ..progress import Progress
    from ..sources import resolve_camera
    from ..tuning import format_result, tune
    log, _ = resolve_camera(estimation_log(args.log, args.variant, relative_hint=False))
    own = dict(log.metadata.noise)              # the block is the log's own noise with the tuned values
    log = with_noise(log, noise_of(args))
    say_if_compiling()
    config = FilterConfig(variant=args.variant, contacts=contact_policy(args.contacts, log), debounce_s=args.debounce,
                          estimate_bias=estimate_bias(args.variant, bias_of(args)))
    progress = Progress("tune")
    if config.estimate_bias is None:          # the values are for the model the filter's default keeps
        from ..bias_choice import choose_bias_model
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
    from ..atomic import atomic_open
    meta = json.loads(path.read_text())
    meta["noise"] = noise
    with atomic_open(path, "w") as fh:
        json.dump(meta, fh, indent=2)
        fh.write("\n")
    return path
