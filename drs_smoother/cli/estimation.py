"""The flags of `filter`, `smooth`, `replay` and `tune` as the library's settings (pipeline.py)."""
from __future__ import annotations

from pathlib import Path

from ..errors import DrsError
from ..pipeline import EstimationCase, resolve_variant


def noise_of(args) -> dict:
    """--noise KEY=VALUE,... as a dict ({} without the flag)."""
    if not args.noise:
        return {}
    from ..importers.common import parse_noise
    return parse_noise(args.noise)


def bias_of(args) -> bool | None:
    """True with --bias, False with --no-bias, else None (the log's data decide)."""
    return True if args.bias else False if getattr(args, "no_bias", False) else None


def variant_of(args) -> str:
    """--variant, or the richest the log supports (said in a note); the sidecar records it."""
    args.variant = resolve_variant(args.log, args.variant)
    return args.variant


def case_of(args) -> EstimationCase:
    """`filter` and `smooth`'s flags as an EstimationCase; the sidecar records the flags."""
    options = {k: v for k, v in vars(args).items() if k not in ("func", "log", "output", "command")}
    smoother = getattr(args, "mode", None) if args.command == "smooth" else None
    extra = {}
    if smoother == "batch" and args.estimates != "online":          # (the case refuses it too, by its names)
        raise DrsError("--estimates: only with --mode fixed-lag (the batch smoother has one estimate per keyframe)")
    if smoother == "batch" and args.lag is not None:
        raise DrsError("--lag: only with --mode fixed-lag (the batch smoother uses the whole log)")
    from ..atomic import is_direct
    if args.tum and is_direct(args.output):
        raise DrsError(f"--tum: not with -o {args.output} (the TUM file goes beside the estimate file)")
    if getattr(args, "flat_feet", False) and args.contacts == "all":
        raise DrsError("--flat-feet: with --contacts support only (one support foot's orientation per phase)")
    if smoother is not None:
        extra = dict(keyframe_hz=args.keyframe_rate, lag_s=1.0 if args.lag is None else args.lag,
                     covariances=not args.no_cov, cov_every=args.cov_every, estimates=args.estimates)
    return EstimationCase(Path(args.log), Path(args.output), smoother,
                          args.variant, args.contacts, bias_of(args), args.debounce, noise_of(args), args.init,
                          tum=args.tum, rerun=args.rerun, options=options, contact_gate_nis=args.contact_gate,
                          contact_gate_reanchor=args.contact_gate_reanchor, touchdown_speed_m_s=args.touchdown_speed,
                          contact_probability=args.contact_probability,
                          contact_huber_k=getattr(args, "robust_contacts", None), flat_feet=getattr(args, "flat_feet", False), **extra)

