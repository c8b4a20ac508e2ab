"""The right-invariant EKF for walking on a dynamic rigid surface, run over a walking log.

One code path serves one trial and a batch of M trials with different initial
states (the Monte Carlo study): every array carries a leading trial axis and
the sequence of events (IMU samples, kinematics samples, support switches)
is the same for all trials.

The log's streams are fed, in time order, through the streaming filter
(online.py: one code path for the command line and online use). Events are
applied in time order, each at its own time stamp: between events the state is
propagated with the latest IMU sample held (zero-order hold), v~d and the
surface as known at the step's start (histories.py: causal). Estimates are
reported at every IMU time stamp.

Linearisation point of v~d: the mean integrates the measured v~d, but the
error matrix A uses the surface-twist prediction v_s + w_s x (d^ - p_s) + R_s u_belt.
Linearising about the noisy measurement makes yaw falsely observable: the
first-order term v~d x xi_R is then mostly noise, while the matching
second-order term (the noise rotated by the error) is dropped; on a static
level floor such a filter "learns" yaw from foot-velocity noise (tested). For
the same reason the orientation measurement's H is built from a smoothed
surface normal (its innovation uses the measured one).

Variants (the README's command table): `proposed` = DRS process model + position + orientation;
`position-only` = DRS process model + position; `static-contact` = Hartley
et al.'s filter (v~d = 0, position only).

Contact policies (`contacts`): `support` (the default, Gao & Gu's) keeps one
column for the support foot with the identity jump at a switch (support.py);
`all` keeps one column per foot on the ground, added at touchdown and
marginalised at lift-off (Hartley et al.'s augmentation, contacts.py), for
robots with more than two contact points or multi-contact phases. Both take
each column's v~d from its own foot.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from ..estimates import TrajectoryResult
from .config import (DEFAULT_NOISE, VARIANTS, FilterConfig, InitialState, contact_velocity_density,  # noqa: F401
                     default_initial_state, estimates_bias, prior_covariance, resolve_noise,
                     with_bias_prior)
from .events import CAMERA_POSE, CONTACTS, FOOT_VELOCITY, IMU, KINEMATICS, SURFACE, log_events  # noqa: F401
from .inputs import JointsKinematics, kinematics_from_log, require_contact_velocity_source
from .kinds.kinematics import KinematicsSample  # noqa: F401  (re-exported)
from .registers import FilterOutputs
from .online import OnlineFilter
from .stats import FilterStats

if TYPE_CHECKING:                       # the estimation core reads a log only through its attributes
    from ..streams import WalkingLog


@dataclass
class FilterResult(TrajectoryResult):
    """Estimates at the IMU time stamps, for M trials (`estimate(trial)`: one trial as an Estimate)."""

    TRIAL_AXIS = True

    t: np.ndarray            # (N,)
    R: np.ndarray            # (M, N, 3, 3) R_world_base
    v: np.ndarray            # (M, N, 3)
    p: np.ndarray            # (M, N, 3)
    d: np.ndarray            # (M, N, 3) support contact point (NaN while no foot supports)
    bias: np.ndarray | None  # (M, N, 6)
    std_world: np.ndarray    # (M, S, 12 (+6)) std of [dtheta, dv, dp, dd (, bg, ba)], world frame, at t_std
    t_std: np.ndarray        # (S,)
    t_cov: np.ndarray        # (C,)
    P_xi: np.ndarray         # (M, C, n, n) right-invariant covariance at t_cov
    support: np.ndarray      # (N,) support foot index (-1 none)
    stats: FilterStats
    # with states_at_kinematics: (R (M, J, 3, 3), v (M, J, 3), p (M, J, 3)) after each kinematics sample's update
    at_kinematics: tuple | None = None
    steps: list | None = None   # with states_at_kinematics: the contact policy's output per kinematics sample
    P0: np.ndarray | None = None   # (M, n, n) the initial covariance (reported layout)
    # with states_at_kinematics: (J, F) the measured contacts' probability (FilterConfig.contact_probability; 1 else)
    p_contact: np.ndarray | None = None
    # with states_at_kinematics and a precomputed inputs.Kinematics given: that (a smoother given this run as its
    # front end takes it instead of computing the log's kinematics again)
    kinematics: object = None
    kept: object = None      # with a keeper: it, after the run (what it copied of the run's states)


def run_filter(log: WalkingLog, config: FilterConfig = FilterConfig(), init: InitialState | None = None,
               progress: Callable[[str, float], None] | None = None, kinematics=None,
               states_at_kinematics: bool = False, keeper=None) -> FilterResult:
    """Run the InEKF over a log for one or more trials (init's leading axis): the log's measurements
    in time order through OnlineFilter's compiled event loop.

    kinematics: a precomputed inputs.Kinematics of this log (the smoother shares it);
    states_at_kinematics: also keep the state after each kinematics sample (the smoother's keyframes);
    keeper: what copies whole states while the run goes (fixed_lag.WindowStates: start(log, kin_t) -> (a ring
    length, kinematics rows), at_stop(j, outputs, filter), at_end(outputs, filter)): the run keeps trial 0's
    latest states in a ring of that length (registers.FilterOutputs) and stops after those rows for it.
    A log with aruco.csv must have had its v~d source chosen (sources.resolve_camera)."""
    require_contact_velocity_source(log)
    noise = resolve_noise(log, config)
    if kinematics is not None:
        kin = kinematics
    elif log.joints is not None:
        kin = JointsKinematics(log, noise["encoder"])       # computed slice by slice
    else:
        kin = kinematics_from_log(log, noise["encoder"])
    use_sole = config.variant == "proposed"
    if use_sole and not kin.has_orientation:
        from ..errors import DrsError
        raise DrsError("feet.csv: the proposed variant needs sole orientations (F_qw..F_qz columns); "
                       "use --variant position-only")
    with_bias = estimates_bias(log.metadata, config)
    if init is None:
        init = default_initial_state(log, config, with_bias)
    elif with_bias:
        init = with_bias_prior(init, config)
    M, N, J = init.R.shape[0], len(log.imu.t), len(kin.t)
    ring, stops = keeper.start(log, kin.t) if keeper is not None else (0, None)
    outputs = FilterOutputs(N, J, M, with_bias, config.cov_every, states_at_kinematics, len(log.foot_names),
                            config.cov_every if config.std_every is None else config.std_every, ring)
    f = OnlineFilter(log.metadata.setup(), config, init, outputs=outputs)
    f.run_log(log, kin, progress=(lambda x: progress("filter", x)) if progress else None, stops=stops,
              on_stop=(lambda j: keeper.at_stop(j, outputs, f)) if keeper is not None else None)
    if keeper is not None:
        keeper.at_end(outputs, f)
    return filter_result(log, outputs, f, init, kinematics if states_at_kinematics else None, keeper)


def filter_result(log: WalkingLog, out: FilterOutputs, f: OnlineFilter, init: InitialState,
                  kinematics=None, kept=None) -> FilterResult:
    """The FilterResult of a log that went through f, which kept `out` (kinematics: the precomputed
    inputs.Kinematics it ran on, kept in the result; kept: the run's keeper)."""
    steps = f.contacts.recorded_steps(out) if out.at_kinematics else None
    return FilterResult(log.imu.t, out.R, out.v, out.p, out.d, out.b, out.std, log.imu.t[out.std_idx],
                        log.imu.t[out.cov_idx], out.P,
                        out.support, f.stats, (out.kin_R, out.kin_v, out.kin_p) if out.at_kinematics else None, steps,
                        init.P0, out.st_p_contact if out.at_kinematics else None, kinematics, kept)


def feed_log(f: OnlineFilter, log: WalkingLog, kin) -> None:
    """Stream a log's measurements into an OnlineFilter in time order (kin: the log's Kinematics)."""
    times, kinds, rows = log_events(log, kin.t, kinds=f.kinds)
    for t, kind, r in zip(times.tolist(), kinds.tolist(), rows.tolist()):
        send(f, log, t, kind, r, kin)


def send(f: OnlineFilter, log: WalkingLog, t: float, kind: int, r: int, kin=None) -> None:
    """Hand row r of one of the log's streams to the online filter (its kind's module: kinds/). Kinematics:
    row r of the precomputed `kin`, or (kin None) the joints / feet reading, the kinematics computed online."""
    f.kinds.modules[kind].send(f, log, t, r, kin)
