"""Errors of an estimate against ground truth: on the group, RMSE, convergence, NEES.

Conventions (estimate minus truth, after aligning the estimate's world: alignment.py):
- attitude errors of the world-frame error E = R_est R_true^T, so that they do not depend on how
  the IMU is mounted: the rotation vector dtheta = Log(E); the tilt, the angle between the true and
  the estimated gravity directions seen from the base; roll and pitch, the ZYX Euler angles of E;
  and the heading error, E's rotation about the world's vertical (its twist about z);
- velocity error v_est - v_true (world, m/s), against a smoothed derivative of the positions where
  the ground truth's own velocity is noise (reference_velocity);
- position error dp = p_est - p_true after the alignment ("position": a shift at t_align, the
  estimator's position being its own);
- NEES of (dtheta, dv) in the world frame against the std columns (world axes), 6 DOF.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np
from scipy.special import gammaincinv

from .errors import DrsError, SettingError
from .estimates import Estimate
from .alignment import Alignment, alignment, first_pose_alignment, se3_alignment
from .lie import quat_wxyz_to_rotation, sek3_log, sek3_make, so3_exp, so3_log
from .streams import GroundTruth


def euler_zyx(R: np.ndarray) -> np.ndarray:
    """(..., 3) roll, pitch, yaw (rad) with R = Rz(yaw) Ry(pitch) Rx(roll).

    At pitch +-90 deg (|cos pitch| < 1e-7) only yaw -+ roll is defined: roll is set to 0 there."""
    cos_pitch = np.hypot(R[..., 0, 0], R[..., 1, 0])
    pitch = np.arctan2(-R[..., 2, 0], cos_pitch)
    lock = cos_pitch < 1e-7
    roll = np.where(lock, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    yaw = np.where(lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    return np.stack([roll, pitch, yaw], axis=-1)


@dataclass
class TruthAt:
    """Ground truth interpolated at estimate times."""

    t: np.ndarray
    R: np.ndarray   # (N, 3, 3)
    v: np.ndarray   # (N, 3)
    p: np.ndarray   # (N, 3)


def groundtruth_at(gt: GroundTruth, t: np.ndarray) -> TruthAt:
    """Ground truth at times t (inside its span): linear in p, v and slerp in R."""
    if t[0] < gt.t[0] - 1e-9 or t[-1] > gt.t[-1] + 1e-9:
        raise DrsError(f"groundtruth.csv covers [{gt.t[0]:.3f}, {gt.t[-1]:.3f}] s, the estimate "
                       f"[{t[0]:.3f}, {t[-1]:.3f}] s: the estimate must lie inside the ground truth's span "
                       "(is it an estimate of another log?)")
    Rg = quat_wxyz_to_rotation(gt.quat_world_base_wxyz)
    if len(gt.t) == len(t) and np.array_equal(gt.t, t):
        return TruthAt(t, Rg, gt.v_world_base, gt.p_world_base)
    R, (v, p) = interpolate_pose(gt.t, Rg, (gt.v_world_base, gt.p_world_base), t)
    return TruthAt(t, R, v, p)


def interpolate_pose(t_src: np.ndarray, R_src: np.ndarray, vectors: tuple, t: np.ndarray):
    """(R (N, 3, 3), [each of `vectors` (M, 3)]) at times t inside t_src's span: slerp in R, linear
    in the vectors (a single sample is held)."""
    if len(t_src) == 1:
        return np.broadcast_to(R_src[0], (len(t), 3, 3)).copy(), [np.broadcast_to(x[0], (len(t), 3)).copy()
                                                                  for x in vectors]
    i = np.clip(np.searchsorted(t_src, t, side="right") - 1, 0, len(t_src) - 2)
    a = np.clip((t - t_src[i]) / (t_src[i + 1] - t_src[i]), 0, 1)[:, None]
    rel = so3_log(np.swapaxes(R_src[i], -1, -2) @ R_src[i + 1])
    return R_src[i] @ so3_exp(rel * a), [x[i] + (x[i + 1] - x[i]) * a for x in vectors]


def surface_position_errors(est: Estimate, truth: TruthAt, surface, settle_s: float) -> dict:
    """The base's position on the surface, estimate minus truth in the surface frame (no alignment:
    where on the deck the robot stands is observable with the camera): RMSE after settling, its norm
    and per surface axis (m). (Its norm equals the world-frame position error's.)"""
    R_s, (p_s,) = interpolate_pose(surface.t, quat_wxyz_to_rotation(surface.quat_world_surface_wxyz),
                                   (surface.p_world_surface,), est.t)
    e = np.einsum("nji,nj->ni", R_s, est.p_world_base - truth.p)
    after = est.t >= est.t[0] + settle_s
    return {"rmse_p_surface_m": float(rmse(np.linalg.norm(e[after], axis=1))),
            "rmse_p_surface_xyz_m": [float(x) for x in rmse(e[after])]}


@dataclass
class TrajectoryErrors:
    t: np.ndarray
    rotvec_world: np.ndarray   # (N, 3) rad, Log(R_est R_true^T)
    rpy: np.ndarray            # (N, 3) rad: roll, pitch (ZYX) of R_est R_true^T and the heading error about the vertical
    dv: np.ndarray             # (N, 3) m/s
    dp_drift: np.ndarray       # (N, 3) m, after the alignment
    align_time_s: float
    tilt: np.ndarray | None = None      # (N,) rad, between the true and estimated gravity directions
    alignment: Alignment | None = None


def attitude_errors(R_est: np.ndarray, R_true: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rotvec (N, 3), [roll, pitch, heading] (N, 3), tilt (N,)) of the world-frame error E = R_est R_true^T
    (rad): none of them depends on the frame the IMU is mounted in."""
    E = R_est @ np.swapaxes(R_true, -1, -2)
    rpy = euler_zyx(E)
    rpy[..., 2] = np.arctan2(E[..., 1, 0] - E[..., 0, 1], E[..., 0, 0] + E[..., 1, 1])     # twist about z
    return so3_log(E), rpy, tilt_errors(R_est, R_true)


def trajectory_errors(R_est, v_est, p_est, truth: TruthAt, align_time_s: float = 0.0,
                      align: str = "position") -> TrajectoryErrors:
    """Errors of arrays (N, ...) against truth at the same times, after aligning the estimate's world by
    `align` (alignment.KINDS; "position" and "first" at align_time_s)."""
    a = alignment(align, R_est, p_est, truth.R, truth.p, truth.t, align_time_s)
    R_est, v_est, p_est = a.apply(R_est, v_est, p_est)
    rotvec, rpy, tilt = attitude_errors(R_est, truth.R)
    return TrajectoryErrors(truth.t, rotvec, rpy, v_est - truth.v, p_est - truth.p, align_time_s, tilt, a)


def estimate_errors(est: Estimate, gt: GroundTruth, align_time_s: float = 0.0, align: str = "position") -> TrajectoryErrors:
    return trajectory_errors(est.R_world_base, est.v_world_base, est.p_world_base,
                             groundtruth_at(gt, est.t), align_time_s, align)


def quadratic_fit_derivative(x: np.ndarray, window: int, dt: float) -> np.ndarray:
    """d x / d t of samples x (N, C) dt apart, by least-squares quadratics over `window` (odd) samples: centred
    inside, the first and the last window's fit at the ends (Savitzky-Golay, as scipy.signal.savgol_filter(x, window,
    2, deriv=1, delta=dt, axis=0, mode="interp"); written here because scipy.signal imports scipy.stats, a second at
    every command's start). Both lose about eps |x| / dt to rounding: ours equals SciPy's to 1e-12 of the derivative's
    range for positions within metres of the origin."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or window % 2 != 1 or not 3 <= window <= len(x):
        raise ValueError(f"quadratic_fit_derivative: samples (N, C) and an odd window of 3 .. N samples, got shape "
                         f"{x.shape} and window {window}")
    m = window // 2
    j = np.arange(-m, m + 1, dtype=float)
    c = j / (dt * float(j @ j))              # a centred quadratic's slope at 0 is the linear fit's
    out = np.empty_like(x)
    out[m:len(x) - m] = np.stack([np.correlate(x[:, k], c, mode="valid") for k in range(x.shape[1])], axis=1)
    s = np.arange(window, dtype=float)
    V = np.stack([np.ones(window), s, s * s], axis=1)   # an end window's quadratic a + b s + q s^2, s in samples
    first, last = slice(0, m), slice(len(x) - m, len(x))
    for fitted, ends, s_ends in ((x[:window], first, s[:m]), (x[len(x) - window:], last, s[window - m:])):
        _, b, q = np.linalg.lstsq(V, fitted, rcond=None)[0]
        out[ends] = (b[None, :] + 2.0 * q[None, :] * s_ends[:, None]) / dt
    return out


