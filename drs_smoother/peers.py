"""GTSAM's own legged estimators run on a walking log: outside peers to measure against.

`gtsam.LeggedFixedLagSmoother` and `gtsam.LeggedInvariantEKF` assume stationary
footholds and have no contact-velocity input and no orientation measurement; here they
get the same IMU and the same sole positions (base frame, from our kinematics) as our
estimators, with contacts processed at `contact_hz` (one GTSAM keyframe each for the
smoother). With two feet, useFullContactInitialization must be off or they never
initialise. Their state matrix has p in column 3 and v in column 4.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import gtsam
import numpy as np

from .estimates import TrajectoryResult
from .inekf.filter import resolve_noise, FilterConfig
from .inekf.inputs import kinematics_from_log
from .streams import WalkingLog


@dataclass
class PeerResult(TrajectoryResult):
    """A GTSAM legged estimator's trajectory (no contact point, no std columns)."""

    t: np.ndarray        # (N,) times of the estimates (contact updates)
    R: np.ndarray        # (N, 3, 3)
    p: np.ndarray        # (N, 3)
    v: np.ndarray        # (N, 3)
    seconds: float       # wall time of the estimator calls only
    n_imu: int
    update_s: np.ndarray | None = None   # (N,) wall time of each contact update (processContacts)


PEERS = ("gtsam-legged-iekf", "gtsam-legged-fls")
CONTACT_HZ = 50.0               # contacts processed (the smoother's keyframes) at this rate by default
MIN_IMU_PER_KEYFRAME = 4        # legged_peer_or_fallback's last step


def legged_fixed_lag_smoother(log: WalkingLog, nav0: gtsam.NavState, cov0: np.ndarray, lag_s: float = 1.0,
                              contact_hz: float = CONTACT_HZ) -> PeerResult:
    """Run gtsam.LeggedFixedLagSmoother over the log from nav0 (covariance cov0, GTSAM NavState tangent)."""
    return legged_peer(log, nav0, cov0, "gtsam-legged-fls", lag_s, contact_hz)


def peer_params(log: WalkingLog, integration_std: float = 1e-4) -> gtsam.LeggedEstimatorParams:
    """GTSAM legged-estimator parameters from the log's noise (metadata, else our defaults);
    integration_std: the preintegration's integration noise (GTSAM's legged example uses 1e-3)."""
    noise = resolve_noise(log, FilterConfig())
    params = gtsam.LeggedEstimatorParams()
    pim = gtsam.PreintegrationCombinedParams(np.asarray(log.metadata.gravity, float))
    pim.setGyroscopeCovariance(noise["gyro"] ** 2 * np.eye(3))
    pim.setAccelerometerCovariance(noise["accel"] ** 2 * np.eye(3))
    pim.setIntegrationCovariance(integration_std ** 2 * np.eye(3))
    pim.setBiasOmegaCovariance(noise["gyro_bias"] ** 2 * np.eye(3))
    pim.setBiasAccCovariance(noise["accel_bias"] ** 2 * np.eye(3))
    params.preintegrationParams = pim
    params.useFullContactInitialization = False
    params.body_P_imu = gtsam.Pose3()          # our base frame is the IMU frame
    return params


