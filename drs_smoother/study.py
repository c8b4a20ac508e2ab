"""The Monte Carlo study (Gao & Gu's Fig. 2): every estimator on the same simulated log from
N random initial errors.

Initial errors (world frame, applied to the true initial state): rotation vector with
components uniform in +-roll_pitch, +-roll_pitch, +-yaw; velocity error of fixed
magnitude in a uniformly random direction; position uniform in +-position per axis. Each
estimator's prior matches that distribution (std = range / sqrt(3)). The filter variants
run as batched trials (one array pass per chunk of trials); the smoothers and GTSAM's
peers run one task per trial. Tasks run in this process (workers=1), on local cores
(concurrent.futures, the default) or on a Dask distributed cluster (`scheduler`: the
address of a running dask scheduler, or a `distributed.Client`).
"""
from __future__ import annotations

import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Callable

import numpy as np

from .atomic import atomic_open
from .errors import SettingError
from .estimators import ESTIMATORS, PEERS, SMOOTHERS
from .evaluation import Summary, TrajectoryErrors, groundtruth_at, summarize, summary_rows, trajectory_errors
from .inekf import VARIANTS, FilterConfig, InitialState, run_filter
from .inekf.filter import prior_covariance
from .lie import so3_exp
from .streams import WalkingLog
from .peers import FALLBACK_NOTE

CURVES = ("vx", "vy", "vz", "roll", "pitch", "yaw", "position")
METRICS = ("rmse_v_m_s", "rmse_tilt_deg", "rmse_roll_deg", "rmse_pitch_deg", "rmse_yaw_deg", "rmse_v_all_m_s", "rmse_yaw_all_deg",
           "final_yaw_error_deg", "final_position_drift_m", "final_height_error_m", "convergence_yaw_s")


@dataclass(frozen=True)
class InitialErrorSpec:
    roll_pitch_deg: float = 10.0
    yaw_deg: float = 45.0
    velocity_m_s: float = 0.5
    position_m: float = 0.3

    def draw(self, rng: np.random.Generator):
        """One trial's (rotation vector (3,) rad, velocity error (3,), position error (3,))."""
        rot = rng.uniform(-1, 1, 3) * np.deg2rad([self.roll_pitch_deg, self.roll_pitch_deg, self.yaw_deg])
        u = rng.normal(size=3)
        return rot, u / np.linalg.norm(u) * self.velocity_m_s, rng.uniform(-1, 1, 3) * self.position_m

    def filter_config(self, variant: str = "proposed") -> FilterConfig:
        s3 = np.sqrt(3.0)
        std = {**FilterConfig().init_std, "roll_pitch": np.deg2rad(self.roll_pitch_deg) / s3,
               "yaw": np.deg2rad(self.yaw_deg) / s3, "v": self.velocity_m_s / s3,
               "p": max(self.position_m / s3, 1e-3)}
        return FilterConfig(variant=variant, init_std=std)


@dataclass(frozen=True)
class StudyConfig:
    scenario: str = "rocking-treadmill"
    duration_s: float = 30.0
    trials: int = 100
    seed: int = 0
    errors: InitialErrorSpec = field(default_factory=InitialErrorSpec)
    estimators: tuple[str, ...] = ESTIMATORS
    grid_hz: float = 10.0        # error curves sampled (held) on this grid
    settle_s: float = 5.0
    align: str = "position"      # the estimates' world aligned to the truth's at settle_s (alignment.KINDS)
    lag_s: float = 1.0
    filter_chunk: int = 25       # trials per batched filter task
    peer_trials: int | None = 20  # GTSAM's legged estimators (references) run on the first N trials; None: all

    def __post_init__(self):
        if not self.estimators:
            raise SettingError("StudyConfig.estimators", "none given (choose from " + ", ".join(ESTIMATORS) + ")")
        twice = sorted({e for e in self.estimators if self.estimators.count(e) > 1})
        if twice:
            raise SettingError("StudyConfig.estimators", f"'{twice[0]}' given twice")
        bad = [e for e in self.estimators if e not in ESTIMATORS]
        if bad:
            raise SettingError("StudyConfig.estimators", f"unknown '{bad[0]}' (choose from {', '.join(ESTIMATORS)})")
        if self.trials < 1:
            raise SettingError("StudyConfig.trials", f"at least 1, got {self.trials}")
        if self.peer_trials is not None and self.peer_trials < 1:
            raise SettingError("StudyConfig.peer_trials", f"at least 1 (or all), got {self.peer_trials}")

    def trials_of(self, estimator: str) -> int:
        """How many trials an estimator runs: all, GTSAM's peers the first peer_trials."""
        if estimator in PEERS and self.peer_trials is not None:
            return min(self.peer_trials, self.trials)
        return self.trials

    def reduced(self) -> list[str]:
        """The estimators that run fewer than all trials (GTSAM's peers, by peer_trials)."""
        return [e for e in self.estimators if self.trials_of(e) < self.trials]


