"""Cross-check on recorded data: our estimators against GTSAM's legged estimators on GTSAM's staircase log.

The log is GTSAM's `legged_staircase` example (a quadruped climbing stairs, IMU at
100 Hz, contact points of the feet on the ground at 10 Hz), imported with the IMU's
pose in the body frame that GTSAM's example uses (`make_legged_estimator_params`:
body_P_imu = (0.30, 0, 0.15)). Four estimators run on the same walking log, from the
same initial state and with the same noise model:
- ours: the static-contact InEKF with one contact column per foot on the ground
  (`--contacts all`) and the batch smoother with the multi-contact graph;
- GTSAM's: `LeggedInvariantEKF` and `LeggedFixedLagSmoother` (lag 1 s).

Matching the models. GTSAM's example tuning differs from ours in two places that
change the trajectory by decimetres, so the cross-check gives GTSAM our model:
- a new foothold gets an independent prior of footholdInitSigma (0.5 m in the
  example) around the base, information the data do not contain; a large value
  (FOOTHOLD_INIT_SIGMA) reproduces Hartley's augmentation (our touchdown), where
  the foothold error is the base error;
- the example's IMU noise (accel 0.02 m/s^2/sqrt(Hz)) is too small for this log:
  the filter's position innovations have NIS 2.0 per dimension; STAIRCASE_NOISE
  (accel 0.05) gives 0.9, and filtering and smoothing then agree.
GTSAM's smoother needs full-contact initialisation (otherwise GTSAM reports an
indeterminate system) and does not move before the first event with all four feet
down (0.62 s), so trajectories are compared as displacements from that time.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import gtsam
import numpy as np

from .inekf import FilterConfig, run_filter
from .inekf.filter import InitialState, prior_covariance
from .streams import WalkingLog
from .peers import legged_peer, peer_params

STAIRCASE_BODY_P_IMU = np.array([0.30, 0.0, 0.15])
STAIRCASE_NOISE = {"gyro": 8e-4, "accel": 0.05, "gyro_bias": 1e-4, "accel_bias": 5e-3, "foot_position": 0.03}
STAIRCASE_P0 = np.array([0.0, 0.0, 0.76])       # GTSAM's example's initial IMU position
FOOTHOLD_INIT_SIGMA = 5.0                       # m; -> Hartley's augmentation
FOOTHOLD_PROCESS_SIGMA = 1e-4                   # m/sqrt(s): slip of a foothold (GTSAM's example; our floor)
PEER_INTEGRATION_STD = 1e-3     # GTSAM's example; with 1e-4 its smoother's bias elimination is indeterminate
INIT_STD = {"roll_pitch": 0.1, "yaw": 1e-3, "v": 0.05 ** 0.5, "p": 0.05 ** 0.5, "bg": 1e-3, "ba": 0.05}
LABELS = {"filter": "InEKF static-contact, all contacts (ours)", "batch": "batch smoother, all contacts (ours)",
          "fixed-lag": "fixed-lag smoother 1 s, all contacts (ours)",
          "gtsam-legged-iekf": "gtsam.LeggedInvariantEKF", "gtsam-legged-fls": "gtsam.LeggedFixedLagSmoother"}
PAIRS = (("filter", "gtsam-legged-iekf"), ("batch", "gtsam-legged-fls"), ("fixed-lag", "gtsam-legged-fls"),
         ("filter", "batch"), ("gtsam-legged-iekf", "gtsam-legged-fls"))


def staircase_source() -> Path:
    """The folder of GTSAM's legged_staircase example log inside the installed gtsam."""
    return Path(gtsam.findExampleDataFile("legged_staircase/metadata.csv")).parent


def import_staircase(out: str | Path) -> Path:
    """Import the staircase log as the cross-check uses it (body_P_imu and noise as above)."""
    from .importers.gtsam_legged import import_gtsam_legged
    import_gtsam_legged(staircase_source(), out, np.eye(3), STAIRCASE_BODY_P_IMU, STAIRCASE_NOISE)
    return Path(out)


@dataclass
class Trajectory:
    name: str
    t: np.ndarray        # (N,) s
    p: np.ndarray        # (N, 3) IMU position in world, m
    seconds: float       # wall time


@dataclass
class CrossCheck:
    trajectories: dict[str, Trajectory]
    t_align: float                       # displacements are taken from this time
    t_grid: np.ndarray                   # common times of the comparison (contact events after t_align)
    displacement: dict[str, np.ndarray] = field(default_factory=dict)   # name -> (T, 3) on t_grid
    nis_per_dof: float = float("nan")

    def difference(self, a: str, b: str) -> np.ndarray:
        """(T, 3) displacement of a minus that of b over t_grid."""
        return self.displacement[a] - self.displacement[b]

    def table(self) -> list[dict]:
        """Per pair: final horizontal/3-D displacement difference, climb difference, max over time."""
        rows = []
        for a, b in PAIRS:
            d = self.difference(a, b)
            rows.append({"pair": f"{a} vs {b}", "final_m": float(np.linalg.norm(d[-1])),
                         "climb_m": float(d[-1, 2]), "max_m": float(np.max(np.linalg.norm(d, axis=1))),
                         "rms_m": float(np.sqrt(np.mean(np.sum(d * d, axis=1))))})
        return rows


