"""The right-invariant EKF for walking on a dynamic rigid surface, run over a walking log.

One code path serves one trial and a batch of M trials with different initial
states (the Monte Carlo study): every array carries a leading trial axis and
the sequence of events (IMU samples, kinematics samples, support switches)
is the same for all trials.

Events are applied in time order, each at its own time stamp: between events
the state is propagated with the latest IMU sample held (zero-order hold) and
the contact-point velocity v~d interpolated at the step's start. Estimates are
reported at every IMU time stamp.

Linearisation point of v~d: the mean integrates the measured v~d, but the
error matrix A uses the surface-twist prediction v_s + w_s x (d^ - p_s) + R_s u_belt.
Linearising about the noisy measurement makes yaw falsely observable: the
first-order term v~d x xi_R is then mostly noise, while the matching
second-order term (the noise rotated by the error) is dropped; on a static
level floor such a filter "learns" yaw from foot-velocity noise (tested). For
the same reason the orientation measurement's H is built from a smoothed
surface normal (its innovation uses the measured one).

Variants (cli.md): `proposed` = DRS process model + position + orientation;
`position-only` = DRS process model + position; `static-contact` = Hartley
et al.'s filter (v~d = 0, position only).

Contact policies (`contacts`): `support` (the default, the seed's) keeps one
column for the support foot with the identity jump at a switch (support.py);
`all` keeps one column per foot on the ground, added at touchdown and
marginalised at lift-off (Hartley et al.'s augmentation, contacts.py), for
robots with more than two contact points or multi-contact phases. Both take
each column's v~d from its own foot.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..errors import DrsError
from ..lie import hat
from ..logs import WalkingLog
from ..vision.contact_velocity import with_camera_foot_velocity
from .inputs import (belt_velocity_surface, foot_velocity_at, initial_attitude, kinematics_from_log,
                     smoothed_surface_normal, surface_at)
from .measurements import orientation_model, plane_basis, position_model, update
from .process import IsotropicNoise, imu_increments, propagate, propagate_increments
from .state import SL_P, FilterState, add_contact, remove_contact, sl_d, world_error_jacobian
from .contacts import POLICIES, contact_schedule
from .support import REINIT, SWITCH, support_schedule

VARIANTS = ("proposed", "position-only", "static-contact")
DEFAULT_NOISE = {"gyro": 0.002, "accel": 0.04, "encoder": 0.0087, "foot_velocity": 0.02,
                 "surface_orientation": 0.0005, "gyro_bias": 1e-4, "accel_bias": 1e-3}


@dataclass(frozen=True)
class FilterConfig:
    """Filter settings; noise values left None come from the log's metadata, then DEFAULT_NOISE."""

    variant: str = "proposed"
    contacts: str = "support"                  # contact policy: "support" (the seed's) or "all" (contacts.py)
    noise: dict = field(default_factory=dict)  # overrides of metadata.json 'noise' keys
    contact_std_m: float = 0.001               # S_c: sole compliance / contact-point uncertainty (m)
    contact_velocity_floor: float = 0.003      # m/s/sqrt(Hz) added to the d process noise (slip)
    sole_tilt_std_rad: float = 0.001           # added to the orientation measurement (sole/floor flatness)
    debounce_s: float = 0.02
    foot_velocity_max_gap_s: float = 0.2
    init_window_s: float = 1.0
    linearize_vd: str = "surface"              # v~d in A: "surface" twist at d^ (default) or "measured"
    surface_smoothing_s: float = 0.2           # window of the surface normal that H is linearised about
    estimate_bias: bool | None = None          # None: on when metadata has gyro_bias/accel_bias
    cov_every: int = 1                         # keep the full covariance every n-th IMU sample
    init_std: dict = field(default_factory=lambda: {"roll_pitch": 0.2, "yaw": 0.6, "v": 0.5, "p": 0.01,
                                                    "bg": 0.01, "ba": 0.1})

    def __post_init__(self):
        if self.linearize_vd not in ("surface", "measured"):
            raise DrsError(f"linearize_vd: 'surface' or 'measured', got '{self.linearize_vd}'")
        if self.contacts not in POLICIES:
            raise DrsError(f"--contacts: unknown policy '{self.contacts}' (choose from {', '.join(POLICIES)})")
        if self.variant not in VARIANTS:
            raise DrsError(f"--variant: unknown variant '{self.variant}' (choose from {', '.join(VARIANTS)})")


