"""`drs-smoother smooth`."""
from __future__ import annotations

from .estimation import case_of


def cmd_smooth(args) -> int:
    from ..pipeline import run_estimation
    run_estimation(case_of(args))
    return 0