def legged_peer(log: WalkingLog, nav0: gtsam.NavState, cov0: np.ndarray, kind: str, lag_s: float = 1.0,
                contact_hz: float = CONTACT_HZ, foot_std_m: float = 0.01, params: gtsam.LeggedEstimatorParams | None = None,
                at_kinematics: bool = False, feet0: np.ndarray | None = None) -> PeerResult:
    """Run one of PEERS over the log from nav0 (covariance cov0 of the 9-D navigation state;
    the invariant EKF's footholds get foot_std_m).

    Contacts are processed every 1/contact_hz on the IMU grid with the latest kinematics, or with
    at_kinematics at each kinematics time (predicting up to it with the held IMU sample, as GTSAM's
    legged example replays its logs: each reading used once). feet0 (3, F): the initial footholds
    (default: from the first kinematics sample; feet without kinematics at the base)."""
    params = peer_params(log) if params is None else params
    kin = kinematics_from_log(log, resolve_noise(log, FilterConfig())["encoder"])
    imu = log.imu
    names = list(log.foot_names)
    j_at = np.clip(np.searchsorted(kin.t, imu.t, side="right") - 1, 0, len(kin.t) - 1)
    c_at = np.clip(np.searchsorted(log.contacts.t, imu.t, side="right") - 1, 0, len(log.contacts.t) - 1)
    R0, p0 = nav0.attitude().matrix(), nav0.position()
    # feet without kinematics at the start (out of contact) start at the base; GTSAM
    # re-initialises a foothold at its touchdown
    feet0 = (p0[:, None] + R0 @ np.nan_to_num(kin.p_base_sole[j_at[0]]).T) if feet0 is None else feet0
    if kind == "gtsam-legged-fls":
        est = gtsam.LeggedFixedLagSmoother(nav0, feet0, cov0, params, lag_s, names)
    elif kind == "gtsam-legged-iekf":
        P0 = np.eye(9 + 3 * len(names)) * foot_std_m ** 2
        P0[:9, :9] = cov0
        est = gtsam.LeggedInvariantEKF(nav0, feet0, P0, params, names)
    else:
        raise ValueError(f"unknown peer '{kind}' (choose from {', '.join(PEERS)})")
    prev = log.contacts.in_contact[c_at[0]].copy()
    t_out, R_out, p_out, v_out, updates = [], [], [], [], []

    def process(t: float, j: int) -> None:
        nonlocal prev
        flags = log.contacts.in_contact[max(0, int(np.searchsorted(log.contacts.t, t, side="right")) - 1)]
        contacts = []
        for f in range(len(names)):
            if flags[f] and np.all(np.isfinite(kin.p_base_sole[j, f])):
                c = gtsam.ContactMeasurement()
                c.foot, c.bodyPoint, c.touchdown = f, kin.p_base_sole[j, f], bool(not prev[f])
                contacts.append(c)
        prev = flags.copy()
        tic = time.perf_counter()
        est.processContacts(contacts)
        updates.append(time.perf_counter() - tic)
        M = est.estimate().matrix()
        t_out.append(t)
        R_out.append(M[:3, :3])
        p_out.append(M[:3, 3])
        v_out.append(M[:3, 4])

    t0 = time.perf_counter()
    if at_kinematics:
        # events: IMU samples (0) and kinematics times (1), IMU first on ties; the IMU sample is held
        jj = np.flatnonzero((kin.t >= imu.t[0]) & (kin.t <= imu.t[-1]))
        times = np.concatenate([imu.t[1:], kin.t[jj]])
        kinds = np.concatenate([np.zeros(len(imu.t) - 1, int), np.ones(len(jj), int)])
        ref = np.concatenate([np.arange(1, len(imu.t)), jj])
        order = np.lexsort((kinds, times))
        held, t_cur = 0, imu.t[0]
        for e in order:
            if times[e] > t_cur:
                est.predict(imu.gyro_base[held], imu.accel_base[held], times[e] - t_cur)
                t_cur = times[e]
            if kinds[e] == 0:
                held = ref[e]
            else:
                process(times[e], ref[e])
    else:
        every = max(1, int(round(1.0 / (contact_hz * np.median(np.diff(imu.t))))))
        for i in range(len(imu.t) - 1):
            est.predict(imu.gyro_base[i], imu.accel_base[i], imu.t[i + 1] - imu.t[i])
            if (i + 1) % every == 0:
                process(imu.t[i + 1], j_at[i + 1])
    seconds = time.perf_counter() - t0
    return PeerResult(np.array(t_out), np.array(R_out), np.array(p_out), np.array(v_out), seconds, len(imu.t),
                      np.array(updates))


# NavState tangent [dR, dp, dv]: 0.1 rad, 1 cm, 0.3 m/s, uncorrelated
FALLBACK_PRIOR = np.diag([0.1 ** 2] * 3 + [0.01 ** 2] * 3 + [0.3 ** 2] * 3)
FALLBACK_NOTE = "prior replaced by diag(0.1 rad, 1 cm, 0.3 m/s)"


def legged_peer_or_fallback(log: WalkingLog, nav0: gtsam.NavState, cov0: np.ndarray, kind: str,
                            lag_s: float = 1.0) -> tuple[PeerResult, str]:
    """legged_peer with the caller's prior; if GTSAM reports an indeterminate system (its legged
    smoother does with loose, correlated priors and large initial errors), once more with
    FALLBACK_PRIOR; if still, with contacts (its keyframes) at most every MIN_IMU_PER_KEYFRAME IMU
    samples. Returns the result and a note ('' if none); a last failure raises.

    The last step, measured on the iCub walk (100 Hz IMU, 1 s lag, from the truth's first state with
    FALLBACK_PRIOR): indeterminate with a keyframe every IMU sample (near its foothold f1) or every two
    (50 Hz contacts: near x443, 0.17 s after a 20 ms double support); it runs at 33 and 25 Hz, and at 50 Hz
    with a 2 s lag: short CombinedImuFactors between keyframes leave its marginals near-singular."""
    try:
        return legged_peer(log, nav0, cov0, kind, lag_s), ""
    except RuntimeError as exc:
        note = f"{FALLBACK_NOTE} after: {_first_line(exc)}"
    try:
        return legged_peer(log, nav0, FALLBACK_PRIOR.copy(), kind, lag_s), note
    except RuntimeError as exc:
        imu_hz = 1.0 / float(np.median(np.diff(log.imu.t)))
        contact_hz = imu_hz / MIN_IMU_PER_KEYFRAME
        if contact_hz >= CONTACT_HZ:
            raise
        res = legged_peer(log, nav0, FALLBACK_PRIOR.copy(), kind, lag_s, contact_hz)
        return res, (f"{note}; again ({_first_line(exc)}) with a keyframe every {imu_hz / CONTACT_HZ:.0f} IMU "
                     f"samples ({CONTACT_HZ:g} Hz contacts, a {imu_hz:.0f} Hz IMU): contacts at {contact_hz:.0f} Hz")


def _first_line(exc: Exception) -> str:
    return " ".join(str(exc).strip().splitlines()[:2])
