"""Replay a walking log through the online API in (scaled) real time and measure latency.

Each measurement is handed to the estimator (OnlineFilter or OnlineFixedLag) at its
scheduled wall time, t0_wall + (t - t0_log) / speed (speed 0: as fast as possible, the
pure processing time). Its latency is the wall time from that scheduled arrival until the
estimator has applied it and, for IMU samples, returned the current estimate; when the
estimator falls behind, the queueing shows in the latency. A deadline miss is a latency
above the deadline (default: one IMU period). For the fixed-lag smoother the keyframe
updates are also timed against the keyframe period. Joint readings go through add_joints
(the kinematics are computed online); v~d comes from foot_velocity.csv, or from aruco.csv
converted beforehand (the camera path, vision/).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .errors import SettingError
from .inekf.filter import log_events, send
from .inekf.events import CAMERA_POSE, CONTACTS, FOOT_FORCE, FOOT_VELOCITY, IMU, KINEMATICS, STREAMS, SURFACE
from .streams import WalkingLog

ESTIMATORS = ("filter", "fixed-lag")


CAUGHT_UP_S = 1e-3    # a measurement handed over at most this late (s) is on schedule


@dataclass
class Latencies:
    """Latency figures of one stream (seconds)."""

    n: int
    mean: float
    p99: float
    max: float
    misses: int

    @classmethod
    def of(cls, x: np.ndarray, deadline_s: float) -> "Latencies":
        x = np.asarray(x, float)
        if not len(x):
            return cls(0, float("nan"), float("nan"), float("nan"), 0)
        return cls(len(x), float(x.mean()), float(np.percentile(x, 99)), float(x.max()), int((x > deadline_s).sum()))


@dataclass
class ReplayReport:
    estimator: str
    speed: float
    deadline_s: float
    log_s: float
    wall_s: float
    streams: dict[str, Latencies] = field(default_factory=dict)
    keyframes: Latencies | None = None
    keyframe_period_s: float | None = None
    late_rejected: int = 0
    warnings: list[str] = field(default_factory=list)
    max_behind_s: float = 0.0
    final: object = None                 # the last estimate
    estimates: object = None             # with keep_estimates: every online estimate (estimates.Estimate)
    warmup_s: float = 0.0                # log time until the estimator had initialised and caught up
    warmup_n: int = 0                    # measurements in the warm-up (not in `streams`)
    warmup: Latencies | None = None

    def table(self) -> str:
        lines = [f"warm-up: the first {self.warmup_s:.2f} s of log ({self.warmup_n} measurements: the "
                 f"initialisation window and the catch-up after it, max latency "
                 f"{1e3 * (self.warmup.max if self.warmup and self.warmup.n else 0.0):.0f} ms) not in the table",
                 f"{'stream':16s}{'n':>8s}{'mean [ms]':>11s}{'p99 [ms]':>10s}{'max [ms]':>10s}"
                 f"  > {1e3 * self.deadline_s:.1f} ms"]
        for name, s in self.streams.items():
            lines.append(f"{name:16s}{s.n:8d}{1e3 * s.mean:11.3f}{1e3 * s.p99:10.3f}{1e3 * s.max:10.3f}"
                         f"  {s.misses} ({100 * s.misses / max(s.n, 1):.2f} %)")
        if self.keyframes is not None:
            k = self.keyframes
            lines.append(f"{'keyframe update':16s}{k.n:8d}{1e3 * k.mean:11.3f}{1e3 * k.p99:10.3f}{1e3 * k.max:10.3f}"
                         f"  {k.misses} above the keyframe period {1e3 * self.keyframe_period_s:.0f} ms")
        pace = "as fast as possible" if self.speed == 0 else f"speed {self.speed:g}"
        kept = "" if self.speed == 0 else (f"; fell behind by up to {1e3 * self.max_behind_s:.1f} ms" if
                                            self.max_behind_s > self.deadline_s else "; kept up")
        lines.append(f"{self.log_s:.1f} s of log in {self.wall_s:.1f} s wall ({pace}){kept}; "
                     f"late measurements rejected: {self.late_rejected}")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        out = {"estimator": self.estimator, "speed": self.speed, "deadline_s": self.deadline_s,
               "log_s": self.log_s, "wall_s": self.wall_s, "late_rejected": self.late_rejected,
               "max_behind_s": self.max_behind_s, "warmup_s": self.warmup_s, "warmup_n": self.warmup_n,
               "streams": {k: vars(v) for k, v in self.streams.items()}}
        if self.keyframes is not None:
            out["keyframes"] = vars(self.keyframes)
            out["keyframe_period_s"] = self.keyframe_period_s
        return out


def make_estimator(log: WalkingLog, estimator: str, config=None, tolerance_s: float = 0.0, lag_s: float = 1.0):
    """An OnlineFilter or OnlineFixedLag for a log's metadata and robot (config: FilterConfig / SmootherConfig)."""
    from .inekf import FilterConfig
    from .inekf.online import OnlineFilter
    robot = log.robot_model() if log.joints is not None else None
    if estimator == "filter":
        f = OnlineFilter(log.metadata.setup(), config or FilterConfig(), robot=robot, tolerance_s=tolerance_s)
        f.use_force_thresholds_of(log)
        return f
    if estimator == "fixed-lag":
        from .smoother.fixed_lag import OnlineFixedLag
        from .smoother.graph import SmootherConfig
        fl = OnlineFixedLag(log.metadata.setup(), config or SmootherConfig(), lag_s, robot=robot,
                            tolerance_s=tolerance_s, covariances=None)
        fl.filter.use_force_thresholds_of(log)
        return fl
    raise SettingError("replay.estimator", f"unknown estimator '{estimator}' (choose from {', '.join(ESTIMATORS)})")