@dataclass
class TrialResult:
    estimator: str
    trial: int
    curves: np.ndarray     # (G, 7) errors on the grid: vx, vy, vz [m/s], roll, pitch, yaw [deg], position drift [m]
    summary: dict          # evaluation.Summary fields (NaN when the estimator failed)
    seconds: float
    note: str = ""         # a failure or a fallback, reported in the tables


def initial_states(log: WalkingLog, config: StudyConfig) -> InitialState:
    """The N trials' initial estimates and priors (same draws for every estimator; trial m's
    draw depends on the random seed and m only, not on N)."""
    first = groundtruth_at(log.groundtruth, log.imu.t[:1])     # the truth where the estimators start
    R0 = first.R[0]
    rot, dv, dp = (np.array(x) for x in zip(*[config.errors.draw(np.random.default_rng([config.seed, 1, m]))
                                              for m in range(config.trials)]))
    R = so3_exp(rot) @ R0
    v, p = first.v[0] + dv, first.p[0] + dp
    fcfg = config.errors.filter_config()
    P0 = np.stack([prior_covariance(fcfg, R[m], False, v[m], p[m]) for m in range(config.trials)])
    return InitialState(R, v, p, P0)


def _subset(init: InitialState, trials) -> InitialState:
    idx = np.atleast_1d(trials)
    return InitialState(init.R[idx], init.v[idx], init.p[idx], init.P0[idx])


def _curves(err: TrajectoryErrors, t_grid: np.ndarray) -> np.ndarray:
    """Errors held from the latest estimate at or before each grid time (NaN before the first)."""
    i = np.searchsorted(err.t, t_grid + 1e-9, side="right") - 1
    vals = np.hstack([err.dv, np.degrees(err.rpy), np.linalg.norm(err.dp_drift, axis=1)[:, None]])
    out = vals[np.clip(i, 0, len(err.t) - 1)]
    out[i < 0] = np.nan
    return out


def _result(estimator, trial, t, R, v, p, log, config, t_grid, seconds) -> TrialResult:
    err = trajectory_errors(R, v, p, groundtruth_at(log.groundtruth, t), config.settle_s, config.align)
    return TrialResult(estimator, int(trial), _curves(err, t_grid),
                       asdict(summarize(err, settle_s=config.settle_s)), seconds)


BOTH_SMOOTHERS = "+".join(SMOOTHERS)      # one task: both smoothers of a trial on one run of their front end