def reference_velocity(gt: GroundTruth, window_s: float = 0.1, noise_m_s: float = 0.05) -> tuple[GroundTruth, str | None]:
    """The ground truth with a velocity worth scoring against: where its own velocity differs from a smoothed
    derivative of its positions (a local quadratic over window_s) by more than noise_m_s RMS (motion capture's
    finite difference of jittery stamps), that derivative replaces it, and a note says so; else unchanged."""
    t, p = gt.t, gt.p_world_base
    if len(t) < 7:
        return gt, None
    dt = float(np.median(np.diff(t)))
    n = max(int(round(window_s / dt)) | 1, 5)
    if n >= len(t):
        return gt, None
    grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
    if n > len(grid):                # (uneven stamps: fewer grid points than samples)
        return gt, None
    p_grid = np.stack([np.interp(grid, t, p[:, c]) for c in range(3)], axis=1)
    v_grid = quadratic_fit_derivative(p_grid, n, dt)
    v = np.stack([np.interp(t, grid, v_grid[:, c]) for c in range(3)], axis=1)
    gap = float(rmse(np.linalg.norm(gt.v_world_base - v, axis=1)))
    if gap <= noise_m_s:
        return gt, None
    return replace(gt, v_world_base=v), (
        f"groundtruth.csv's velocity differs from its positions' derivative by {gap:.3f} m/s RMS (a finite "
        f"difference of jittery stamps?): velocity is scored against the positions' derivative, a local "
        f"quadratic over {n * dt:.3f} s")


