"""Aligning an estimator's world to the ground truth's before scoring (evo's `-a`, and the first pose).

An estimator started without the truth has a world of its own where the log leaves heading and
position unobservable (a static or translating floor): its yaw and position at the start are the
command line's (0, 0), the motion-capture frame is turned and shifted. Scoring that offset as
error says nothing about the estimator. Three alignments, applied to R, v and p alike:

- "none": the estimate as it is (started from the truth, or the log observes heading and position:
  a rotating surface with known motion and no foot_velocity.csv, camera base poses);
- "position": shifted so that its position at the alignment time is the truth's (a surface that tilts
  makes the heading observable, the position stays the estimator's own);
- "first": turned about the world's vertical and shifted so that its pose at the alignment time
  matches the truth's in yaw and position (score_real.py's "first pose": a static or flat floor);
- "se3": the least-squares rigid motion of its positions onto the truth's (Umeyama, no scale: evo_ape -a).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import SettingError
from .lie import so3_exp

KINDS = ("none", "position", "first", "se3")


@dataclass(frozen=True)
class Alignment:
    """x_truth_world = R_truth_est x_est_world + t_truth_est (m), by kind; at_s: the pose aligned ("first")."""

    kind: str
    R_truth_est: np.ndarray
    t_truth_est: np.ndarray
    at_s: float | None = None

    def apply(self, R: np.ndarray, v: np.ndarray, p: np.ndarray):
        """(R, v, p) of an estimate in the truth's world."""
        return self.R_truth_est @ R, v @ self.R_truth_est.T, p @ self.R_truth_est.T + self.t_truth_est

    def describe(self) -> str:
        if self.kind == "none":
            return "none"
        yaw = np.degrees(np.arctan2(self.R_truth_est[1, 0], self.R_truth_est[0, 0]))
        at = f" at t = {self.at_s:.2f} s" if self.at_s is not None else ""
        return f"{self.kind}{at} (turned {yaw:+.1f} deg about the vertical, shifted {np.linalg.norm(self.t_truth_est):.3f} m)"


def yaw_of(R: np.ndarray) -> np.ndarray:
    """The heading (rad) of rotations (..., 3, 3): the angle of the body x axis about the world's vertical."""
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def first_pose_alignment(R_est: np.ndarray, p_est: np.ndarray, R_true: np.ndarray, p_true: np.ndarray,
                         k: int = 0, at_s: float | None = None) -> Alignment:
    """The turn about the vertical and the shift that put the estimate's pose k on the truth's (yaw, position)."""
    Rz = so3_exp(np.array([0.0, 0.0, float(yaw_of(R_true[k]) - yaw_of(R_est[k]))]))
    return Alignment("first", Rz, p_true[k] - Rz @ p_est[k], at_s)


def se3_alignment(p_est: np.ndarray, p_true: np.ndarray) -> Alignment:
    """Umeyama's least-squares rotation and translation (no scale) of p_est onto p_true."""
    if len(p_est) < 3:
        raise SettingError("align", "fewer than three poses to fit", "se3")
    mu_e, mu_t = p_est.mean(axis=0), p_true.mean(axis=0)
    U, _, Vt = np.linalg.svd((p_est - mu_e).T @ (p_true - mu_t))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return Alignment("se3", R, mu_t - R @ mu_e)


def alignment(kind: str, R_est, p_est, R_true, p_true, t: np.ndarray, at_s: float = 0.0) -> Alignment:
    """The alignment of one kind (KINDS) of an estimate sampled at the truth's times t."""
    if kind == "none":
        return Alignment("none", np.eye(3), np.zeros(3))
    if kind in ("first", "position"):
        k = int(np.clip(np.searchsorted(t, t[0] + at_s), 0, len(t) - 1))
        if kind == "position":
            return Alignment("position", np.eye(3), p_true[k] - p_est[k], float(t[k]))
        return first_pose_alignment(R_est, p_est, R_true, p_true, k, float(t[k]))
    if kind == "se3":
        return se3_alignment(p_est, p_true)
    raise SettingError("align", value=kind, message=f"one of {', '.join(KINDS)}")


def default_alignment(log, started_from_truth: bool) -> tuple[str, str]:
    """(kind, why) for an estimate of `log`: what the estimator could not observe is aligned, nothing else."""
    from .inekf.config import FilterConfig, position_is_observed, surface_rotates
    if started_from_truth:
        return "none", "the estimate started from the ground truth"
    if position_is_observed(log, FilterConfig()):
        return "none", ("the log observes heading and position (camera base poses, or a rotating surface's "
                        "known motion without foot_velocity.csv)")
    if surface_rotates(log):                  # the heading is then observable
        return "position", "the rotating surface makes the heading observable, not the position"
    return "first", "heading and position are the estimator's own on this log (a floor that does not turn)"
