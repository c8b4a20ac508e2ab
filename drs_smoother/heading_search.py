"""A start from an unknown heading where a single filter cannot find it: a bank of heading hypotheses over
the first seconds, kept by the innovation likelihood.

Where the log observes the base's position in the world (camera base poses, or v~d from the twist of a
rotating surface without foot_velocity.csv), the command line's start has a wide position prior
(FilterConfig.unknown_position_std_m). From there a filter whose heading is far off mixes the heading
error with the position's through the right-invariant error and does not recover: measured on a
platform pitching 4 deg at 0.6 Hz about a point 4 m away, truth 88 deg and 4.3 m from the start,
velocity RMSE after 10 s 0.22 m/s against 0.025 m/s from the truth; started within 45 deg of the
truth's heading (the same wide prior) 0.025-0.029 m/s, 90 deg off 0.11 m/s. So N_HEADINGS filters
start SPACING apart (the nearest within 22.5 deg), run over the first SEARCH_S seconds, and the heading
whose innovation log-likelihood is highest starts the run over the whole log (with the same priors).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .inekf.config import FilterConfig, InitialState, attitude_initial_state, initial_attitude, position_is_observed
from .lie import so3_exp
from .streams import WalkingLog

N_HEADINGS = 8
SPACING_RAD = 2 * math.pi / N_HEADINGS
SEARCH_S = 3.0


@dataclass(frozen=True)
class HeadingSearch:
    """The heading kept (rad, world yaw of the start) and every hypothesis's log-likelihood."""

    yaw_rad: float
    headings_rad: np.ndarray
    logliks: np.ndarray
    search_s: float

    def note(self) -> str:
        order = np.sort(self.logliks)[::-1]
        lead = order[0] - order[1] if len(order) > 1 else float("inf")
        return (f"heading unknown and the position observed: {len(self.headings_rad)} heading hypotheses "
                f"{math.degrees(SPACING_RAD):g} deg apart over the first {self.search_s:g} s, kept "
                f"{math.degrees(self.yaw_rad):+.0f} deg (innovation log-likelihood {lead:.1f} above the next)")


def needs_heading_search(log: WalkingLog, config: FilterConfig) -> bool:
    """Whether the command line's start needs the search: the log observes the position (config.
    position_is_observed), so the start has the wide position prior."""
    return position_is_observed(log, config)


def search_heading(log: WalkingLog, config: FilterConfig, with_bias: bool) -> HeadingSearch:
    """Run N_HEADINGS single-trial filters over the first SEARCH_S s of the log (the command line's start
    turned to each heading) and keep the one with the highest innovation log-likelihood."""
    from .inekf.filter import run_filter
    t0 = float(log.imu.t[0])
    span = min(SEARCH_S, float(log.imu.t[-1]) - t0)
    head = log_until(log, t0 + span)
    # scored without the flat foot (FilterConfig.flat_feet): its rows tie the base to the sole, whatever the heading,
    # and their innovations' noise outweighs the hypotheses' differences (a camera walk: +45 deg kept with it)
    quiet = replace(config, cov_every=10 ** 9, std_every=10 ** 9, estimate_bias=with_bias, flat_feet=False)
    headings = np.arange(N_HEADINGS) * SPACING_RAD
    logliks = np.full(N_HEADINGS, -np.inf)
    for i, yaw in enumerate(headings):
        try:
            result = run_filter(head, quiet, turned_start(log, config, with_bias, float(yaw)))
        except Exception as exc:          # a hypothesis whose filter fails numerically is not kept
            from .errors import DrsError
            if not isinstance(exc, DrsError):
                raise
            continue
        logliks[i] = result.stats.innovation_log_likelihood()
    best = int(np.argmax(logliks))
    return HeadingSearch(float(headings[best]), headings, logliks, span)


def turned_start(log: WalkingLog, config: FilterConfig, with_bias: bool, yaw_rad: float) -> InitialState:
    """The command line's start (inekf.config.default_initial_state) with its heading turned to yaw_rad."""
    R0 = so3_exp(np.array([0.0, 0.0, yaw_rad])) @ initial_attitude(log, config.init_window_s)
    return attitude_initial_state(R0, config, with_bias, config.unknown_position_std_m)


def log_until(log: WalkingLog, t1: float) -> WalkingLog:
    """The log's streams up to t1 (s): every row at or before it (the ground truth kept whole)."""
    from .streams import STREAM_NAMES, stream_rows
    cut = {n: getattr(log, n) for n in STREAM_NAMES}
    return replace(log, **{n: None if x is None else stream_rows(x, 0, int(np.searchsorted(x.t, t1, side="right")))
                           for n, x in cut.items()})


def searched_start(log: WalkingLog, config: FilterConfig) -> tuple[InitialState | None, HeadingSearch | None]:
    """The command line's start for a log (no --init): None (the default start) where a single filter finds
    the heading, else the start turned to the searched heading (bias-free: bias_choice adds the biases)."""
    if not needs_heading_search(log, config):
        return None, None
    found = search_heading(log, config, with_bias=False)
    return turned_start(log, config, False, found.yaw_rad), found