@dataclass
class InitialState:
    """Initial estimate for M trials (world frame) and the prior covariance of [xi_R, xi_v, xi_p] (+ biases)."""

    R: np.ndarray            # (M, 3, 3)
    v: np.ndarray            # (M, 3)
    p: np.ndarray            # (M, 3)
    P0: np.ndarray           # (M, 9, 9) or (M, 15, 15) with biases
    bias: np.ndarray | None = None  # (M, 6)


@dataclass
class FilterResult:
    """Estimates at the IMU time stamps, for M trials."""

    t: np.ndarray            # (N,)
    R: np.ndarray            # (M, N, 3, 3) R_world_base
    v: np.ndarray            # (M, N, 3)
    p: np.ndarray            # (M, N, 3)
    d: np.ndarray            # (M, N, 3) support contact point (NaN while no foot supports)
    bias: np.ndarray | None  # (M, N, 6)
    std_world: np.ndarray    # (M, C, 12 (+6)) std of [dtheta, dv, dp, dd (, bg, ba)], world frame, at t_cov
    t_cov: np.ndarray        # (C,)
    P_xi: np.ndarray         # (M, C, n, n) right-invariant covariance at t_cov
    support: np.ndarray      # (N,) support foot index (-1 none)
    stats: dict
    # with states_at_kinematics: (R (M, J, 3, 3), v (M, J, 3), p (M, J, 3)) after each kinematics sample's update
    at_kinematics: tuple | None = None


def resolve_noise(log: WalkingLog, config: FilterConfig) -> dict:
    noise = dict(DEFAULT_NOISE)
    noise.update(log.metadata.noise)
    noise.update(config.noise)
    return noise


def contact_velocity_density(log: WalkingLog, config: FilterConfig, noise: dict) -> float:
    """Process-noise density (m/s/sqrt(Hz)) of the contact point: the measured v~d's noise held over
    a camera period (s^2 / rate) plus the slip floor."""
    fv = log.foot_velocity
    rate = 1.0 / np.median(np.diff(fv.t)) if fv is not None and len(fv.t) > 1 else 30.0
    measured = noise["foot_velocity"] ** 2 / rate if config.variant != "static-contact" else 0.0
    return float(np.sqrt(config.contact_velocity_floor ** 2 + measured))


def default_initial_state(log: WalkingLog, config: FilterConfig, with_bias: bool) -> InitialState:
    """cli.md's initialisation: roll/pitch from the accelerometer, yaw 0, v = 0, p = 0."""
    R0 = initial_attitude(log, config.init_window_s)
    return InitialState(R0[None], np.zeros((1, 3)), np.zeros((1, 3)),
                        prior_covariance(config, R0, with_bias)[None],
                        np.zeros((1, 6)) if with_bias else None)


def prior_covariance(config: FilterConfig, R0: np.ndarray, with_bias: bool,
                     v0: np.ndarray | None = None, p0: np.ndarray | None = None) -> np.ndarray:
    """P0 of [xi_R, xi_v, xi_p (, bg, ba)] for independent world-frame initial errors.

    config.init_std gives the std of the world-frame errors (rotation about the world axes,
    velocity, position); the right-invariant error is xi_v = dv + v^ x dtheta,
    xi_p = dp + p^ x dtheta, so P0 carries the matching correlations (an error in R alone
    does not move p)."""
    s = config.init_std
    n = 15 if with_bias else 9
    P = np.zeros((n, n))
    P[0:3, 0:3] = np.diag([s["roll_pitch"] ** 2, s["roll_pitch"] ** 2, s["yaw"] ** 2])
    P[3:6, 3:6] = np.eye(3) * s["v"] ** 2
    P[6:9, 6:9] = np.eye(3) * s["p"] ** 2
    if with_bias:
        P[9:12, 9:12] = np.eye(3) * s["bg"] ** 2
        P[12:15, 12:15] = np.eye(3) * s["ba"] ** 2
    T_inv = np.eye(n)
    T_inv[3:6, 0:3] = hat(np.zeros(3) if v0 is None else np.asarray(v0, float))
    T_inv[6:9, 0:3] = hat(np.zeros(3) if p0 is None else np.asarray(p0, float))
    return T_inv @ P @ T_inv.T