def run_task(log: WalkingLog, config: StudyConfig, estimator: str, trials: list[int]) -> list[TrialResult]:
    """One unit of work: a chunk of batched filter trials, one smoother / peer trial, or (BOTH_SMOOTHERS)
    both smoothers of one trial, which share their front end's run (each one's seconds include it: what it
    costs alone)."""
    import gtsam

    from .peers import legged_peer_or_fallback
    from .smoother.graph import navstate_covariance
    init = _subset(initial_states(log, config), trials)
    t_grid = np.arange(log.imu.t[0], log.imu.t[-1] + 1e-9, 1.0 / config.grid_hz)
    t0 = time.perf_counter()
    if estimator in VARIANTS:
        res = run_filter(log, replace(config.errors.filter_config(estimator), cov_every=10 ** 9, std_every=10 ** 9), init)
        sec = (time.perf_counter() - t0) / len(trials)
        return [_result(estimator, m, res.t, res.R[k], res.v[k], res.p[k], log, config, t_grid, sec)
                for k, m in enumerate(trials)]
    if estimator == BOTH_SMOOTHERS or estimator in SMOOTHERS:
        return _smoother_trials(log, config, SMOOTHERS if estimator == BOTH_SMOOTHERS else (estimator,), trials,
                                init, t_grid)
    (m,) = trials
    try:
        nav0 = gtsam.NavState(gtsam.Rot3(init.R[0]), init.p[0], init.v[0])
        cov0 = navstate_covariance(init.R[0], init.v[0], init.p[0], init.P0[0])
        res, note = legged_peer_or_fallback(log, nav0, cov0, estimator, config.lag_s)
    except RuntimeError as exc:
        return [_failed(estimator, m, t_grid, time.perf_counter() - t0, exc)]
    out = _result(estimator, m, res.t, res.R, res.v, res.p, log, config, t_grid, time.perf_counter() - t0)
    out.note = note
    return [out]


def _smoother_trials(log: WalkingLog, config: StudyConfig, which: tuple[str, ...], trials: list[int],
                     init: InitialState, t_grid: np.ndarray) -> list[TrialResult]:
    """One trial of the smoothers `which` (SMOOTHERS) on one run of their front end (the kinematics and the
    InEKF, batch.front_end_run, as each would run it alone)."""
    from .smoother.batch import front_end_run, smooth_batch
    from .smoother.fixed_lag import WindowStates, smooth_fixed_lag
    from .smoother.graph import SmootherConfig
    (m,) = trials
    scfg = SmootherConfig(filter=config.errors.filter_config())
    t0 = time.perf_counter()
    try:
        # (it computes the log's kinematics and keeps them, and the fixed-lag windows' first states)
        front = front_end_run(log, scfg.filter, init,
                              keeper=WindowStates(scfg, config.lag_s) if "fixed-lag" in which else None)
    except RuntimeError as exc:
        return [_failed(est, m, t_grid, time.perf_counter() - t0, exc) for est in which]
    shared_s = time.perf_counter() - t0
    out = []
    for est in which:
        t1 = time.perf_counter()
        try:
            res = (smooth_batch(log, scfg, init, covariances=False, front=front) if est == "batch"
                   else smooth_fixed_lag(log, scfg, config.lag_s, init, covariances=False, front=front))
        except RuntimeError as exc:
            out.append(_failed(est, m, t_grid, shared_s + time.perf_counter() - t1, exc))
            continue
        out.append(_result(est, m, res.t, res.R, res.v, res.p, log, config, t_grid, shared_s + time.perf_counter() - t1))
    return out


def _failed(estimator: str, m: int, t_grid: np.ndarray, seconds: float, exc: Exception) -> TrialResult:
    """A trial whose estimator stopped (NaN curves and statistics, its first line as the note)."""
    nan = {f.name: float("nan") for f in fields(Summary)}
    return TrialResult(estimator, m, np.full((len(t_grid), len(CURVES)), np.nan), nan, seconds,
                       f"failed: {str(exc).strip().splitlines()[0]}")


def tasks(config: StudyConfig) -> list[tuple[str, list[int]]]:
    """(estimator, trials) units of work (run_task's); both smoothers, when both run, as one task per trial."""
    out = []
    both = all(e in config.estimators for e in SMOOTHERS)
    if both:
        out += [(BOTH_SMOOTHERS, [m]) for m in range(config.trials)]
    for est in config.estimators:
        if both and est in SMOOTHERS:
            continue
        if est in VARIANTS:
            out += [(est, list(range(a, min(a + config.filter_chunk, config.trials))))
                    for a in range(0, config.trials, config.filter_chunk)]
        else:
            out += [(est, [m]) for m in range(config.trials_of(est))]
    # the slow ones first, so that parallel workers finish together
    cost = {BOTH_SMOOTHERS: 0, "fixed-lag": 0, "batch": 1, "gtsam-legged-fls": 2}
    return sorted(out, key=lambda t: cost.get(t[0], 3))


_WORKER_LOG: WalkingLog | None = None