def replay(log: WalkingLog, estimator: str = "filter", speed: float = 1.0, deadline_s: float | None = None,
           tolerance_s: float = 0.0, config=None, lag_s: float = 1.0, progress=None,
           keep_estimates: bool = False) -> ReplayReport:
    """Stream the log through the online estimator at `speed` x real time; latency per measurement.
    keep_estimates: rep.estimates, an estimates.Estimate of what the estimator gave online (the filter's
    after each IMU sample, the fixed-lag smoother's at each keyframe)."""
    from .sources import resolve_camera
    if speed < 0:
        raise SettingError("replay.speed", f"must be >= 0 (0: as fast as possible), got {speed}")
    log, _ = resolve_camera(log)
    est = make_estimator(log, estimator, config, tolerance_s, lag_s)
    f = est if estimator == "filter" else est.filter
    if deadline_s is None:
        deadline_s = float(np.median(np.diff(log.imu.t)))
    kin_t = log.joints.t if log.joints is not None else log.feet.t
    times, kinds, rows = log_events(log, kin_t)
    lat = np.empty(len(times))
    behind_at = np.zeros(len(times))        # how far behind the schedule each measurement was handed over
    t0_log = float(times[0])
    step = max(1, len(times) // 40)
    e_ready = None                     # index of the measurement at which the filter initialised
    kept = []
    w0 = time.perf_counter()
    for e, (t, kind, r) in enumerate(zip(times.tolist(), kinds.tolist(), rows.tolist())):
        arrival = w0 + (t - t0_log) / speed if speed > 0 else time.perf_counter()
        if speed > 0:
            while True:
                wait = arrival - time.perf_counter()
                if wait <= 0:
                    break
                if wait > 2e-4:
                    time.sleep(min(wait - 1e-4, 0.005))
            behind_at[e] = time.perf_counter() - arrival
        send(f, log, t, kind, r)                 # joints through add_joints: kinematics online
        if kind == IMU:
            out = est.estimate()
            if keep_estimates and estimator == "filter" and out is not None:
                kept.append((out.t, out.R[0], out.v[0], out.p[0], out.d[0]))
        else:
            f.apply_pending()                    # each measurement pays for its own update
        lat[e] = time.perf_counter() - arrival
        if e_ready is None and f.state is not None:
            e_ready = e
        if progress and e % step == 0:
            progress("replay", e / len(times))
    est.flush()
    wall = time.perf_counter() - w0
    rep = ReplayReport(estimator, speed, deadline_s, float(times[-1] - t0_log), wall)
    # without an initial state the filter first collects init_window_s of IMU data, then applies that
    # second at once: measurements until it has caught up (the first one after the initialising one that
    # was handed over on schedule, within CAUGHT_UP_S) are reported apart (the warm-up), whatever the deadline
    after = np.arange(len(times)) > e_ready if e_ready is not None else np.zeros(len(times), bool)
    ok = np.flatnonzero(after & (behind_at <= CAUGHT_UP_S))
    start = int(ok[0]) if len(ok) else len(times)
    rep.warmup_s, rep.warmup_n = float(times[min(start, len(times) - 1)] - t0_log), start
    for kind in (IMU, KINEMATICS, CONTACTS, SURFACE, FOOT_VELOCITY, CAMERA_POSE, FOOT_FORCE):
        sel = kinds[start:] == kind
        if sel.any():
            rep.streams[STREAMS[kind]] = Latencies.of(lat[start:][sel], deadline_s)
    rep.streams["all"] = Latencies.of(lat[start:], deadline_s)
    rep.warmup = Latencies.of(lat[:start], deadline_s)
    rep.max_behind_s = float(behind_at[start:].max()) if start < len(times) else 0.0
    if estimator == "fixed-lag":
        rep.keyframe_period_s = 1.0 / est.config.keyframe_hz
        rep.keyframes = Latencies.of([k.update_s for k in est.keyframes], rep.keyframe_period_s)
    rep.late_rejected = f.stats.late_rejected_total
    rep.warnings = list(f.warnings)
    rep.final = est.estimate()
    if keep_estimates:
        from .estimates import estimate_from_arrays
        if estimator != "filter":
            kept = [(k.t, k.R, k.v, k.p, k.d) for k in est.keyframes]
        if kept:
            t_k, R_k, v_k, p_k, d_k = (np.array(x) for x in zip(*kept))
            rep.estimates = estimate_from_arrays(t_k, R_k, v_k, p_k, d_k)
    return rep
