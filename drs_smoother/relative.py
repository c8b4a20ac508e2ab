"""Estimation relative to a surface nobody measures, from foot-mounted IMUs (docs/model.md,
"Relative to the surface").

The state is the base's pose and velocity in a frame S' fixed to the surface (R, v, p of the
base, d the contact point: fixed in S' while the foot stands). In S' the stance foot's IMU
(fixed to the surface) removes the surface's unknown motion: with w_f, f_f the foot IMU's
gyro and specific force, (R_bF, p_bF) its pose in the base frame from the kinematics, the base
IMU's w_b, f_b, and w = R_bF w_f, alpha = R_bF dw_f/dt (the surface's rates in the base frame),

    dR/dt = R (w_b - w)^                                          (exact)
    dv/dt = R [f_b - R_bF f_f + alpha x p_bF + w x (w x p_bF) + 2 w x (w_rel x p_bF + dp_bF/dt)]

gravity and the surface's own acceleration cancel in the difference of the two specific
forces, the Euler and centripetal terms act on the lever arm p_bF between the two IMUs, and the
Coriolis term uses the base's velocity relative to the surface from the kinematics,
R^T v = -(w_rel x p_bF + dp_bF/dt). So the relative state follows an IMU-driven model without
gravity on a stationary floor: `relative_log` writes the log in that form (a virtual base IMU of
those two inputs, gravity 0, a stationary surface whose normal is S's z axis), and Gao & Gu's
filter and the smoothers run on it unchanged (the leg kinematics, the sole-normal measurement
against the surface normal e3, the support switch). S' is the surface frame turned about its
normal to the first support sole's heading and moved to its point at the start: position and
heading in S' are a gauge, unobservable (the relative observability test), while the velocity
relative to the surface and the tilt relative to it are observable. On a treadmill S' moves with the
belt (the frame the stance foot is fixed in).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .errors import DrsError, SettingError
from .inekf.config import FilterConfig, InitialState
from .inekf.inputs import belt_velocity_surface, interp_columns
from .streams import ImuStream, SurfaceStream, WalkingLog

SMOOTHING_S = 0.15        # window of the derivatives of the foot gyro and of the foot IMU's position


@dataclass(frozen=True)
class RelativeFrame:
    """Where S' is: the surface frame turned to the heading of the support sole at t0 and moved to its
    point (as the first kinematics sample sees them)."""

    foot: str
    t0: float

    def as_dict(self) -> dict:
        return {"frame": "surface-relative", "foot": self.foot, "t0": self.t0}


def _derivative(t: np.ndarray, x: np.ndarray, window_s: float) -> np.ndarray:
    """Centred local-linear slope of x (N, ...) over +-window_s/2 (Savitzky-Golay, order 1, by time)."""
    half = window_s / 2
    c = np.cumsum(np.concatenate([np.zeros((1,) + x.shape[1:]), x]), axis=0)
    ct = np.cumsum(np.concatenate([[0.0], t]))
    ctt = np.cumsum(np.concatenate([[0.0], t * t]))
    tx = t.reshape((-1,) + (1,) * (x.ndim - 1)) * x
    ctx = np.cumsum(np.concatenate([np.zeros((1,) + x.shape[1:]), tx]), axis=0)
    lo = np.searchsorted(t, t - half, side="left")
    hi = np.searchsorted(t, t + half, side="right")
    n = (hi - lo).astype(float)
    St, Stt = ct[hi] - ct[lo], ctt[hi] - ctt[lo]
    Sx, Stx = c[hi] - c[lo], ctx[hi] - ctx[lo]
    den = n * Stt - St * St
    shape = (-1,) + (1,) * (x.ndim - 1)
    slope = (n.reshape(shape) * Stx - St.reshape(shape) * Sx) / np.where(den > 0, den, np.inf).reshape(shape)
    return slope


def _foot_imu_kinematics(log: WalkingLog):
    """(R_bF (J, F, 3, 3), p_bF (J, F, 3)) of each foot IMU frame in the base frame at the joints' samples."""
    robot = log.robot_model()
    frames = log.metadata.robot.foot_imus.frames
    J, F = len(log.joints.t), len(log.foot_names)
    R, p = np.empty((J, F, 3, 3)), np.empty((J, F, 3))
    for j, q in enumerate(log.joints.q):
        for f, foot in enumerate(log.foot_names):
            R[j, f], p[j, f] = robot.frame_pose_in_imu(frames[foot], q)
    return R, p