def _init_worker(log: WalkingLog) -> None:
    global _WORKER_LOG
    _WORKER_LOG = log


_COMPILED_HERE = False       # this worker has compiled what its tasks need (its first one ran under the lock)


def _run_in_worker(config: StudyConfig, estimator: str, trials: list[int]) -> list[TrialResult]:
    """run_task in a local worker. While numba's cache lacks the core, the first worker to need it compiles it
    under warmup.compile_lock and the others wait for its cache instead of compiling it too (each worker at
    most once: where the cache cannot be written, each compiles for itself as before)."""
    global _COMPILED_HERE
    from .numba_cache import core_is_cached
    if estimator not in PEERS and not _COMPILED_HERE and not core_is_cached():
        from .warmup import compile_lock
        with compile_lock():
            if not core_is_cached():
                _COMPILED_HERE = True
                return run_task(_WORKER_LOG, config, estimator, trials)
    return run_task(_WORKER_LOG, config, estimator, trials)


def cold_order(todo: list[tuple[str, list[int]]]) -> list[tuple[str, list[int]]]:
    """The tasks' order while the core is not compiled yet: one compiled task first (its worker compiles the
    core), then GTSAM's peers (they need no compiled code: the other workers run them meanwhile), then the rest
    in their order."""
    first = next((i for i, (est, _) in enumerate(todo) if est not in PEERS), None)
    if first is None:
        return list(todo)
    peers = [t for t in todo if t[0] in PEERS]
    rest = [t for i, t in enumerate(todo) if t[0] not in PEERS and i != first]
    return [todo[first]] + peers + rest


@dataclass
class StudyResult:
    config: StudyConfig
    t_grid: np.ndarray
    results: list[TrialResult]
    wall_s: float
    workers: str

    def by_estimator(self) -> dict[str, list[TrialResult]]:
        out = {e: [] for e in self.config.estimators}
        for r in self.results:
            out[r.estimator].append(r)
        return {e: sorted(v, key=lambda r: r.trial) for e, v in out.items()}

    def table(self) -> list[dict]:
        """Per estimator and metric: mean, std, median, min, max over trials (failed trials
        count in n, not in the statistics; 'failed' and 'fallback' rows count them)."""
        rows = []
        for est, res in self.by_estimator().items():
            for what in ("failed", "fallback"):
                k = sum(r.note.startswith("failed" if what == "failed" else FALLBACK_NOTE) for r in res)
                rows.append({"estimator": est, "metric": what, "n": len(res), "finite": len(res),
                             "mean": float(k), "std": 0.0, "median": float(k), "min": float(k), "max": float(k)})
            for metric in METRICS + ("seconds",):
                x = np.array([r.seconds if metric == "seconds" else r.summary[metric] for r in res], float)
                ok = x[np.isfinite(x)]
                rows.append({"estimator": est, "metric": metric, "n": len(x), "finite": len(ok),
                             **{k: float(f(ok)) if len(ok) else float("nan") for k, f in
                                (("mean", np.mean), ("std", np.std), ("median", np.median), ("min", np.min),
                                 ("max", np.max))}})
        return rows


SCHEDULER_TIMEOUT_S = 10.0


def check_scheduler_address(address: str) -> None:
    """A Dask scheduler address as `protocol://host:port` (or `host:port`, TCP), with a protocol Dask has;
    else a SettingError naming it (checked before any work)."""
    from distributed.comm import parse_address, parse_host_port
    from distributed.comm.registry import get_backend
    try:
        protocol, location = parse_address(str(address))
        get_backend(protocol)
        parse_host_port(location)
    except (ValueError, TypeError) as exc:
        raise SettingError("scheduler", f"'{address}': not a Dask scheduler address ({exc}; e.g. "
                                        "tcp://127.0.0.1:8786)") from None