def truth_overlap(est: Estimate, gt: GroundTruth, min_share: float = 0.5) -> tuple[Estimate, str | None]:
    """The estimate's rows inside the ground truth's span, and a note of what was left out (None: nothing).
    Refused when the overlap is less than min_share of the estimate's span."""
    inside = (est.t >= gt.t[0] - 1e-9) & (est.t <= gt.t[-1] + 1e-9)
    if inside.all():
        return est, None
    span = float(est.t[-1] - est.t[0])
    kept = float(est.t[inside][-1] - est.t[inside][0]) if inside.sum() > 1 else 0.0
    if kept < min_share * span:
        raise DrsError(f"groundtruth.csv covers [{gt.t[0]:.3f}, {gt.t[-1]:.3f}] s, the estimate [{est.t[0]:.3f}, "
                       f"{est.t[-1]:.3f}] s: they overlap over {kept:.3f} s, less than {100 * min_share:.0f} % of the "
                       "estimate (is it an estimate of another log?)")
    cut = {k: v[inside] for k, v in est.std.items()} if est.std else est.std
    out = replace(est, t=est.t[inside], p_world_base=est.p_world_base[inside],
                  quat_world_base_wxyz=est.quat_world_base_wxyz[inside], v_world_base=est.v_world_base[inside],
                  d_world=None if est.d_world is None else est.d_world[inside],
                  bias=None if est.bias is None else est.bias[inside], std=cut)
    return out, (f"the ground truth covers [{gt.t[0]:.3f}, {gt.t[-1]:.3f}] s: {int((~inside).sum())} of "
                 f"{len(est.t)} estimates ({span - kept:.3f} s) outside it are left out of the scores")


def rmse(x: np.ndarray, axis=0) -> np.ndarray:
    """Root mean square over `axis`; for (N, 3) vectors pass the norms to get a 3-D RMSE."""
    return np.sqrt(np.mean(np.square(x), axis=axis))


def convergence_time(t: np.ndarray, err_abs: np.ndarray, tol: float) -> float:
    """First time after which |err| stays below tol to the end (NaN if it never does)."""
    above = np.flatnonzero(err_abs >= tol)
    if len(above) == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return float("nan")
    return float(t[above[-1] + 1])


