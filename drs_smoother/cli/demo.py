"""`drs-smoother demo`."""
from __future__ import annotations

from pathlib import Path


def cmd_demo(args) -> int:
    from ..demo import run_demo
    run_demo(Path(args.out), duration_s=args.duration, compile_first=True)
    return 0