def run_study(log: WalkingLog, config: StudyConfig, workers: int | None = None, scheduler=None,
              progress: Callable[[str, float], None] | None = None) -> StudyResult:
    """Run every task; workers=None uses every local core."""
    t0 = time.perf_counter()
    todo = tasks(config)
    shipped = log.shippable()
    results: list[TrialResult] = []

    def collect(done_list, i):
        results.extend(done_list)
        if progress:
            progress("study", (i + 1) / len(todo))

    if scheduler is not None:
        from distributed import Client, as_completed as dask_completed
        if not isinstance(scheduler, Client):
            check_scheduler_address(scheduler)
        try:
            client = scheduler if isinstance(scheduler, Client) else Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
        except (ValueError, TypeError) as exc:
            raise SettingError("scheduler", f"'{scheduler}': not a Dask scheduler address ({exc}; e.g. "
                                            "tcp://127.0.0.1:8786)") from None
        except (OSError, TimeoutError):
            raise SettingError("scheduler", f"'{scheduler}': no Dask scheduler answered within {SCHEDULER_TIMEOUT_S:g} s "
                                            "(is `dask scheduler` running there?)") from None
        log_future = client.scatter(shipped, broadcast=True)
        futures = [client.submit(run_task, log_future, config, e, tr, pure=False) for e, tr in todo]
        for i, fut in enumerate(dask_completed(futures)):
            collect(fut.result(), i)
        how = f"dask {client.scheduler.address}"
        if client is not scheduler:
            client.close()
    else:
        n = min(workers or os.cpu_count() or 1, len(todo))      # no more processes than tasks (how says it)
        if n > 1:
            from .numba_cache import core_is_cached
            if not core_is_cached():
                todo = cold_order(todo)
        if n == 1:
            for i, (e, tr) in enumerate(todo):
                collect(run_task(log, config, e, tr), i)
        else:
            with ProcessPoolExecutor(n, initializer=_init_worker, initargs=(shipped,)) as pool:
                futures = [pool.submit(_run_in_worker, config, e, tr) for e, tr in todo]
                for i, fut in enumerate(as_completed(futures)):
                    collect(fut.result(), i)
        how = f"{n} local process{'es' if n > 1 else ''}"
    t_grid = np.arange(log.imu.t[0], log.imu.t[-1] + 1e-9, 1.0 / config.grid_hz)
    return StudyResult(config, t_grid, results, time.perf_counter() - t0, how)


LABELS = {"static-contact": "static-contact InEKF (Hartley)", "position-only": "DRS InEKF, position only",
          "proposed": "DRS InEKF, proposed (Gao & Gu)", "fixed-lag": "fixed-lag smoother (1 s)",
          "batch": "batch smoother", "gtsam-legged-iekf": "gtsam.LeggedInvariantEKF",
          "gtsam-legged-fls": "gtsam.LeggedFixedLagSmoother"}
TABLE_ROWS = summary_rows([("rmse_v_m_s", "{:.3f}"), ("rmse_tilt_deg", "{:.2f}"), ("rmse_roll_deg", "{:.2f}"),
                           ("rmse_pitch_deg", "{:.2f}"), ("rmse_yaw_deg", "{:.2f}"), ("rmse_yaw_all_deg", "{:.2f}"),
                           ("rmse_v_all_m_s", "{:.3f}"), ("final_position_drift_m", "{:.2f}"),
                           ("final_height_error_m", "{:+.3f}"), ("convergence_yaw_s", "{:.1f}")]) + [
              ("wall time per trial [s], median (max: a first trial may include numba's compile)", "seconds",
               "{:.2f}"),
              ("failed trials", "failed", "{:.0f}"),
              ("trials run with the peers' fallback prior (see notes)", "fallback", "{:.0f}")]


