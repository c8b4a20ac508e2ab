"""`drs-smoother demo`."""
from __future__ import annotations

from pathlib import Path



def cmd_demo(args) -> int:
    from ..demo import run_demo
    from ..pipeline import say_if_compiling
    say_if_compiling()
    run_demo(Path(args.out), duration_s=args.duration)
    return 0
