"""A still start: the first seconds of a log in which the robot stands still on its surface, and the IMU
biases they tell.

Most recorded logs begin with the robot standing (the iCub walk of data/icub-walk-1m: 5.5 s in
double support). Still means still relative to the surface: the contact flags do not change, the
joints stay within `joint_tol_rad` of their first reading (feet.csv: the soles within 1 cm) and the
gyroscope reads the surface's rotation plus its bias, w_b = R_bs w_S + b_g (w_S the surface's angular
velocity in its own frame from surface.csv; R_bs constant while standing). On a static surface the
gyro bias is the mean reading; on a rotating one R_bs and b_g are fitted together (Kabsch on the
centred rates) when the surface turns about two axes enough to tell R_bs, else the start is not used.
On a static surface the accelerometer's bias along gravity is |mean specific force| - |g|; the other
two components cannot be told from tilt and keep the default prior.

The std of each bias is the mean's (the stream's noise floor over sqrt(N)) with the bias random walk
over the still period added, floored at GYRO_BIAS_FLOOR / ACCEL_BIAS_FLOOR (unmodelled vibration and
temperature drift of a real IMU).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .lie import quat_wxyz_to_rotation
from .streams import WalkingLog

MIN_DURATION_S = 1.0          # a shorter still start tells too little
MARGIN_S = 0.25               # dropped before the first motion (a weight shift starts before lift-off)
JOINT_TOL_RAD = 0.02          # a joint further than this from its first reading: moving
FEET_TOL_M = 0.01             # feet.csv logs: a sole further than this from its first position
GYRO_WINDOW_S = 0.25          # the gyro's residual is checked over windows of this length
GYRO_MOVING_RAD_S = 0.05      # ... moving when its RMS (after the fit) is above this and 5 noise floors
GYRO_BIAS_FLOOR = 2e-4        # rad/s
ACCEL_BIAS_FLOOR = 0.01       # m/s^2
STATIC_SURFACE_RAD_S = 1e-3   # surface.csv's RMS angular rate below which the surface is static
STATIC_SURFACE_M_S = 1e-3     # ... and its RMS speed


@dataclass(frozen=True)
class StillStart:
    """The still period [t0, t1] (s) and the biases it tells (IMU frame)."""

    t0: float
    t1: float
    ended_by: str                  # what ended it: "contact change", "joint motion", "gyro", "end of log"
    gyro_bias: np.ndarray          # (3,) rad/s
    gyro_bias_std: np.ndarray      # (3,)
    accel_bias: np.ndarray         # (3,) m/s^2, along gravity (zero on a moving surface)
    accel_bias_cov: np.ndarray     # (3, 3) with the default prior across gravity
    n_imu: int
    accel_bias_along_gravity: float = 0.0   # m/s^2: |mean specific force| - |g| (static surface), else 0

    def note(self) -> str:
        g = ", ".join(f"{x:+.4f}" for x in self.gyro_bias)
        return (f"still start {self.t0:.2f}-{self.t1:.2f} s ({self.n_imu} IMU samples, ended by {self.ended_by}): "
                f"gyro bias [{g}] rad/s (std {float(np.max(self.gyro_bias_std)):.1e}), accelerometer bias along "
                f"gravity {self.accel_bias_along_gravity:+.3f} m/s^2")


def find_still_start(log: WalkingLog, gyro_bias_walk: float, accel_bias_walk: float,
                     accel_prior_std: float) -> tuple[StillStart | None, str]:
    """(the still start, or None, and what was found in words). gyro_bias_walk / accel_bias_walk: the
    bias random walks (rad/s/sqrt(Hz), m/s^2/sqrt(Hz)); accel_prior_std: the accelerometer bias's prior
    std across gravity (m/s^2)."""
    from .tuning import noise_floor
    imu, c = log.imu, log.contacts
    t0 = float(imu.t[0])
    if not len(c.t) or not np.any(c.in_contact[0]):
        return None, "no still start (no foot in contact at the log's start)"
    ends = {"end of log": float(imu.t[-1])}
    changed = np.flatnonzero(np.any(c.in_contact != c.in_contact[0], axis=1))
    if len(changed):
        ends["contact change"] = float(c.t[changed[0]])
    moved = _first_motion(log)
    if moved is not None:
        ends["joint motion"] = moved
    ended_by = min(ends, key=ends.get)
    t1 = ends[ended_by] - (0.0 if ended_by == "end of log" else MARGIN_S)
    if t1 - t0 < MIN_DURATION_S:
        return None, (f"no still start (the robot moves at {ends[ended_by]:.2f} s, {ended_by}: less than "
                      f"{MIN_DURATION_S:g} s still)")
    w_S = _surface_rate(log, imu.t)
    static = _static_surface(log)
    sigma_g = noise_floor(imu.gyro_base)
    for _ in range(2):           # fit, then cut at the first window the fit does not explain, refit
        k = (imu.t >= t0) & (imu.t <= t1)
        fit = _gyro_fit(imu.gyro_base[k], w_S[k], static, sigma_g)
        if fit is None:
            return None, ("no still start used (the surface turns during it, but not about two axes enough to "
                          "tell the IMU's mounting from its bias)")
        R_bs, b_g = fit
        res = imu.gyro_base - w_S @ R_bs.T - b_g
        moving = _first_moving_window(imu.t, res, t0, t1, sigma_g)
        if moving is None:
            break
        if moving - MARGIN_S - t0 < MIN_DURATION_S:
            return None, f"no still start (the gyroscope shows motion at {moving:.2f} s)"
        t1, ended_by = moving - MARGIN_S, "gyro"
    k = (imu.t >= t0) & (imu.t <= t1)
    n, span = int(k.sum()), t1 - t0
    std_g = max(math.sqrt(sigma_g ** 2 / n + gyro_bias_walk ** 2 * span), GYRO_BIAS_FLOOR)
    accel_cov = np.eye(3) * accel_prior_std ** 2
    b_a, along = np.zeros(3), 0.0
    if static:
        f = imu.accel_base[k].mean(axis=0)
        u = f / np.linalg.norm(f)
        along = float(np.linalg.norm(f) - np.linalg.norm(log.metadata.gravity))
        b_a = along * u
        sigma_a = noise_floor(imu.accel_base)
        std_a = max(math.sqrt(sigma_a ** 2 / n + accel_bias_walk ** 2 * span), ACCEL_BIAS_FLOOR)
        accel_cov = np.outer(u, u) * std_a ** 2 + (np.eye(3) - np.outer(u, u)) * accel_prior_std ** 2
    still = StillStart(t0, t1, ended_by, b_g, np.full(3, std_g), b_a, accel_cov, n, along)
    return still, still.note()


def _first_motion(log: WalkingLog) -> float | None:
    """The first time a joint (feet.csv: a sole) is further than its tolerance from its first reading."""
    if log.joints is not None:
        q = log.joints.q
        chain = [k for k, name in enumerate(log.joints.names) if name not in log.joints.fixed_at_zero]
        if not len(q):
            return None
        dev, t, tol = np.abs(q[:, chain] - q[0, chain]).max(axis=1), log.joints.t, JOINT_TOL_RAD
    elif log.feet is not None:
        p = log.feet.p_base_sole
        step = np.linalg.norm(p - p[0], axis=-1)
        dev = np.where(np.isnan(step).all(axis=1), np.nan, np.nanmax(np.nan_to_num(step, nan=-1.0), axis=1))
        t, tol = log.feet.t, FEET_TOL_M
    else:
        return None
    far = np.flatnonzero(~(dev <= tol))         # NaN (a foot without kinematics) counts as moving
    return float(t[far[0]]) if len(far) else None


def _surface_rate(log: WalkingLog, t: np.ndarray) -> np.ndarray:
    """(N, 3) the surface's angular velocity in its own frame at times t (held between surface.csv rows)."""
    s = log.surface
    if s is None or not len(s.t):
        return np.zeros((len(t), 3))
    i = np.clip(np.searchsorted(s.t, t, side="right") - 1, 0, len(s.t) - 1)
    R = quat_wxyz_to_rotation(s.quat_world_surface_wxyz)
    return np.einsum("nji,nj->ni", R[i], s.w_world_surface[i])


