"""Build the DRS factor graph of a walking log (estimation-model.md, factor table).

Keyframes sit on kinematics samples: every n-th one (the keyframe rate, default 50 Hz)
and every sample where the support foot changes, so each switching factor uses the
kinematics of its own instant. Variables: X_k (gtsam.NavState, base in world), one
support point D per keyframe (two at a switch: the old foot's and the new foot's), one
constant IMU bias B. Factors: ImuFactor2 between keyframes (GTSAM preintegration),
BetweenFactorPoint3 of the integrated contact velocity between a foot's D variables,
leg kinematics on (X_k, D), support switching on (X_k, D_old, D_new), normal alignment
on X_k, and priors on X_0 (from the InEKF) and B. The leg-kinematics and normal-alignment
factors carry every reading since the previous keyframe, referred to t_k and averaged
(kinematics_window.py), so the graph uses the same kinematics as the 500 Hz filter.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from factors.foot_motion import foot_motion_factor, integrate_velocity
from factors.imu import imu_factor, preintegrate, preintegration_params
from factors.leg_kinematics import leg_kinematics_factor
from factors.normal_alignment import normal_alignment_factor
from factors.support_switch import support_switch_factor

from ..errors import DrsError
from ..inekf.filter import FilterConfig, FilterResult, contact_velocity_density
from ..inekf.inputs import Kinematics, belt_velocity_surface, surface_at
from ..inekf.contacts import ContactSchedule
from ..inekf.support import REINIT, SWITCH, SupportSchedule
from ..lie import hat
from ..logs import WalkingLog
from .kinematics_window import imu_track, window_measurement

X = lambda k: gtsam.symbol("x", k)  # noqa: E731
D = lambda k: gtsam.symbol("d", k)  # noqa: E731
B = gtsam.symbol("b", 0)


@dataclass(frozen=True)
class SmootherConfig:
    """Smoother settings (the filter's noise settings are shared through `filter`)."""

    keyframe_hz: float = 50.0
    filter: FilterConfig = field(default_factory=FilterConfig)
    bias_prior_std: tuple[float, float] = (0.01, 0.1)    # gyro rad/s, accel m/s^2 (when estimated)
    max_iterations: int = 30                              # batch Gauss-Newton (converged runs stop earlier)
    fixed_lag_iterations: int = 3                         # at most, per fixed-lag update
    fixed_lag_relinearize_rad: float = 0.005              # iterate again while the newest attitude moves more
    tolerance: float = 1e-6                               # max |delta| to stop


@dataclass
class KeyframeGraph:
    """The graph, its initial values and what each key means."""

    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    t: np.ndarray            # (K,) keyframe times
    kin_index: np.ndarray    # (K,) kinematics sample of each keyframe
    d_key_of: np.ndarray     # (K,) the D key in force after each keyframe (-1: no support)
    with_bias: bool
    counts: dict
    factor_start: np.ndarray  # (K+1,) factors [factor_start[k], factor_start[k+1]) arrive with keyframe k
    d_created: np.ndarray     # (n_D,) keyframe at which D(n) is created

    def new_keys(self, k: int) -> list[int]:
        """Keys first introduced at keyframe k (B with the first)."""
        keys = [X(k)] + [D(n) for n in np.flatnonzero(self.d_created == k)]
        return keys + [B] if k == 0 else keys


def select_keyframes(t_kin: np.ndarray, events: np.ndarray, t_imu0: float, rate_hz: float) -> np.ndarray:
    """Kinematics-sample indices of the keyframes: a regular grid plus every contact event
    (events: samples where the support foot changes; empty for the multi-contact graph, whose
    windows carry touchdowns and lift-offs), and the last sample."""
    if len(t_kin) < 2:
        raise DrsError("joints.csv/feet.csv: at least two kinematics samples are needed to smooth")
    period = np.median(np.diff(t_kin))
    step = max(1, int(round(1.0 / (rate_hz * period))))
    first = int(np.searchsorted(t_kin, t_imu0))
    grid = np.arange(first, len(t_kin), step)
    events = np.append(events[events >= first], len(t_kin) - 1)
    # a grid keyframe closer than half a keyframe period to an event or to the previous grid
    # keyframe is dropped: very short IMU factors are nearly singular (the fixed-lag smoother's
    # solves and the marginals fail on them); its readings join the next keyframe's window
    min_gap = 0.5 / rate_hz - 1e-9
    gap = np.min(np.abs(t_kin[grid][:, None] - t_kin[events][None, :]), axis=1)
    kept, last = [], -np.inf
    for g, d in zip(grid, gap):
        if g == first or (d >= min_gap and t_kin[g] - last >= min_gap):
            kept.append(g)
            last = t_kin[g]
    return np.unique(np.concatenate([np.asarray(kept, dtype=int), events]))


def contact_events(sched) -> np.ndarray:
    """Kinematics samples that must be keyframes: where a SupportSchedule acts (none for a ContactSchedule)."""
    if isinstance(sched, ContactSchedule):
        return np.zeros(0, dtype=int)
    return np.flatnonzero(sched.action != 0)


def _nav(R, p, v) -> gtsam.NavState:
    return gtsam.NavState(gtsam.Rot3(R), np.asarray(p, float), np.asarray(v, float))


def navstate_covariance(R: np.ndarray, v: np.ndarray, p: np.ndarray, P_xi: np.ndarray) -> np.ndarray:
    """Covariance in GTSAM's NavState tangent [dR, dp, dv] (body) of a right-invariant (R, v, p) covariance.

    X^ = Exp(xi) X = X Exp(Ad_{X^-1} xi): body = Ad_{X^-1} xi in [R, v, p] order, then reordered."""
    Rt = R.T
    Ad_inv = np.zeros((9, 9))
    Ad_inv[0:3, 0:3] = Rt
    Ad_inv[3:6, 3:6] = Rt
    Ad_inv[6:9, 6:9] = Rt
    Ad_inv[3:6, 0:3] = -Rt @ hat(v)
    Ad_inv[6:9, 0:3] = -Rt @ hat(p)
    body = Ad_inv @ P_xi @ Ad_inv.T
    order = np.r_[0:3, 6:9, 3:6]
    return body[np.ix_(order, order)]


def _front_state(front: FilterResult, j: int, m: int) -> gtsam.NavState:
    """The front end's state at kinematics sample j (after its update) when it kept those, else at
    IMU sample m (the latest at or before the keyframe)."""
    if front.at_kinematics is not None and np.isfinite(front.at_kinematics[2][0, j, 0]):
        R, v, p = (a[0, j] for a in front.at_kinematics)
        return _nav(R, p, v)
    return _nav(front.R[0, m], front.p[0, m], front.v[0, m])


def build_graph(log: WalkingLog, kin: Kinematics, sched: SupportSchedule | ContactSchedule, front: FilterResult,
                config: SmootherConfig, noise: dict) -> KeyframeGraph:
    """The whole-log graph with initial values from the front-end filter (trial 0).

    sched: the support policy's schedule (one support point chain, switching factors) or the
    multi-contact policy's (one chain per foot on the ground, from touchdown to lift-off)."""
    fcfg = config.filter
    multi = isinstance(sched, ContactSchedule)
    kf = select_keyframes(kin.t, contact_events(sched), log.imu.t[0], config.keyframe_hz)
    t_kf = kin.t[kf]
    with_bias = front.bias is not None
    use_orientation = fcfg.variant == "proposed"
    use_vd = fcfg.variant != "static-contact"
    # front-end states at the keyframes (nearest earlier IMU sample)
    i_imu = np.clip(np.searchsorted(front.t, t_kf, side="right") - 1, 0, len(front.t) - 1)
    params = preintegration_params(log.metadata.gravity, noise["gyro"], noise["accel"])
    b0 = gtsam.imuBias.ConstantBias(front.bias[0, 0, 3:], front.bias[0, 0, :3]) if with_bias \
        else gtsam.imuBias.ConstantBias()
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    values.insert(B, b0)
    sg, sa = config.bias_prior_std if with_bias else (1e-6, 1e-6)   # fixed, yet well conditioned
    graph.add(gtsam.PriorFactorConstantBias(B, b0, gtsam.noiseModel.Diagonal.Sigmas(np.r_[[sa] * 3, [sg] * 3])))
    s2c = fcfg.contact_std_m ** 2 * np.eye(3)
    density = contact_velocity_density(log, fcfg, noise)
    n_s_kin = surface_at(log, kin.t).normal if use_orientation else None
    tilt2 = fcfg.sole_tilt_std_rad ** 2
    g_world = np.asarray(log.metadata.gravity, float)
    b_g, b_a = (front.bias[0, 0, :3], front.bias[0, 0, 3:]) if with_bias else (np.zeros(3), np.zeros(3))
    track = imu_track(log.imu.t, log.imu.gyro_base - b_g, log.imu.accel_base - b_a, kin.t)
    u_belt = belt_velocity_surface(log)
    fv = log.foot_velocity
    measure = sched.measure if multi else None

    counts = {"keyframes": len(kf), "imu": 0, "kinematics": 0, "kinematics_readings": 0, "kinematics_unused": 0,
              "orientation": 0, "switch": 0, "foot_motion": 0}
    d_key_of = np.full(len(kf), -1)
    n_d = 0

    def new_d(value: np.ndarray) -> int:
        nonlocal n_d
        key = D(n_d)
        n_d += 1
        values.insert(key, value)
        return key

    def moved_d(k: int, key: int, foot: int) -> tuple[int, np.ndarray]:
        """The next D of a foot in contact since keyframe k-1: moved with the surface (foot-motion factor);
        returns it and the contact-point velocity over the window."""
        t0, t1 = t_kf[k - 1], t_kf[k]
        if not use_vd:
            disp = np.zeros(3)
        elif fv is not None:
            disp = integrate_velocity(fv.t, fv.v_world[:, foot], t0, t1)
        else:
            v = surface_at(log, np.array([t0, t1])).point_velocity(values.atPoint3(key), u_belt)
            disp = 0.5 * (v[0] + v[1]) * (t1 - t0)
        new = new_d(values.atPoint3(key) + disp)
        graph.add(foot_motion_factor(key, new, disp, t1 - t0, density))
        counts["foot_motion"] += 1
        return new, disp / (t1 - t0)

    def kinematics_factors(k: int, j: int, idx: np.ndarray, foot: int, key: int, R_k: np.ndarray,
                           v_contact: np.ndarray) -> None:
        """Leg kinematics (and normal alignment) of the readings idx of one foot, referred to keyframe k."""
        if not len(idx):
            return
        w = window_measurement(track, kin.t, j, idx, kin.p_base_sole[idx, foot],
                               kin.cov_pos[idx, foot] + s2c, R_k, g_world, v_contact,
                               None if not use_orientation or kin.n_base_sole is None else kin.n_base_sole[idx, foot],
                               n_s_kin[idx] if use_orientation else None,
                               None if kin.cov_rot is None else
                               np.trace(kin.cov_rot[idx, foot], axis1=1, axis2=2) / 3 + tilt2)
        graph.add(leg_kinematics_factor(X(k), key, w.p_base_sole, w.cov, w.tau_s))
        counts["kinematics"] += 1
        counts["kinematics_readings"] += w.n
        if w.n_base_sole is not None:
            sigma = np.sqrt(w.rot_var + noise["surface_orientation"] ** 2)
            graph.add(normal_alignment_factor(X(k), w.n_world_surface, w.n_base_sole, sigma))
            counts["orientation"] += 1

    cur_key, cur_foot = -1, -1          # support policy: the support point chain
    chains: dict[int, int] = {}         # multi-contact policy: foot -> its current D key (insertion order)
    factor_start = np.zeros(len(kf) + 1, dtype=int)
    d_created = []
    for k, j in enumerate(kf):
        factor_start[k] = 0 if k == 0 else graph.size()
        d_created += [k - 1] * (n_d - len(d_created))     # D keys made in the previous iteration
        m = i_imu[k]
        nav_k = _front_state(front, j, m)
        values.insert(X(k), nav_k)
        if k == 0:
            P0 = front.P_xi[0, 0][:9, :9]
            cov = navstate_covariance(front.R[0, m], front.v[0, m], front.p[0, m], P0)
            graph.add(gtsam.PriorFactorNavState(X(0), values.atNavState(X(0)),
                                                gtsam.noiseModel.Gaussian.Covariance(cov + 1e-12 * np.eye(9))))
        else:
            pim = preintegrate(params, b0, log.imu.t, log.imu.gyro_base, log.imu.accel_base, t_kf[k - 1], t_kf[k])
            graph.add(imu_factor(X(k - 1), X(k), B, pim))
            counts["imu"] += 1
        R_k, p_k = nav_k.attitude().matrix(), nav_k.position()
        if multi:
            window = np.arange(kf[k - 1] + 1, j + 1) if k > 0 else np.array([j])
            for foot in list(chains):
                chains[foot], v_contact = moved_d(k, chains[foot], foot)
                kinematics_factors(k, j, window[measure[window, foot]], foot, chains[foot], R_k, v_contact)
                if not sched.has_column[j, foot]:                                 # lifted off in the window
                    del chains[foot]
            for foot in np.flatnonzero(sched.has_column[j]):                       # touched down in the window
                foot = int(foot)
                if foot not in chains:
                    idx = window[measure[window, foot]]
                    # the world point under the foot, from its reading nearest the keyframe
                    chains[foot] = new_d(p_k + R_k @ kin.p_base_sole[idx[-1], foot])
                    kinematics_factors(k, j, idx, foot, chains[foot], R_k, np.zeros(3))
            d_key_of[k] = next(iter(chains.values()), -1)
            continue
        act, foot = sched.action[j], sched.support[j]
        fresh = False
        before = sched.previous[j] if act == SWITCH else foot      # the foot on the ground before the action
        v_contact = np.zeros(3)        # contact-point velocity over the window (world)
        if cur_key >= 0 and before == cur_foot and act != REINIT:
            # the support point moves with the surface since the previous keyframe
            cur_key, v_contact = moved_d(k, cur_key, cur_foot)
        elif before >= 0:
            # (re)initialised support point: tied to the base by the kinematics only
            cur_key = new_d(p_k + R_k @ kin.p_base_sole[j, before])
            fresh = True
        else:
            cur_key, cur_foot = -1, -1
            continue
        # the kinematics of the window (t_{k-1}, t_k], referred to t_k and averaged
        idx = np.arange(kf[k - 1] + 1, j) if k > 0 and not fresh else np.arange(0)
        ok = sched.measure[idx] & (sched.support[idx] == before)
        if fresh:
            counts["kinematics_unused"] += int(np.sum(sched.measure[kf[k - 1] + 1:j])) if k > 0 else 0
        idx = idx[ok]
        if sched.measure[j] or act == SWITCH or fresh:
            idx = np.append(idx, j)
        kinematics_factors(k, j, idx, before, cur_key, R_k, v_contact)
        if act == SWITCH:
            h = kin.p_base_sole[j, foot] - kin.p_base_sole[j, before]
            if kin.J_pos is not None:
                Jh = kin.J_pos[j, foot] - kin.J_pos[j, before]
                cov_h = noise["encoder"] ** 2 * Jh @ Jh.T + s2c
            else:
                cov_h = kin.cov_pos[j, foot] + kin.cov_pos[j, before] + s2c
            new = new_d(values.atPoint3(cur_key) + R_k @ h)
            graph.add(support_switch_factor(X(k), cur_key, new, h, cov_h))
            counts["switch"] += 1
            cur_key = new
        cur_foot = foot
        d_key_of[k] = cur_key
    d_created += [len(kf) - 1] * (n_d - len(d_created))
    factor_start[len(kf)] = graph.size()
    return KeyframeGraph(graph, values, t_kf, kf, d_key_of, with_bias, counts, factor_start,
                         np.asarray(d_created, dtype=int))