def _interp_finite(t: np.ndarray, tp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """interp_columns over the finite rows of fp only (0 where there are none)."""
    ok = np.isfinite(fp).all(axis=1)
    if ok.sum() < 2:
        return np.zeros((len(t), fp.shape[1]))
    return interp_columns(t, tp[ok], fp[ok])


def _rotations_at(t: np.ndarray, tp: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rotations R (N, 3, 3) at tp interpolated at t (componentwise, re-orthonormalised)."""
    M = interp_columns(t, tp, R.reshape(len(tp), 9)).reshape(len(t), 3, 3)
    U, _, Vt = np.linalg.svd(M)
    return U @ Vt


def stance_intervals(log: WalkingLog) -> list[list[tuple[float, float]]]:
    """Per foot, its contact intervals [touchdown, lift-off) from contacts.csv's flags (the last one
    open to the log's end)."""
    t, flags = log.contacts.t, log.contacts.in_contact
    out = []
    for f in range(flags.shape[1]):
        x = flags[:, f].astype(int)
        starts = list(t[1:][np.diff(x) == 1]) + ([t[0]] if x[0] else [])
        ends = list(t[1:][np.diff(x) == -1])
        starts.sort()
        spans = []
        for a in starts:
            later = [b for b in ends if b > a]
            spans.append((float(a), float(later[0]) if later else np.inf))
        out.append(spans)
    return out


def reference_feet(log: WalkingLog, intervals=None) -> np.ndarray:
    """(N,) the foot whose IMU stands for the surface at each base IMU sample: of the feet whose flag
    is down, the one farthest from the ends of its contact (the log is offline: its lift-off is known),
    so that contact flags late by less than half the double support never pick a lifting foot; with no
    foot down, the last one."""
    t = log.imu.t
    intervals = stance_intervals(log) if intervals is None else intervals
    score = np.full((len(t), len(intervals)), -np.inf)
    for f, spans in enumerate(intervals):
        for a, b in spans:
            inside = (t >= a) & (t < b)
            # (on a tie, half-way through a double support, the foot that came down last)
            score[inside, f] = np.minimum(t[inside] - a, b - t[inside]) - 1e-6 * (t[inside] - a)
    foot = np.argmax(score, axis=1)
    none = ~np.isfinite(score.max(axis=1))
    for i in np.flatnonzero(none):
        foot[i] = foot[i - 1] if i > 0 else 0
    return foot


def _segment_derivative(t: np.ndarray, x: np.ndarray, spans: list[tuple[float, float]]) -> np.ndarray:
    """_derivative within each contact span separately (one-sided at its ends: a window never reaches
    across a touchdown or a lift-off), NaN outside the spans."""
    out = np.full(x.shape, np.nan)
    for a, b in spans:
        sel = (t >= a) & (t < b)
        if sel.sum() >= 2:
            out[sel] = _derivative(t[sel], x[sel], SMOOTHING_S)
    return out


def relative_inputs(log: WalkingLog) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(w_rel (N, 3), a_rel (N, 3), support foot (N,)) of the virtual base IMU at the base IMU's samples
    (module docstring); the reference foot of reference_feet."""
    if log.foot_imu is None:
        raise SettingError("variant", value="relative", message="the log has no foot_imu.csv (an IMU on each foot)")
    if log.joints is None or log.metadata.robot is None:
        raise SettingError("variant", value="relative", message="needs joints.csv and the URDF (the foot IMUs' poses on the feet)")
    t = log.imu.t
    fi = log.foot_imu
    if fi.t[0] > t[0] + 0.05 or fi.t[-1] < t[-1] - 0.05:
        raise DrsError(f"foot_imu.csv: covers {fi.t[0]:.3f}-{fi.t[-1]:.3f} s, the IMU {t[0]:.3f}-{t[-1]:.3f} s "
                       "(the relative estimator needs the stance foot's IMU all along)")
    R_bF_j, p_bF_j = _foot_imu_kinematics(log)
    tj = log.joints.t
    intervals = stance_intervals(log)
    foot = reference_feet(log, intervals)
    F = len(log.foot_names)
    w_rel, a_rel = np.empty((len(t), 3)), np.empty((len(t), 3))
    for f in range(F):
        sel = foot == f
        if not sel.any():
            continue
        w_f = interp_columns(t, fi.t, fi.gyro[:, f])
        f_f = interp_columns(t, fi.t, fi.accel[:, f])
        dw_f = _interp_finite(t, fi.t, _segment_derivative(fi.t, fi.gyro[:, f], intervals[f]))
        R_bF = _rotations_at(t, tj, R_bF_j[:, f])
        p_bF = interp_columns(t, tj, p_bF_j[:, f])
        dp_bF = _interp_finite(t, tj, _segment_derivative(tj, p_bF_j[:, f], intervals[f]))
        w = np.einsum("nij,nj->ni", R_bF, w_f)
        alpha = np.einsum("nij,nj->ni", R_bF, dw_f)
        wr = log.imu.gyro_base - w
        a = (log.imu.accel_base - np.einsum("nij,nj->ni", R_bF, f_f) + np.cross(alpha, p_bF)
             + np.cross(w, np.cross(w, p_bF)) + 2 * np.cross(w, np.cross(wr, p_bF) + dp_bF))
        w_rel[sel], a_rel[sel] = wr[sel], a[sel]
    return w_rel, a_rel, foot


def relative_accel_density(log: WalkingLog) -> float:
    """White-noise density (m/s^2/sqrt(Hz)) of the virtual accelerometer: the base's and the foot's, and
    the encoders' through R_bF(q) on the foot's specific force (|g| per radian, per kinematics sample).
    The foot gyro's noise through its smoothed derivative on the lever arm (std s_g sqrt(12 / W^3)
    |p_bF|, about 0.2 m/s^2) is left out: a derivative has no gain at low frequency, so it integrates to
    a bounded velocity error (the ANEES test shows the velocity consistent without it)."""
    noise, fi = log.metadata.noise, log.metadata.robot.foot_imus
    rate = 1.0 / float(np.median(np.diff(log.joints.t))) if len(log.joints.t) > 1 else 500.0
    encoders = noise.get("encoder", 0.0087) * np.sqrt(3.0) * 9.81 / np.sqrt(rate)
    return float(np.sqrt(noise.get("accel", 0.04) ** 2 + fi.accel ** 2 + encoders ** 2))


def relative_log(log: WalkingLog) -> tuple[WalkingLog, RelativeFrame]:
    """The log in the relative form (module docstring), and where its frame S' is."""
    w_rel, a_rel, foot = relative_inputs(log)
    t = log.imu.t
    fi = log.metadata.robot.foot_imus
    noise = dict(log.metadata.noise)
    noise["gyro"] = float(np.hypot(noise.get("gyro", 0.002), fi.gyro))
    noise["accel"] = relative_accel_density(log)
    for key in ("foot_velocity", "surface_orientation"):
        noise.pop(key, None)
    extra = {**log.metadata.extra, "relative": {"foot": log.foot_names[int(foot[0])], "t0": float(t[0])}}
    extra.pop("belt_velocity_surface", None)       # S' moves with the belt: the stance foot is fixed in it
    meta = replace(log.metadata, gravity=np.zeros(3), noise=noise, camera=None, markers=None, extra=extra)
    ends = np.array([min(t[0], log.contacts.t[0]), max(t[-1], log.contacts.t[-1])])
    still = SurfaceStream(ends, np.zeros((2, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)), np.zeros((2, 3)),
                          np.zeros((2, 3)))
    rel = replace(log, metadata=meta, imu=ImuStream(t, w_rel, a_rel), surface=still, foot_velocity=None,
                  frames=None, aruco=None, camera_pose=None, foot_imu=None, groundtruth=None,
                  groundtruth_feet=None)
    return rel, RelativeFrame(log.foot_names[int(foot[0])], float(t[0]))


def first_joints_sample(log: WalkingLog) -> int:
    """The joints sample S' is defined by: the first at or after the first IMU sample (the filter's first
    kinematics)."""
    return min(int(np.searchsorted(log.joints.t, log.imu.t[0], side="left")), len(log.joints.t) - 1)


def relative_initial_state(rel: WalkingLog, config: FilterConfig, with_bias: bool) -> InitialState:
    """The start in S': the first support sole taken as flat on the surface, so R = its orientation in
    the base frame transposed (its tilt error is the encoders', std 0.03 rad, corrected by the
    sole-normal measurements), p = minus its position (the first kinematics sample), v = 0 (std
    config.init_std['v']); heading and position are S''s gauge (std 1 mrad, 1 mm)."""
    f = rel.foot_names.index(rel.metadata.extra["relative"]["foot"])
    p_b_sole, R_b_sole = rel.robot_model().sole_poses(rel.joints.q[first_joints_sample(rel)])
    R0 = R_b_sole[f].T                                   # base in the sole frame
    p0 = -R0 @ p_b_sole[f]
    # in the right-invariant error directly: a tilt error of the sole turns the base about its point
    # (S''s origin), so it moves p with no xi_p
    s = config.init_std
    diag = [0.03 ** 2] * 2 + [1e-3 ** 2] + [s["v"] ** 2] * 3 + [1e-3 ** 2] * 3
    if with_bias:
        diag += [s["bg"] ** 2] * 3 + [s["ba"] ** 2] * 3
    return InitialState(R0[None], np.zeros((1, 3)), p0[None], np.diag(diag)[None],
                        np.zeros((1, 6)) if with_bias else None)


def truth_in_relative_frame(log: WalkingLog, frame: RelativeFrame, t: np.ndarray):
    """(R (N, 3, 3), p (N, 3), v (N, 3)) of the base in S' from the ground truth and surface.csv. S' is
    the surface frame (moving with a treadmill's belt, metadata belt_velocity_surface) turned about its
    normal to the heading of the first support sole and moved to that sole's point, both as the first
    kinematics sample saw them on the true base pose (the estimator's gauge); v = the base's velocity
    relative to it, in S'."""
    from .evaluation import groundtruth_at, interpolate_pose
    from .lie import quat_wxyz_to_rotation, so3_exp
    if log.surface is None or log.groundtruth is None:
        raise DrsError("a relative estimate: groundtruth.csv and surface.csv are needed to map the truth into its frame")
    s = log.surface
    R_ws_samples = quat_wxyz_to_rotation(s.quat_world_surface_wxyz)
    t_all = np.concatenate([[frame.t0], t])
    R_ws, (p_ws, v_ws, w_ws) = interpolate_pose(s.t, R_ws_samples, (s.p_world_surface, s.v_world_surface,
                                                                     s.w_world_surface), t_all)
    tr = groundtruth_at(log.groundtruth, t_all)
    R_sb = np.swapaxes(R_ws, -1, -2) @ tr.R
    u = belt_velocity_surface(log)                 # a treadmill's belt: S' moves with it
    p_sb = np.einsum("nji,nj->ni", R_ws, tr.p - p_ws) - u * (t_all - frame.t0)[:, None]
    v_sb = np.einsum("nji,nj->ni", R_ws, tr.v - v_ws - np.cross(w_ws, tr.p - p_ws)) - u
    f = log.foot_names.index(frame.foot)
    p_b_sole, R_b_sole = log.robot_model().sole_poses(log.joints.q[first_joints_sample(log)])
    R_s_sole = R_sb[0] @ R_b_sole[f]
    heading = float(np.arctan2(R_s_sole[1, 0], R_s_sole[0, 0]))
    Rz = so3_exp(np.array([0.0, 0.0, heading]))
    origin = p_sb[0] + R_sb[0] @ p_b_sole[f]
    return (Rz.T[None] @ R_sb[1:], np.einsum("ji,nj->ni", Rz, p_sb[1:] - origin),
            np.einsum("ji,nj->ni", Rz, v_sb[1:]))


def relative_case(log: WalkingLog, config: FilterConfig) -> tuple[WalkingLog, RelativeFrame, FilterConfig, InitialState]:
    """What `--variant relative` runs: the log in relative form, its frame, Gao & Gu's filter
    configuration on it (variant proposed: leg kinematics and sole normals) and its start."""
    from .inekf.config import estimates_bias
    rel, frame = relative_log(log)
    cfg = replace(config, variant="proposed")
    return rel, frame, cfg, relative_initial_state(rel, cfg, estimates_bias(rel.metadata, cfg))


SPAN_SLACK_S = 0.5      # a frame's t0 may lie this far outside surface.csv's samples (the streams' offsets)


def truth_stream_in_relative_frame(log: WalkingLog, frame_record: dict):
    """The log's ground truth as a logs.GroundTruth in S' (frame_record: RelativeFrame.as_dict(), as an
    estimate's sidecar keeps it), at the ground truth's own times within surface.csv's span."""
    from .lie import rotation_to_quat_wxyz
    from .streams import GroundTruth
    frame = RelativeFrame(str(frame_record["foot"]), float(frame_record["t0"]))
    if frame.foot not in log.foot_names:
        raise DrsError(f"the estimate's relative frame names foot '{frame.foot}', not in this log")
    s = log.surface
    if s is None:
        raise DrsError("surface.csv: missing: the ground truth cannot be placed in a relative estimate's frame")
    if not s.t[0] - SPAN_SLACK_S <= frame.t0 <= s.t[-1] + SPAN_SLACK_S:
        raise DrsError(f"the estimate's relative frame starts at t0 = {frame.t0:g} s, outside surface.csv's span "
                       f"({s.t[0]:.3f}-{s.t[-1]:.3f} s): it cannot be placed")
    gt = log.groundtruth
    R, p, v = truth_in_relative_frame(log, frame, gt.t)
    return GroundTruth(gt.t, p, rotation_to_quat_wxyz(R), v)