def _static_surface(log: WalkingLog) -> bool:
    s = log.surface
    if s is None or not len(s.t):
        return True
    rms = lambda x: float(np.sqrt(np.mean(np.sum(x * x, axis=1))))     # noqa: E731
    return rms(s.w_world_surface) < STATIC_SURFACE_RAD_S and rms(s.v_world_surface) < STATIC_SURFACE_M_S


def _gyro_fit(gyro: np.ndarray, w_S: np.ndarray, static: bool, sigma_g: float):
    """(R_bs, b_g) of gyro = R_bs w_S + b_g over a still period, or None when the surface turns but R_bs
    cannot be told (its centred RMS rate about the second axis below 1 mrad/s or 5 noise floors of the mean)."""
    if static:
        return np.eye(3), gyro.mean(axis=0)
    wc, gc = w_S - w_S.mean(axis=0), gyro - gyro.mean(axis=0)
    s = np.linalg.svd(wc / math.sqrt(len(wc)), compute_uv=False)
    if s[1] < max(1e-3, 5 * sigma_g / math.sqrt(len(wc))):
        return None
    U, _, Vt = np.linalg.svd(gc.T @ wc)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R_bs = U @ D @ Vt
    return R_bs, gyro.mean(axis=0) - R_bs @ w_S.mean(axis=0)


def _first_moving_window(t: np.ndarray, res: np.ndarray, t0: float, t1: float, sigma_g: float) -> float | None:
    """The start of the first GYRO_WINDOW_S window in [t0, t1] whose residual RMS shows motion, or None."""
    threshold = max(GYRO_MOVING_RAD_S, 5 * sigma_g * math.sqrt(3))
    for a in np.arange(t0, t1, GYRO_WINDOW_S):
        k = (t >= a) & (t < min(a + GYRO_WINDOW_S, t1))
        if k.sum() >= 3 and math.sqrt(float(np.mean(np.sum(res[k] ** 2, axis=1)))) > threshold:
            return float(a)
    return None
