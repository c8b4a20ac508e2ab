"""The estimate CSV of docs/formats.md and the TUM trajectory export.

Columns: t, px..pz, qw..qz (base in world), vx..vz (world velocity), then
optionally dx..dz (support contact point, world), bgx..bgz, bax..baz
(IMU biases) and standard deviations std_<column> for the position,
velocity, contact-point and bias columns. Orientation uncertainty is given as
std_rx, std_ry, std_rz: the standard deviation (rad) of the world-frame
rotation error dtheta (R_est = Exp(dtheta) R_true), since a quaternion
component has no meaningful standard deviation.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import atomic_path
from .errors import LogFormatError
from .lie import quat_wxyz_to_rotation, rotation_to_quat_wxyz
from .tables import read_numeric, check_time, write_table

BASE_COLUMNS = ["px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz"]
STD_ORDER = ["rx", "ry", "rz", "vx", "vy", "vz", "px", "py", "pz", "dx", "dy", "dz",
             "bgx", "bgy", "bgz", "bax", "bay", "baz"]


@dataclass
class Estimate:
    """One estimated trajectory (world frame); optional parts are None."""

    t: np.ndarray
    p_world_base: np.ndarray           # (N, 3)
    quat_world_base_wxyz: np.ndarray    # (N, 4)
    v_world_base: np.ndarray           # (N, 3)
    d_world: np.ndarray | None = None  # (N, 3)
    bias: np.ndarray | None = None     # (N, 6) [bg, ba]
    std: dict | None = None            # name (STD_ORDER) -> (N,) std; NaN where unknown

    @property
    def R_world_base(self) -> np.ndarray:
        return quat_wxyz_to_rotation(self.quat_world_base_wxyz)


class TrajectoryResult:
    """What the estimators' results share (FilterResult, SmootherResult, peers.PeerResult): the base's
    trajectory as arrays t, R (R_world_base), v, p (world, m/s, m) and, where the estimator has them, d
    (support contact point, world), bias [bg, ba] and std_world (STD_ORDER, at t_std or at t with NaN rows
    where no covariance was kept); TRIAL_AXIS: a leading axis of trials (the filter's M). `estimate()` is
    the one conversion to an Estimate."""

    TRIAL_AXIS = False

    def estimate(self, trial: int = 0) -> "Estimate":
        """One trial as an Estimate (std columns where the covariance was kept, held between)."""
        pick = (lambda a: None if a is None else a[trial]) if self.TRIAL_AXIS else (lambda a: a)  # noqa: E731
        std, t_std = pick(getattr(self, "std_world", None)), getattr(self, "t_std", None)
        if std is not None and t_std is None:
            have = np.isfinite(std[:, 0])
            std, t_std = std[have], self.t[have]
        bias = pick(getattr(self, "bias", None))
        if bias is not None and bias.ndim == 1:                # one constant bias (the batch smoother's)
            bias = np.broadcast_to(bias, (len(self.t), 6))
        return estimate_from_arrays(self.t, pick(self.R), pick(self.v), pick(self.p), pick(getattr(self, "d", None)),
                                    bias, std, t_std)


def estimate_from_arrays(t, R, v, p, d=None, bias=None, std_world=None, t_std=None) -> Estimate:
    """Build an Estimate from arrays; std_world (C, 12 or 18) in STD_ORDER at t_std (held to the nearest earlier)."""
    std = None
    if std_world is not None:
        idx = np.clip(np.searchsorted(t_std, t, side="right") - 1, 0, len(t_std) - 1)
        S = std_world if len(idx) == len(std_world) and (idx == np.arange(len(idx))).all() else std_world[idx]
        std = {name: S[:, k] for k, name in enumerate(STD_ORDER[: S.shape[1]])}
    return Estimate(np.asarray(t), np.asarray(p), rotation_to_quat_wxyz(R), np.asarray(v),
                    None if d is None else np.asarray(d), None if bias is None else np.asarray(bias), std)


def write_estimate_csv(est: Estimate, path: str | Path) -> Path:
    """Write the estimate CSV (repr precision)."""
    header = list(BASE_COLUMNS)
    parts = [est.p_world_base, est.quat_world_base_wxyz, est.v_world_base]
    if est.d_world is not None:
        header += ["dx", "dy", "dz"]
        parts.append(est.d_world)
    if est.bias is not None:
        header += ["bgx", "bgy", "bgz", "bax", "bay", "baz"]
        parts.append(est.bias)
    if est.std:
        for name in STD_ORDER:
            if name in est.std and (name[0] != "d" or est.d_world is not None) and \
                    (not name.startswith("b") or est.bias is not None):
                header.append(f"std_{name}")
                parts.append(est.std[name][:, None])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_table(path, header, est.t, parts)
    return path


def read_estimate_csv(path: str | Path) -> Estimate:
    """Read an estimate CSV written by any estimator of this project (or anyone following the format)."""
    path = Path(path)
    if not path.is_file():
        raise LogFormatError(f"{path}: " + ("a directory, not an estimate file" if path.is_dir() else "estimate file not found"))
    optional = ("dx", "dy", "dz", "bgx", "bgy", "bgz", "bax", "bay", "baz") + tuple(f"std_{n}" for n in STD_ORDER)
    header, t, a = read_numeric(path, BASE_COLUMNS, path.name, nan_ok=optional)
    check_time(t, path.name, strict=True)
    col = {c: a[:, i] for i, c in enumerate(header[1:])}

    def take(names):
        return np.stack([col[n] for n in names], axis=1) if all(n in col for n in names) else None

    q = take(["qw", "qx", "qy", "qz"])
    n = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(n - 1) > 1e-3)
    if len(bad):
        raise LogFormatError(f"{path.name}: row {bad[0] + 1} (line {bad[0] + 2}), column 'qw,qx,qy,qz': "
                             f"quaternion norm {n[bad[0]]:.6f} is not 1")
    std = {name: col[f"std_{name}"] for name in STD_ORDER if f"std_{name}" in col} or None
    for name, s in (std or {}).items():
        neg = np.flatnonzero(s < 0)
        if len(neg):
            raise LogFormatError(f"{path.name}: row {neg[0] + 1} (line {neg[0] + 2}), column 'std_{name}': "
                                 f"a standard deviation cannot be negative ({s[neg[0]]:g})")
    return Estimate(t, take(["px", "py", "pz"]), q / n[:, None], take(["vx", "vy", "vz"]),
                    take(["dx", "dy", "dz"]), take(["bgx", "bgy", "bgz", "bax", "bay", "baz"]), std)


def write_tum(est: Estimate, path: str | Path) -> Path:
    """TUM trajectory text: 't x y z qx qy qz qw' per line (evo reads it without conversion)."""
    q = est.quat_world_base_wxyz
    data = np.column_stack([est.t, est.p_world_base, q[:, 1], q[:, 2], q[:, 3], q[:, 0]])
    path = Path(path)
    with atomic_path(path) as tmp:
        np.savetxt(tmp, data, fmt="%.9f")
    return path