def right_invariant_error(R_est, v_est, p_est, truth: TruthAt) -> np.ndarray:
    """(N, 9) xi = Log(X_est X_true^-1) on SE_2(3) with columns (v, p)."""
    X_est = sek3_make(R_est, np.stack([v_est, p_est], axis=-2))
    X_true_inv = sek3_make(np.swapaxes(truth.R, -1, -2),
                           -np.einsum("nji,nkj->nki", truth.R, np.stack([truth.v, truth.p], axis=-2)))
    return sek3_log(X_est @ X_true_inv)


def nees(xi: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(N,) xi^T P^-1 xi."""
    return np.einsum("ni,ni->n", xi, np.linalg.solve(P, xi[..., None])[..., 0])


def chi2_quantile(prob, dof: int):
    """The chi-square distribution's quantile: scipy.stats.chi2.ppf(prob, dof) for prob in (0, 1), as scipy computes
    it, without importing scipy.stats (a second at every command's start)."""
    return 2.0 * gammaincinv(dof / 2, prob)


def chi2_band(dof: int, n_runs: int = 1, prob: float = 0.95) -> tuple[float, float]:
    """Two-sided band of the average NEES over n_runs independent runs."""
    lo, hi = chi2_quantile(np.array([(1 - prob) / 2, (1 + prob) / 2]), dof * n_runs)
    return lo / n_runs, hi / n_runs


def nees_from_std(err: TrajectoryErrors, est: Estimate) -> np.ndarray | None:
    """Diagonal NEES of (dtheta, dv) from the std columns (position drift is excluded), 6 DOF."""
    if not est.std or not all(k in est.std for k in ("rx", "ry", "rz", "vx", "vy", "vz")):
        return None
    s = np.stack([est.std[k] for k in ("rx", "ry", "rz", "vx", "vy", "vz")], axis=1)
    e = np.hstack([err.rotvec_world, err.dv])
    with np.errstate(divide="ignore", invalid="ignore"):      # a zero std: an infinite NEES, said as such
        return np.sum((e / s) ** 2, axis=1)


SUMMARY_LABELS = {                          # Summary field -> its row label in the tables; {when}: the settling
    "rmse_v_m_s": "velocity RMSE {when} [m/s]",
    "rmse_tilt_deg": "tilt RMSE {when} [deg]",
    "rmse_roll_deg": "roll RMSE {when}, world-frame error [deg]",
    "rmse_pitch_deg": "pitch RMSE {when}, world-frame error [deg]",
    "rmse_yaw_deg": "heading RMSE {when} [deg]",
    "rmse_v_all_m_s": "velocity RMSE, whole log [m/s]",
    "rmse_yaw_all_deg": "heading RMSE, whole log [deg]",
    "final_yaw_error_deg": "final heading error [deg]",
    "final_position_drift_m": "final position error [m]",
    "final_height_error_m": "final height error [m]",
    "convergence_yaw_s": "heading converged (< 2 deg) after [s]",
}


def summary_rows(keys_and_formats, when: str = "after settling") -> list[tuple[str, str, str]]:
    """(label, Summary field, format) rows of the tables (demo, study, report) from (field, format) pairs."""
    return [(SUMMARY_LABELS[k].format(when=when), k, fmt) for k, fmt in keys_and_formats]


@dataclass
class Summary:
    """The figures `evaluate` prints (degrees, m/s, m, s)."""

    duration_s: float
    settle_s: float
    rmse_v_m_s: float
    rmse_tilt_deg: float                   # the angle between the true and estimated gravity directions
    rmse_roll_deg: float                   # roll, pitch: of the world-frame error R_est R_true^T
    rmse_pitch_deg: float
    rmse_yaw_deg: float                    # the heading error: R_est R_true^T's rotation about the vertical
    rmse_v_all_m_s: float
    rmse_yaw_all_deg: float
    final_yaw_error_deg: float
    final_position_drift_m: float
    final_height_error_m: float            # the final position error along the world's vertical (signed: + above)
    convergence_v_s: float
    convergence_roll_pitch_s: float
    convergence_yaw_s: float
    mean_nees_6dof: float | None           # from the std columns (diagonal), after settling
    nees_within_95_fraction: float | None  # share of samples with NEES <= chi2_6(0.95) = 12.59
    alignment: str = "position"            # how the estimate's world was aligned (alignment.Alignment.describe)

    def as_dict(self) -> dict:
        return asdict(self)


def summarize(err: TrajectoryErrors, settle_s: float = 5.0, tol_v_m_s: float = 0.1, tol_rp_deg: float = 1.0,
              tol_yaw_deg: float = 2.0, nees_values: np.ndarray | None = None) -> Summary:
    t = err.t
    after = t >= t[0] + settle_s
    if not after.any():
        raise SettingError("settle_s", f"{settle_s} s is longer than the estimate ({t[-1] - t[0]:.2f} s)")
    dv = np.linalg.norm(err.dv, axis=1)
    rpy = np.degrees(err.rpy)
    rp = np.degrees(err.tilt) if err.tilt is not None else np.max(np.abs(rpy[:, :2]), axis=1)
    return Summary(
        duration_s=float(t[-1] - t[0]), settle_s=settle_s,
        rmse_v_m_s=float(rmse(dv[after])), rmse_tilt_deg=float(rmse(rp[after])), rmse_roll_deg=float(rmse(rpy[after, 0])),
        rmse_pitch_deg=float(rmse(rpy[after, 1])), rmse_yaw_deg=float(rmse(rpy[after, 2])),
        rmse_v_all_m_s=float(rmse(dv)), rmse_yaw_all_deg=float(rmse(rpy[:, 2])),
        final_yaw_error_deg=float(rpy[-1, 2]), final_position_drift_m=float(np.linalg.norm(err.dp_drift[-1])),
        final_height_error_m=float(err.dp_drift[-1][2]),
        convergence_v_s=convergence_time(t, dv, tol_v_m_s) - t[0],
        convergence_roll_pitch_s=convergence_time(t, rp, tol_rp_deg) - t[0],
        convergence_yaw_s=convergence_time(t, np.abs(rpy[:, 2]), tol_yaw_deg) - t[0],
        mean_nees_6dof=None if nees_values is None else float(np.mean(nees_values[after])),
        nees_within_95_fraction=None if nees_values is None else
        float(np.mean(nees_values[after] <= chi2_quantile(0.95, 6))),
        alignment="position" if err.alignment is None else err.alignment.describe(),
    )


def associate(t_est: np.ndarray, t_ref: np.ndarray, max_dt_s: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i_est, i_ref): each estimate with the nearest reference stamp within max_dt_s
    (evo's `associate_trajectories` rule, its default 0.01 s)."""
    j = np.clip(np.searchsorted(t_ref, t_est), 1, len(t_ref) - 1)
    j = np.where(np.abs(t_ref[j - 1] - t_est) <= np.abs(t_ref[j] - t_est), j - 1, j)
    ok = np.abs(t_ref[j] - t_est) <= max_dt_s
    return np.flatnonzero(ok), j[ok]


def ate_rmse(p_est: np.ndarray, p_ref: np.ndarray) -> float:
    """Absolute trajectory error: RMSE of the translation, no alignment (evo_ape's default)."""
    return float(rmse(np.linalg.norm(p_est - p_ref, axis=1)))


def rpe_rmse(R_est, p_est, R_ref, p_ref, delta: int = 1) -> float:
    """Relative pose error, translation part, between poses `delta` apart (evo_rpe's default:
    E = (Q_i^-1 Q_i+d)^-1 (P_i^-1 P_i+d), RMSE of |t(E)|)."""
    def rel(R, p):
        Rt = np.swapaxes(R[:-delta], -1, -2)
        return Rt @ R[delta:], np.einsum("nij,nj->ni", Rt, p[delta:] - p[:-delta])
    Rq, tq = rel(R_ref, p_ref)
    Rp, tp = rel(R_est, p_est)
    t_err = np.einsum("nji,nj->ni", Rq, tp - tq)       # translation of (Q^-1 Q')^-1 (P^-1 P')
    return float(rmse(np.linalg.norm(t_err, axis=1)))


def trajectory_metrics(est: Estimate, gt: GroundTruth, max_dt_s: float = 0.01, align: Alignment | None = None) -> dict:
    """ATE and RPE (translation, m) of an estimate against groundtruth.csv, evo's defaults; the ATE after
    `align` (the estimate's world aligned as for the other errors; evo_ape's -a is align "se3")."""
    i, j = associate(est.t, gt.t, max_dt_s)
    if len(i) < 2:
        raise DrsError(f"no estimate within {max_dt_s} s of a ground-truth stamp: cannot compute ATE/RPE")
    R_ref = quat_wxyz_to_rotation(gt.quat_world_base_wxyz[j])
    R_e, p_e = est.R_world_base[i], est.p_world_base[i]
    if align is not None:
        R_e, _, p_e = align.apply(R_e, np.zeros_like(p_e), p_e)
    return {"ate_m": ate_rmse(p_e, gt.p_world_base[j]),
            "rpe_m": rpe_rmse(R_e, p_e, R_ref, gt.p_world_base[j]),
            "pairs": int(len(i))}


def tilt_errors(R_est: np.ndarray, R_true: np.ndarray) -> np.ndarray:
    """(N,) the angle (rad) between the estimated and true gravity directions seen from the base (the
    world's z in the base frame): independent of the heading and of how the IMU is mounted."""
    up_e, up_t = R_est[..., 2, :], R_true[..., 2, :]
    return np.arccos(np.clip(np.sum(up_e * up_t, axis=-1), -1.0, 1.0))


def first_pose_aligned_errors(R_est: np.ndarray, p_est: np.ndarray, R_true: np.ndarray,
                              p_true: np.ndarray) -> np.ndarray:
    """(N,) position errors (m) after turning the estimate's world about the vertical and shifting it so that
    its first pose matches the truth's in yaw and position (an estimator's own world on a static floor)."""
    a = first_pose_alignment(R_est, p_est, R_true, p_true)
    return np.linalg.norm(p_est @ a.R_truth_est.T + a.t_truth_est - p_true, axis=1)


def umeyama_ate(p_est: np.ndarray, p_true: np.ndarray) -> float:
    """RMSE (m) of the positions after the least-squares rigid (SE(3), no scale) alignment of the estimate."""
    a = se3_alignment(p_est, p_true)
    return float(rmse(np.linalg.norm(p_est @ a.R_truth_est.T + a.t_truth_est - p_true, axis=1)))


def static_floor_scores(est: Estimate, gt: GroundTruth) -> dict:
    """A walk on a static floor scored where the estimator's world is its own (yaw and position unobservable):
    tilt RMSE (deg), the final and largest position error after aligning the first pose in yaw and position
    (m), and the SE(3)-aligned ATE (m), over the ground truth's samples inside the estimate's span."""
    t = gt.t[(gt.t >= est.t[0]) & (gt.t <= est.t[-1])]
    if len(t) < 2:
        raise DrsError("groundtruth.csv has fewer than two samples inside the estimate's span")
    truth = groundtruth_at(gt, t)
    R_e, (p_e,) = interpolate_pose(est.t, est.R_world_base, (est.p_world_base,), t)
    drift = first_pose_aligned_errors(R_e, p_e, truth.R, truth.p)
    return {"tilt_rmse_deg": float(np.degrees(rmse(tilt_errors(R_e, truth.R)))), "final_error_m": float(drift[-1]),
            "max_error_m": float(drift.max()), "ate_se3_m": umeyama_ate(p_e, truth.p), "samples": int(len(t))}


def scoring_case(log, est: Estimate, truth: GroundTruth, estimate_csv=None, relative: bool = False,
                 align: str = "auto") -> tuple[Estimate, GroundTruth, str, list[str]]:
    """(estimate, truth, alignment kind, notes) as `evaluate` and `report` score an estimate of `log`: its rows
    inside the truth's span (truth_overlap), the truth's velocity checked (reference_velocity), and with align
    "auto" the alignment of what the log leaves unobservable (alignment.default_alignment; the start from the
    estimate's sidecar at estimate_csv; a relative estimate: none)."""
    from .alignment import default_alignment
    notes = []
    est, left_out = truth_overlap(est, truth)
    truth, smoothed = reference_velocity(truth)
    notes += [n for n in (left_out, smoothed) if n]
    if align == "auto":
        from .provenance import estimate_start
        start = estimate_start(estimate_csv) if estimate_csv is not None else None
        if relative:
            align, why = "none", "a relative estimate (its frame is the truth's sole)"
        else:
            align, why = default_alignment(log, bool(start) and start.startswith("groundtruth"))
            if start is None:
                why += " (no sidecar: the start taken as the command line's)"
        notes.append(f"the estimate's world aligned to the truth's by '{align}': {why}")
    return est, truth, align, notes