def first_full_contact(log: WalkingLog) -> float:
    """Time of the first contact sample with every foot down (GTSAM's full-contact initialisation)."""
    full = np.flatnonzero(log.contacts.in_contact.all(axis=1))
    return float(log.contacts.t[full[0]]) if len(full) else float(log.contacts.t[0])


def run_crosscheck(log: WalkingLog, lag_s: float = 1.0, foothold_init_sigma: float = FOOTHOLD_INIT_SIGMA,
                   progress=None) -> CrossCheck:
    """The four estimators on one log from the same initial state (R = I, p = STAIRCASE_P0, v = 0)."""
    from .smoother.batch import smooth_batch
    from .smoother.fixed_lag import smooth_fixed_lag
    from .smoother.graph import SmootherConfig, navstate_covariance
    cfg = FilterConfig(variant="static-contact", contacts="all", debounce_s=0.0, estimate_bias=False,
                       init_std=INIT_STD, contact_velocity_floor=FOOTHOLD_PROCESS_SIGMA, contact_std_m=0.0)
    R0, v0, p0 = np.eye(3), np.zeros(3), STAIRCASE_P0.copy()
    P0 = prior_covariance(cfg, R0, False, v0, p0)
    init = InitialState(R0[None], v0[None], p0[None], P0[None])
    out: dict[str, Trajectory] = {}

    def step(name: str) -> None:
        if progress:
            progress(name, len(out) / 5)

    step("filter")
    t0 = time.perf_counter()
    front = run_filter(log, cfg, init)
    out["filter"] = Trajectory("filter", front.t, front.p[0], time.perf_counter() - t0)
    step("batch")
    t0 = time.perf_counter()
    sm = smooth_batch(log, SmootherConfig(filter=cfg), init, covariances=False)
    out["batch"] = Trajectory("batch", sm.t, sm.p, time.perf_counter() - t0)
    step("fixed-lag")
    t0 = time.perf_counter()
    fl = smooth_fixed_lag(log, SmootherConfig(filter=cfg), lag_s, init, covariances=False)
    out["fixed-lag"] = Trajectory("fixed-lag", fl.t, fl.p, time.perf_counter() - t0)

    nav0 = gtsam.NavState(gtsam.Rot3(R0), p0, v0)
    cov0 = navstate_covariance(R0, v0, p0, P0)
    for kind, full in (("gtsam-legged-iekf", False), ("gtsam-legged-fls", True)):
        step(kind)
        p = peer_params(log, integration_std=PEER_INTEGRATION_STD)
        p.contactCovariance = np.eye(3) * float(log.metadata.noise.get("foot_position", 0.005)) ** 2
        p.footholdInitSigma = foothold_init_sigma
        p.footholdProcessSigma = FOOTHOLD_PROCESS_SIGMA
        p.useFullContactInitialization = full
        t0 = time.perf_counter()
        res = legged_peer(log, nav0, cov0, kind, lag_s, params=p, at_kinematics=True, foot_std_m=foothold_init_sigma)
        out[kind] = Trajectory(kind, res.t, res.p, time.perf_counter() - t0)

    t_align = first_full_contact(log)
    grid = log.contacts.t[(log.contacts.t >= t_align) & (log.contacts.t <= min(tr.t[-1] for tr in out.values()))]
    cc = CrossCheck(out, t_align, grid, nis_per_dof=front.stats.nis_per_dof)
    for name, tr in out.items():
        p_grid = np.stack([np.interp(grid, tr.t, tr.p[:, c]) for c in range(3)], axis=1)
        cc.displacement[name] = p_grid - p_grid[0]
    return cc


def markdown(cc: CrossCheck) -> str:
    """The cross-check's figures as a markdown table (displacements from t_align)."""
    lines = [f"Displacement from t = {cc.t_align:.3f} s (first full contact) to t = {cc.t_grid[-1]:.2f} s; "
             f"filter NIS per dimension {cc.nis_per_dof:.2f}.", "",
             "| estimator | final x, y, z [m] | wall time [s] |", "|---|---|---|"]
    for name, tr in cc.trajectories.items():
        d = cc.displacement[name][-1]
        lines.append(f"| {LABELS[name]} | {d[0]:.3f}, {d[1]:.3f}, {d[2]:.3f} | {tr.seconds:.2f} |")
    lines += ["", "| pair | final difference [m] | climb difference [m] | max over time [m] | RMS [m] |",
              "|---|---|---|---|---|"]
    for r in cc.table():
        lines.append(f"| {r['pair']} | {r['final_m']:.3f} | {r['climb_m']:+.3f} | {r['max_m']:.3f} | "
                     f"{r['rms_m']:.3f} |")
    return "\n".join(lines)


def with_example_tuning(cc_log: WalkingLog) -> CrossCheck:
    """The same comparison with GTSAM's example tuning (accel 0.02, footholdInitSigma 0.5) for reference."""
    noise = dict(cc_log.metadata.noise, accel=0.02)
    log = replace(cc_log, metadata=replace(cc_log.metadata, noise=noise))
    return run_crosscheck(log, foothold_init_sigma=0.5)