def _expand_prior(P0: np.ndarray, with_bias: bool) -> np.ndarray:
    """(M, 9(+6)) prior -> (M, 12(+6)) with an empty d block (filled at the first support)."""
    M = P0.shape[0]
    n = 12 + (6 if with_bias else 0)
    P = np.zeros((M, n, n))
    P[:, :9, :9] = P0[:, :9, :9]
    if with_bias:
        P[:, 12:, 12:] = P0[:, 9:, 9:]
        P[:, 12:, :9] = P0[:, 9:, :9]
        P[:, :9, 12:] = P0[:, :9, 9:]
    return P


def run_filter(log: WalkingLog, config: FilterConfig = FilterConfig(), init: InitialState | None = None,
               progress: Callable[[str, float], None] | None = None, kinematics=None,
               states_at_kinematics: bool = False) -> FilterResult:
    """Run the InEKF over a log for one or more trials (init's leading axis).

    kinematics: a precomputed inputs.Kinematics of this log (the smoother shares it);
    states_at_kinematics: also keep the state after each kinematics sample (the smoother's keyframes).
    Without foot_velocity.csv, v~d comes from aruco.csv when the log has it (vision/)."""
    log, camera_stats = with_camera_foot_velocity(log)
    noise = resolve_noise(log, config)
    with_bias = config.estimate_bias if config.estimate_bias is not None else (
        "gyro_bias" in log.metadata.noise or "accel_bias" in log.metadata.noise)
    if init is None:
        init = default_initial_state(log, config, with_bias)
    if (init.P0.shape[-1] == 15) != with_bias:
        raise DrsError("initial covariance size does not match the bias setting (9 without, 15 with biases)")
    g = log.metadata.gravity
    variant = config.variant
    use_orientation = variant == "proposed"
    use_vd = variant != "static-contact"

    kin = kinematics if kinematics is not None else kinematics_from_log(log, noise["encoder"])
    if use_orientation and kin.n_base_sole is None:
        raise DrsError("feet.csv: the proposed variant needs sole orientations (F_qw..F_qz columns); "
                       "use --variant position-only")
    multi = config.contacts == "all"
    if multi:
        csched = contact_schedule(kin.t, log.contacts.t, log.contacts.in_contact, config.debounce_s, kin.finite)
    else:
        sched = support_schedule(kin.t, log.contacts.t, log.contacts.in_contact, config.debounce_s,
                                 finite=kin.finite)
    t_imu, gyro, accel = log.imu.t, log.imu.gyro_base, log.imu.accel_base
    N, J = len(t_imu), len(kin.t)

    # Events: IMU samples (kind 0) and kinematics samples (kind 1), in time order (IMU first on ties).
    times = np.concatenate([t_imu, kin.t])
    kinds = np.concatenate([np.zeros(N, int), np.ones(J, int)])
    index = np.concatenate([np.arange(N), np.arange(J)])
    order = np.lexsort((kinds, times))
    times, kinds, index = times[order], kinds[order], index[order]

    # Inputs at every event time (step starts), shared by all trials.
    surf_ev = surface_at(log, times)
    n_surface_kin = surface_at(log, kin.t).normal
    n_surface_lin = smoothed_surface_normal(log, kin.t, config.surface_smoothing_s, noise["surface_orientation"])
    B_kin = plane_basis(n_surface_lin)
    fv = foot_velocity_at(log, times, config.foot_velocity_max_gap_s) if use_vd else None
    u_belt = belt_velocity_surface(log)
    # SurfaceAt.point_velocity split for the hot loop: v~d_lin = surf_c + d @ surf_W_T
    surf_W_T = np.swapaxes(hat(surf_ev.w), -1, -2)              # r @ W^T = w x r
    surf_c = surf_ev.v - np.einsum("eij,ej->ei", hat(surf_ev.w), surf_ev.p) + surf_ev.R @ u_belt
    # support foot in force at each event: the schedule at the latest kinematics sample so far
    last_kin = np.maximum.accumulate(np.where(kinds == 1, np.arange(len(times)), -1))
    if not multi:
        support_at_event = np.where(last_kin >= 0, sched.support[index[np.maximum(last_kin, 0)]], -1)

    M = init.R.shape[0]
    S_contact = config.contact_std_m ** 2 * np.eye(3)
    vd_density = contact_velocity_density(log, config, noise)
    pnoise = IsotropicNoise(noise["gyro"], noise["accel"], vd_density,
                            noise["gyro_bias"] if with_bias else None, noise["accel_bias"] if with_bias else None)
    # Each step runs from event e-1 to event e with the latest IMU sample held; without biases the
    # IMU increments do not depend on the state and are computed for all steps at once.
    last_imu = np.maximum.accumulate(np.where(kinds == 0, index, -1))
    step_dt = np.diff(np.maximum(times, t_imu[0]), prepend=t_imu[0])
    step_held = np.concatenate([[0], np.maximum(last_imu[:-1], 0)])
    if not with_bias:
        G0s, U1s, U2s = imu_increments(gyro[step_held], accel[step_held], step_dt)

    if multi:   # no contact column until the first touchdown
        state = FilterState(init.R.copy(), init.v.copy(), init.p.copy(), np.zeros((M, 0, 3)),
                            None if init.bias is None else init.bias.copy(), init.P0.copy())
    else:
        state = FilterState(init.R.copy(), init.v.copy(), init.p.copy(), init.p.copy()[:, None, :],
                            None if init.bias is None else init.bias.copy(), _expand_prior(init.P0, with_bias))
    columns: list[int] = []      # foot of each contact column (multi-contact policy)
    has_support = False
    n_std = 12 + (6 if with_bias else 0)      # reported: [R, v, p, d (column 0), biases]
    out_R = np.empty((M, N, 3, 3))
    out_v, out_p, out_d = np.empty((M, N, 3)), np.empty((M, N, 3)), np.empty((M, N, 3))
    out_b = np.empty((M, N, 6)) if with_bias else None
    cov_idx = np.arange(0, N, max(1, config.cov_every))
    out_P = np.empty((M, len(cov_idx), n_std, n_std))
    cov_slot = np.full(N, -1)
    cov_slot[cov_idx] = np.arange(len(cov_idx))
    out_support = np.full(N, -1)
    kin_R, kin_v, kin_p = ((np.full((M, J, 3, 3), np.nan), np.full((M, J, 3), np.nan), np.full((M, J, 3), np.nan))
                           if states_at_kinematics else (None, None, None))
    stats = {"imu_gaps": 0, "kinematics_before_imu": 0, "fallback_steps": 0, "updates_position": 0,
             "updates_orientation": 0, "max_imu_gap_s": 0.0, **camera_stats}
    if multi:
        stats.update(contact_policy="all", touchdowns=csched.n_touchdowns, liftoffs=csched.n_liftoffs,
                     max_contacts=int(csched.has_column.sum(axis=1).max(initial=0)),
                     contact_flickers_ignored=csched.n_flickers)
    else:
        stats.update(support_switches=sched.n_switches, support_reinit=sched.n_reinit,
                     contact_flickers_ignored=sched.n_flickers)
    if kin.finite is not None:
        stats["kinematics_missing"] = int((~kin.finite).sum())
    nominal_dt = np.median(np.diff(t_imu)) if N > 1 else 0.0

    t_cur = t_imu[0]
    nis_sum, nis_dof = 0.0, 0          # normalised innovations squared (mean over trials), their dimension
    zero_vd = np.zeros((M, 1, 3))
    step_report = max(1, len(times) // 40)
    for e in range(len(times)):
        te, kind, i = times[e], kinds[e], index[e]
        if te < t_imu[0]:
            stats["kinematics_before_imu"] += 1
            continue
        dt = te - t_cur
        if dt > 0:
            # v~d of the contact points at the step start (event e-1 is at t_cur): measured for the
            # mean; the surface twist at d^ for the linearisation (see the module docstring)
            if multi:
                vd, vd_lin, fallbacks = _column_velocities(state, columns, fv, e - 1, surf_c, surf_W_T, use_vd,
                                                           config.linearize_vd)
                stats["fallback_steps"] += fallbacks
            else:
                vd = vd_lin = zero_vd
                sup = support_at_event[e - 1] if e > 0 else -1
                if use_vd and has_support and sup >= 0:
                    vd, vd_lin, fallbacks = _column_velocities(state, [sup], fv, e - 1, surf_c, surf_W_T, True,
                                                               config.linearize_vd)
                    stats["fallback_steps"] += fallbacks
            if with_bias:
                propagate(state, gyro[step_held[e]], accel[step_held[e]], vd, dt, g,
                          pnoise.qc(state.n_contacts), vd_lin)
            else:
                propagate_increments(state, G0s[e], U1s[e], U2s[e], vd, dt, g, pnoise, vd_lin)
            t_cur = te
        if kind == 0:
            if i > 0 and t_imu[i] - t_imu[i - 1] > 5 * nominal_dt:
                stats["imu_gaps"] += 1
                stats["max_imu_gap_s"] = max(stats["max_imu_gap_s"], float(t_imu[i] - t_imu[i - 1]))
            out_R[:, i], out_v[:, i], out_p[:, i] = state.R, state.v, state.p
            reported = bool(columns) if multi else has_support
            out_d[:, i] = state.d[:, 0] if reported else np.nan
            if with_bias:
                out_b[:, i] = state.bias
            if cov_slot[i] >= 0:
                out_P[:, cov_slot[i]] = _reported_covariance(state, n_std) if multi else state.P
            out_support[i] = (columns[0] if columns else -1) if multi else support_at_event[e]
        else:
            if multi:
                for f in csched.removed(i):
                    remove_contact(state, columns.index(f))
                    columns.remove(f)
                for f in csched.added(i):
                    add_contact(state, kin.p_base_sole[i, f], kin.cov_pos[i, f] + S_contact)
                    columns.append(int(f))
                measured = [(k, f) for k, f in enumerate(columns) if csched.measure[i, f]]
            else:
                has_support = _support_event(state, sched, i, kin, noise, S_contact, has_support)
                measured = [(0, sched.support[i])] if sched.measure[i] and has_support else []
            if measured:
                models = []
                for k, f in measured:
                    models.append(position_model(state, k, kin.p_base_sole[i, f], kin.cov_pos[i, f] + S_contact))
                    stats["updates_position"] += 1
                    if use_orientation:
                        z2, H2, N2 = orientation_model(state, kin.n_base_sole[i, f], kin.cov_rot[i, f],
                                                       n_surface_kin[i], noise["surface_orientation"], B_kin[i],
                                                       n_surface_lin[i])
                        models.append((z2, H2, N2 + config.sole_tilt_std_rad ** 2 * np.eye(2)))
                        stats["updates_orientation"] += 1
                upd = update(state, *_stack(models, M))
                nis_sum += float(upd.nis.mean())
                nis_dof += upd.z.shape[1]
            if states_at_kinematics:
                kin_R[:, i], kin_v[:, i], kin_p[:, i] = state.R, state.v, state.p
        if progress and e % step_report == 0:
            progress("filter", e / len(times))
    # NIS per innovation dimension: about 1 when the noise model fits the data
    stats["nis_per_dof"] = nis_sum / nis_dof if nis_dof else float("nan")
    # world-frame standard deviations where the covariance was kept
    d_now = np.nan_to_num(out_d[:, cov_idx])[:, :, None, :]
    T = world_error_jacobian(out_v[:, cov_idx], out_p[:, cov_idx], d_now, n_std)
    out_std = np.sqrt(np.maximum(np.einsum("mcij,mcjk,mcik->mci", T, out_P, T), 0.0))
    out_std[:, :, 9:12] = np.where(np.isnan(out_d[:, cov_idx]), np.nan, out_std[:, :, 9:12])
    return FilterResult(t_imu, out_R, out_v, out_p, out_d, out_b, out_std, t_imu[cov_idx], out_P,
                        out_support, stats, (kin_R, kin_v, kin_p) if states_at_kinematics else None)


def _column_velocities(state: FilterState, feet: list[int], fv, e: int, surf_c: np.ndarray, surf_W_T: np.ndarray,
                       use_vd: bool, linearize: str):
    """(v~d for the mean, v~d for A, number of fallbacks), each (M, K, 3), for the columns' feet at event e.

    The mean takes the measured foot velocity where valid, else the surface twist at d^;
    A takes the surface twist at d^ (or the measured value with linearize == "measured")."""
    M, K = state.n_trials, len(feet)
    if not use_vd or K == 0:
        zero = np.zeros((M, K, 3))
        return zero, zero, 0
    lin = surf_c[e] + state.d @ surf_W_T[e]          # v_s + w_s x (d^ - p_s) + R_s u_belt
    vd = lin.copy()
    fallbacks = 0
    for k, f in enumerate(feet):
        if fv is not None and fv.valid[e, f]:
            vd[:, k] = fv.v_world[e, f]
        else:
            fallbacks += 1
    return vd, (vd if linearize == "measured" else lin), fallbacks


def _stack(models: list, M: int):
    """One (z, H, N) from several measurement models (block-diagonal N)."""
    if len(models) == 1:
        return models[0]
    z = np.concatenate([m[0] for m in models], axis=1)
    H = np.concatenate([np.broadcast_to(m[1], (M,) + m[1].shape[-2:]) for m in models], axis=1)
    sizes = [m[0].shape[1] for m in models]
    Nb = np.zeros((M, sum(sizes), sum(sizes)))
    o = 0
    for m, s in zip(models, sizes):
        Nb[:, o:o + s, o:o + s] = m[2]
        o += s
    return z, H, Nb


def _reported_covariance(state: FilterState, n_std: int) -> np.ndarray:
    """(M, n_std, n_std) covariance of [R, v, p, d of column 0 (zero without columns), biases]."""
    M, K = state.n_trials, state.n_contacts
    idx = list(range(9)) + (list(range(9, 12)) if K else []) + list(range(9 + 3 * K, state.dim))
    out = np.zeros((M, n_std, n_std))
    pos = list(range(9)) + (list(range(9, 12)) if K else []) + list(range(12, n_std))
    out[np.ix_(np.arange(M), pos, pos)] = state.P[np.ix_(np.arange(M), idx, idx)]
    return out


def _support_event(state: FilterState, sched, i: int, kin, noise: dict, S_contact: np.ndarray,
                   has_support: bool) -> bool:
    """Apply the support policy's action at kinematics sample i (jump or re-initialisation); returns
    whether a support column is in force afterwards."""
    act, foot = sched.action[i], sched.support[i]
    if act == SWITCH and has_support:
        old = sched.previous[i]
        h = kin.p_base_sole[i, foot] - kin.p_base_sole[i, old]
        state.d[:, 0] = state.d[:, 0] + np.einsum("mij,j->mi", state.R, h)
        if kin.J_pos is not None:
            Jh = kin.J_pos[i, foot] - kin.J_pos[i, old]
            cov_h = noise["encoder"] ** 2 * Jh @ Jh.T
        else:
            cov_h = kin.cov_pos[i, foot] + kin.cov_pos[i, old]
        state.P[:, sl_d(0), sl_d(0)] += state.R @ cov_h @ np.swapaxes(state.R, -1, -2)
    elif act == REINIT or (act == SWITCH and not has_support):
        _reinit_contact(state, kin.p_base_sole[i, foot], kin.cov_pos[i, foot] + S_contact)
        has_support = True
    return has_support and foot >= 0


def _reinit_contact(state: FilterState, p_base_sole: np.ndarray, cov_base: np.ndarray) -> None:
    """d = p + R h with xi_d = xi_p (+ R cov R^T): cross-covariances copied from the position block."""
    state.d[:, 0] = state.p + np.einsum("mij,j->mi", state.R, p_base_sole)
    sd = sl_d(0)
    P = state.P
    P[:, sd, :] = P[:, SL_P, :]
    P[:, :, sd] = P[:, :, SL_P]
    P[:, sd, sd] = P[:, SL_P, SL_P] + state.R @ cov_base @ np.swapaxes(state.R, -1, -2)



def filter_estimate(result: FilterResult, trial: int = 0):
    """One trial of a FilterResult as an Estimate (std columns where the covariance was kept)."""
    from ..estimates import estimate_from_arrays
    return estimate_from_arrays(result.t, result.R[trial], result.v[trial], result.p[trial], result.d[trial],
                                None if result.bias is None else result.bias[trial],
                                result.std_world[trial], result.t_cov)