def markdown_table(study: StudyResult) -> str:
    """Mean +- std over trials (yaw convergence: median and the share of trials that converged; wall time: median
    and max, as a cold study's first trials include the compile)."""
    rows = {(r["estimator"], r["metric"]): r for r in study.table()}
    ests = list(study.config.estimators)
    lines = ["| | " + " | ".join(LABELS[e] for e in ests) + " |", "|---|" + "---:|" * len(ests),
             "| trials | " + " | ".join(str(study.config.trials_of(e)) for e in ests) + " |"]
    for label, metric, fmt in TABLE_ROWS:
        if not any((e, metric) in rows for e in ests):
            continue
        cells = []
        for e in ests:
            r = rows[(e, metric)]
            if metric in ("failed", "fallback"):
                cells.append(f"{r['mean']:.0f}")
            elif metric == "seconds":
                cells.append(f"{fmt.format(r['median'])} (max {fmt.format(r['max'])})")
            elif metric == "convergence_yaw_s":
                cells.append(f"{fmt.format(r['median'])} ({r['finite']}/{r['n']})" if r["finite"] else
                             f"never (0/{r['n']})")
            else:
                cells.append(f"{fmt.format(r['mean'])} +- {fmt.replace('+', '').format(r['std'])}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", f"Errors after aligning each estimate's world to the truth's: {study.config.align} "
                  f"(alignment.py), at {study.config.settle_s:g} s."]
    return "\n".join(lines)


def write_study(study: StudyResult, out: Path, log: WalkingLog | None = None) -> dict[str, Path]:
    """results.csv (every metric's statistics), results.md, trials.csv (every trial), curves.npz, study.png
    and, given the study's log, report.html (report.py: the errors over the trials, the log's trajectory
    and contacts), replaced as a set: written into a hidden folder beside them, then moved in with the
    interrupting signals held (an earlier study's files are never mixed with this one's)."""
    import shutil
    import signal
    import tempfile
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".part", dir=out))
    try:
        staged = _write_study_files(study, stage, log)
        held = {signal.SIGINT, signal.SIGTERM}
        old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
        try:
            for p in staged.values():
                os.replace(p, out / p.name)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return {k: out / p.name for k, p in staged.items()}


def _write_study_files(study: StudyResult, out: Path, log: WalkingLog | None) -> dict[str, Path]:
    """write_study's files, into `out`."""
    import csv

    from .plots import plot_study
    paths = {"table": out / "results.csv", "markdown": out / "results.md", "trials": out / "trials.csv",
             "curves": out / "curves.npz"}
    table = study.table()
    with atomic_open(paths["table"], "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(table[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(table)
    with atomic_open(paths["trials"], "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["estimator", "trial", "seconds"] + list(METRICS) + ["note"])
        for r in sorted(study.results, key=lambda r: (r.estimator, r.trial)):
            w.writerow([r.estimator, r.trial, f"{r.seconds:.4f}"] + [repr(float(r.summary[m])) for m in METRICS]
                       + [r.note])
    cfg = study.config
    header = (f"{cfg.trials} trials" + (f" (GTSAM's legged estimators, the references: the first {cfg.peer_trials})"
                                        if cfg.reduced() else "") + f", {cfg.scenario}, {cfg.duration_s:g} s, seed {cfg.seed}; initial errors "
              f"roll/pitch +-{cfg.errors.roll_pitch_deg:g} deg, yaw +-{cfg.errors.yaw_deg:g} deg, velocity "
              f"{cfg.errors.velocity_m_s:g} m/s, position +-{cfg.errors.position_m:g} m; settling {cfg.settle_s:g} s; "
              f"{study.wall_s:.0f} s on {study.workers}")
    with atomic_open(paths["markdown"], "w") as fh:
        fh.write(f"{header}\n\n{markdown_table(study)}\n")
    groups = study.by_estimator()
    curves = {LABELS[e]: np.stack([r.curves for r in rs]) for e, rs in groups.items() if rs}
    with atomic_open(paths["curves"], "wb") as fh:
        np.savez_compressed(fh, t=study.t_grid, names=np.array(CURVES),
                            **{e: np.stack([r.curves for r in rs]) for e, rs in groups.items() if rs})
    paths["figure"] = plot_study(curves, study.t_grid - study.t_grid[0], out / "study.png",
                                 title=header.split(";")[0], align_s=cfg.settle_s)
    if log is not None:
        from .report import build_report, study_section, write_report
        section = study_section(curves, study.t_grid, markdown_table(study))
        notes = sorted({f"{LABELS[r.estimator]}: {r.note}" for r in study.results if r.note})
        paths["report"] = write_report(out / "report.html", build_report(
            log, [], f"drs-smoother study: {header.split(';')[0]}", log_notes=[header] + notes,
            extra_sections=[section]))
    return paths
