"""The command line's `--init`: where an estimator starts, instead of roll and pitch from the
accelerometer, yaw 0, v = 0 and p = 0.

- `groundtruth[@T]`: the log's groundtruth.csv at the first IMU sample (a motion-capture start);
- `estimate:EST.csv[@T]`: an estimate's row at the first IMU sample (e.g. a previous run), with its
  std columns as the prior where it has them;
  with `@T` the run starts at T s instead (every stream from there: `log_from`);
- `yaw=DEG[,x=M,y=M,z=M]`: roll and pitch from the accelerometer, the given heading and position.

The prior is config.init_std with the given quantities' stds replaced by KNOWN_STD (or the
estimate's std columns).
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from .errors import SettingError
from .inekf.config import FilterConfig, InitialState, initial_attitude, prior_covariance
from .lie import so3_exp
from .streams import WalkingLog
from .tables import plain_number_text

KNOWN_STD = {"roll_pitch": 0.01, "yaw": 0.02, "v": 0.05, "p": 0.01}     # rad, rad, m/s, m


def _state_at(t_s: float, t: np.ndarray, R: np.ndarray, v: np.ndarray, p: np.ndarray, what: str):
    """(R, v, p) at t_s from samples (slerp-free): the latest sample at or before t_s within 0.05 s, else the
    first after it within 0.05 s (a smoother's estimate starts at the first kinematics sample, after the
    first IMU sample)."""
    i = int(np.searchsorted(t, t_s + 1e-9, side="right")) - 1
    if i < 0 or t_s - t[i] > 0.05:
        i += 1
        if i >= len(t) or t[i] - t_s > 0.05:
            raise SettingError("init", f"{what} has no sample within 0.05 s of the log's first IMU sample "
                               f"(t = {t_s:.3f} s; it starts at {t[0]:.3f} s)")
    return R[i], v[i], p[i], i


def init_input(spec: str | None) -> Path | None:
    """The file an --init SPEC reads besides the log (estimate:EST.csv[@T]), or None."""
    if not spec or not spec.startswith("estimate:"):
        return None
    return Path(start_time(spec)[0].split(":", 1)[1])


def start_time(spec: str) -> tuple[str, float | None]:
    """(the SPEC without its '@T', T or None)."""
    if spec.startswith(("groundtruth", "estimate:")) and "@" in spec:
        head, _, tail = spec.rpartition("@")
        try:
            if not plain_number_text(tail.strip()):
                raise ValueError
            t = float(tail)
        except ValueError:
            raise SettingError("init", f"'{spec}': the time after '@' must be a number of seconds") from None
        if not np.isfinite(t):
            raise SettingError("init", f"'{spec}': the start time must be finite")
        return head, t
    return spec, None


def log_from(log: WalkingLog, t0: float) -> WalkingLog:
    """The log from t0 on: every stream's rows at or after t0, and for the held streams (contacts, the
    surface, foot velocity) also the last row before it (they hold until their next sample). The
    ground truth is kept whole."""
    from .streams import STREAM_NAMES, stream_rows
    imu = log.imu
    if not imu.t[0] <= t0 < imu.t[-1]:
        raise SettingError("init", f"start time {t0:g} s outside imu.csv's span ({imu.t[0]:.3f}-{imu.t[-1]:.3f} s)")
    held = {"contacts", "surface", "foot_velocity"}

    def cut(stream, name):
        if stream is None:
            return None
        first = int(np.searchsorted(stream.t, t0, side="left"))
        if name in held:
            first = max(first - 1, 0) if first == len(stream.t) or stream.t[first] > t0 else first
        return stream_rows(stream, first, len(stream.t))

    return replace(log, **{n: cut(getattr(log, n), n) for n in STREAM_NAMES})


def _check_source(estimate_csv: str, log_folder) -> None:
    """A warning when the estimate's sidecar says it was made from another log (by content): its state at
    this log's first sample is then another recording's (a log cut from the same one is another log too)."""
    from .messages import warning
    from .provenance import log_fingerprint, read_sidecar
    record, _ = read_sidecar(estimate_csv)
    if record is not None and record.get("log_sha256") != log_fingerprint(log_folder):
        warning(f"--init estimate:{estimate_csv}: it was made from {record.get('log')} ({record.get('estimator')}), "
                f"whose input streams differ from {log_folder}'s: the start is another log's estimate")


def initial_state(spec: str, log_folder: str | Path, log: WalkingLog, config: FilterConfig,
                  with_bias: bool) -> InitialState:
    """The InitialState of an --init SPEC (module docstring, without its '@T': the caller starts `log` at
    T with log_from) for `log` (read from log_folder)."""
    t0 = float(log.imu.t[0])
    std = dict(config.init_std)
    if spec == "groundtruth":
        from .logs import read_log
        gt = read_log(log_folder).groundtruth
        if gt is None:
            raise SettingError("init", value="groundtruth", message=f"{log_folder} has no groundtruth.csv")
        from .lie import quat_wxyz_to_rotation
        R0, v0, p0, _ = _state_at(t0, gt.t, quat_wxyz_to_rotation(gt.quat_world_base_wxyz), gt.v_world_base,
                                  gt.p_world_base, "groundtruth.csv")
        std.update(KNOWN_STD)
    elif spec.startswith("estimate:"):
        from .estimates import read_estimate_csv
        path = spec.split(":", 1)[1]
        est = read_estimate_csv(path)
        _check_source(path, log_folder)
        R0, v0, p0, i = _state_at(t0, est.t, est.R_world_base, est.v_world_base, est.p_world_base, path)
        std.update(KNOWN_STD)
        s = est.std or {}
        for key, names in (("roll_pitch", ("rx", "ry")), ("yaw", ("rz",)), ("v", ("vx", "vy", "vz")),
                           ("p", ("px", "py", "pz"))):
            vals = [s[n][i] for n in names if n in s and np.isfinite(s[n][i])]
            if vals:
                std[key] = float(max(vals))
    else:
        given = _given(spec)
        if "yaw" not in given:
            raise SettingError("init", f"'{spec}': give groundtruth, estimate:EST.csv or yaw=DEG[,x=M,y=M,z=M]")
        tilt = initial_attitude(log, config.init_window_s)
        R0 = so3_exp(np.array([0.0, 0.0, np.radians(given["yaw"])])) @ tilt      # tilt's yaw is 0
        v0 = np.zeros(3)
        p0 = np.array([given.get(k, 0.0) for k in ("x", "y", "z")])
        std["yaw"] = KNOWN_STD["yaw"]
        if any(k in given for k in ("x", "y", "z")):
            std["p"] = KNOWN_STD["p"]
    cfg = replace(config, init_std=std)
    P0 = prior_covariance(cfg, R0, with_bias, v0, p0)
    return InitialState(np.asarray(R0, float)[None], np.asarray(v0, float)[None], np.asarray(p0, float)[None],
                        P0[None], np.zeros((1, 6)) if with_bias else None)


def _given(spec: str) -> dict:
    """yaw=DEG,x=M,... -> {key: number}, each a plain finite number."""
    out = {}
    for item in spec.split(","):
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or key not in ("yaw", "x", "y", "z"):
            raise SettingError("init", f"'{item}': expected yaw=DEG, x=M, y=M or z=M")
        try:
            if not plain_number_text(value):
                raise ValueError
            out[key] = float(value)
        except ValueError:
            raise SettingError("init", f"'{item}' is not key=number") from None
        if not np.isfinite(out[key]):
            raise SettingError("init", f"'{item}' must be finite")
    return out
