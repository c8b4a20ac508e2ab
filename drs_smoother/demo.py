"""The demo: simulate Gao & Gu's rocking-treadmill walk, run every estimator, compare, plot.

Every estimator (the three filter variants, the fixed-lag and batch smoothers through
their InEKF front end, GTSAM's LeggedInvariantEKF and LeggedFixedLagSmoother) starts
from Gao & Gu's large initial errors (10 deg roll and pitch, 30 deg yaw, 0.5 m/s
velocity), applied to the true initial state, with the same prior. A worker process on another core simulates the
walk, writes the log and then runs GTSAM's estimators while ours run here (the same results as in turn: the worker
sends the log and the initial state, then the peers' trajectories). On a fresh install the worker starts while this
process compiles the filter core's event loop, which leaves the other core half idle.
"""
from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
import sys
import time
from pathlib import Path

import numpy as np

from .estimates import write_estimate_csv
from .evaluation import estimate_errors, summarize, summary_rows
from .inekf import VARIANTS, FilterConfig, InitialState, run_filter
from .inekf.filter import prior_covariance
from .lie import quat_wxyz_to_rotation, so3_exp
from .plots import plot_errors
from .progress import Progress
from .sim import SimConfig, simulate, write_simulation
from .smoother.batch import front_end_run, smooth_batch
from .smoother.fixed_lag import WindowStates, smooth_fixed_lag
from .smoother.graph import SmootherConfig, navstate_covariance

INITIAL_ROTATION_ERROR = np.deg2rad([10.0, -10.0, 30.0])   # world-frame rotation vector
INITIAL_VELOCITY_ERROR = 0.5 * np.ones(3) / np.sqrt(3.0)    # 0.5 m/s


def seed_initial_errors(log, config: FilterConfig) -> InitialState:
    """The true initial state perturbed by Gao & Gu's experiment's initial errors."""
    gt = log.groundtruth
    R0 = quat_wxyz_to_rotation(gt.quat_world_base_wxyz[0])
    return InitialState((so3_exp(INITIAL_ROTATION_ERROR) @ R0)[None],
                        (gt.v_world_base[0] + INITIAL_VELOCITY_ERROR)[None], gt.p_world_base[0][None],
                        prior_covariance(config, R0, False, gt.v_world_base[0], gt.p_world_base[0])[None])


def run_demo(out: Path, duration_s: float = 30.0, seed: int = 0, stream=None, compile_first: bool = False) -> dict:
    """Simulate, filter with every variant, print the table (on stream, default: sys.stdout when called), write
    estimates and the figure. compile_first: build the compiled core first when it is not cached (the command's
    notice and compile_plan.build), the walk simulated meanwhile."""
    stream = sys.stdout if stream is None else stream
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    progress = Progress("demo")
    config = SimConfig(scenario="rocking-treadmill", duration_s=duration_s, seed=seed)
    # forked now, while this process is small: forked from the compile (800 MB of pages it goes on writing), the
    # copy-on-write faults cost the compile more than the worker saves; it waits for go()
    worker = walk_in_background(config, out / "log", nice=compile_first and _core_uncompiled())
    try:
        if compile_first:
            from .pipeline import say_if_compiling
            say_if_compiling(before_loop=None if worker is None else worker.go)
        if worker is None:
            log, init = walk(config, out / "log", progress)
        else:
            worker.go()
            progress("simulate (a worker process)", 0.0)
            log, init = worker.walk()
        summaries, errors = _ours(log, init, out, progress)
        progress("GTSAM's legged estimators" + ("" if worker is None else " (a worker process)"), 0.0)
        runs = _peers_task(log, init) if worker is None else worker.peers()
    finally:
        if worker is not None:
            worker.stop()
    notes = _collect_peers(runs, log.groundtruth, out, errors, summaries)
    names = list(summaries)
    fig = plot_errors(errors, out / "errors.png",
                      title=f"Rocking treadmill (3 deg, 0.75 Hz), {duration_s:g} s, initial errors 10/10/30 deg, 0.5 m/s")
    ours = {k: errors[k] for k in ("proposed", "fixed-lag", "batch-smoother")}
    fig_zoom = plot_errors(ours, out / "errors_drs.png", zoom_after_s=1.0,
                           title="The DRS estimators only: filter, fixed-lag (online) and batch smoother")
    report = _write_report(out, list(summaries), duration_s)
    progress.done()
    rows = summary_rows([("rmse_v_m_s", "{:.3f}"), ("rmse_tilt_deg", "{:.2f}"), ("rmse_roll_deg", "{:.2f}"),
                         ("rmse_pitch_deg", "{:.2f}"), ("rmse_yaw_deg", "{:.2f}"), ("rmse_v_all_m_s", "{:.3f}"),
                         ("rmse_yaw_all_deg", "{:.2f}"), ("final_yaw_error_deg", "{:.2f}"),
                         ("convergence_yaw_s", "{:.1f}"), ("final_position_drift_m", "{:.3f}"),
                         ("final_height_error_m", "{:+.3f}")], when="after 5 s")
    w = max(len(r[0]) for r in rows)
    cw = max(15, max(len(v) for v in names))
    print(f"\n{'':<{w}}  " + "  ".join(f"{v:>{cw}}" for v in names), file=stream)
    for label, key, fmt in rows:
        cells = [fmt.format(getattr(summaries[v], key)) for v in names]
        print(f"{label:<{w}}  " + "  ".join(f"{c:>{cw}}" for c in cells), file=stream)
    for name, why in notes.items():
        print(f"note: {name}: {why}", file=stream)
    print(f"\nlog: {out / 'log'}\nestimates: {out}/est_<estimator>.csv\nfigures: {fig}, {fig_zoom}\nreport: {report}\n"
          f"({time.perf_counter() - t0:.0f} s; the smoothers' estimates are at their 50 Hz keyframes, the GTSAM "
          f"peers' at their contact updates)", file=stream)
    return summaries


def _ours(log, init: InitialState, out: Path, progress) -> tuple[dict, dict]:
    """The three filter variants and the two smoothers: their estimates written; (summaries, errors) by name."""
    summaries, errors = {}, {}
    for variant in VARIANTS:
        cfg = FilterConfig(variant=variant)
        res = run_filter(log, cfg, seed_initial_errors(log, cfg),
                         progress=lambda s, f, v=variant: progress(f"filter {v}", f))
        est = res.estimate()
        _write(est, out, variant, "filter", {"variant": variant})
        errors[variant] = estimate_errors(est, log.groundtruth)
        summaries[variant] = summarize(errors[variant], settle_s=5.0)
    scfg = SmootherConfig()
    # the smoothers' front end run once for both (as the study's trials run it), with the fixed-lag windows' first states
    front = front_end_run(log, scfg.filter, init, keeper=WindowStates(scfg, 1.0),
                          progress=lambda _, f: progress("the smoothers' front end", f))
    for name, run in (("fixed-lag", lambda: smooth_fixed_lag(log, scfg, 1.0, init, covariances=False, front=front,
                                                             progress=lambda _, f: progress("fixed-lag smoother", f))),
                      ("batch-smoother", lambda: smooth_batch(log, scfg, init, front=front,
                                                              progress=lambda _, f: progress("batch smoother", f)))):
        est = run().estimate()
        _write(est, out, name, "smooth " + ("batch" if name == "batch-smoother" else "fixed-lag"),
               {"lag": 1.0} if name == "fixed-lag" else {})
        errors[name] = estimate_errors(est, log.groundtruth)
        summaries[name] = summarize(errors[name], settle_s=5.0)
    return summaries, errors


def _write(est, out: Path, name: str, estimator: str, options: dict, messages=()) -> None:
    """est_NAME.csv and its sidecar (the demo's options: Gao & Gu's initial errors)."""
    from .provenance import write_sidecar
    path = write_estimate_csv(est, out / f"est_{name}.csv")
    write_sidecar(path, out / "log", estimator, {**options, "init": "Gao & Gu's initial errors"}, est.t,
                  messages=messages)


def _write_report(out: Path, names: list[str], duration_s: float) -> Path:
    """report.html of every estimate the demo wrote."""
    from .logs import read_log
    from .report import build_report, load_runs, write_report
    log = read_log(out / "log")
    runs = load_runs(log, out / "log", [out / f"est_{n}.csv" for n in names])
    title = f"drs-smoother demo: rocking treadmill, {duration_s:g} s, from Gao & Gu's initial errors"
    return write_report(out / "report.html", build_report(log, runs, title))


def walk(config: SimConfig, folder: Path, progress=None) -> tuple:
    """The demo's walk simulated and written to folder; (log, initial state with Gao & Gu's errors)."""
    log, extra = simulate(config, progress=progress)
    write_simulation(log, extra, folder)
    return log, seed_initial_errors(log, FilterConfig())


def _core_uncompiled() -> bool:
    """Whether numba's cache lacks the compiled core (the command then builds it first)."""
    from .inekf.engine import compile_notice
    return bool(compile_notice())


def walk_in_background(config: SimConfig, folder: Path, nice: bool = False) -> WalkInBackground | None:
    """walk, then GTSAM's estimators, in a worker process on another core (WalkInBackground), None with a single core
    or without the fork start method (they then run here, in turn)."""
    from .compile_plan import usable_cores
    if usable_cores() < 2 or not sys.platform.startswith("linux"):
        return None
    return WalkInBackground(config, folder, nice)


class WalkInBackground:
    """walk and _peers_task in a forked worker process, once go() is called (it ignores Ctrl-C: this process stops
    it); nice: at nice 10, so that the compile it runs beside (this process and its helper) keeps the cores."""

    def __init__(self, config: SimConfig, folder: Path, nice: bool = False):
        context = multiprocessing.get_context("fork")
        self._conn, theirs = context.Pipe(duplex=True)
        self.process = context.Process(target=_worker, args=(config, folder, theirs, nice), daemon=True)
        self.process.start()
        theirs.close()
        self._going = False

    def go(self) -> None:
        """Let the worker start (once; the core it calls is compiled by then)."""
        if not self._going:
            self._going = True
            self._conn.send("go")

    def walk(self) -> tuple:
        """walk's (log, initial state) (waits for them; the worker's exception, if it raised)."""
        return self._receive("walk")

    def peers(self) -> list[tuple]:
        """_peers_task's result (waits for it; the worker's exception, if it raised)."""
        return self._receive("peers")

    def _receive(self, what: str):
        try:
            kind, value = self._conn.recv()
        except EOFError:
            raise RuntimeError(f"the demo's worker process (pid {self.process.pid}) ended before its {what} "
                               f"(exit status {self.process.exitcode})") from None
        if kind == "failed":
            raise pickle.loads(value)
        return pickle.loads(value)

    def stop(self) -> None:
        """End the worker, done or not (the demo failed or was interrupted: it must not outlive it)."""
        if self.process.is_alive():
            self.process.terminate()
        self.process.join()
        self._conn.close()


def _worker(config: SimConfig, folder: Path, conn, nice: bool) -> None:
    """WalkInBackground's process: once it reads "go", sends ("walk", the pickled log and initial state), then ("peers", the pickled
    runs), or ("failed", the pickled exception)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if nice:
        os.nice(10)
    try:
        go = conn.recv()
    except EOFError:            # the demo ended before it needed the walk
        return
    try:
        if go != "go":
            return
        log, init = walk(config, folder)
        conn.send(("walk", pickle.dumps((log.shippable(), init))))
        conn.send(("peers", pickle.dumps(_peers_task(log, init))))
    except Exception as exc:    # noqa: BLE001 (handed to the demo, which raises it)
        try:
            message = pickle.dumps(exc)
            pickle.loads(message)
        except Exception:       # noqa: BLE001 (an exception that does not pickle and unpickle: its text)
            message = pickle.dumps(RuntimeError(f"{type(exc).__name__}: {exc}"))
        conn.send(("failed", message))
    finally:
        conn.close()


def _peers_task(log, init: InitialState) -> list[tuple]:
    """GTSAM's legged estimators from the same initial state and prior: (name, PeerResult or None, the note or the
    failure) per peer; failures and fallbacks are returned (printed), not hidden."""
    import gtsam

    from .peers import PEERS, legged_peer_or_fallback
    nav0 = gtsam.NavState(gtsam.Rot3(init.R[0]), init.p[0], init.v[0])
    cov0 = navstate_covariance(init.R[0], init.v[0], init.p[0], init.P0[0])
    runs = []
    for kind in PEERS:
        try:
            res, note = legged_peer_or_fallback(log, nav0, cov0, kind)
        except RuntimeError as exc:
            runs.append((kind, None, f"failed: {str(exc).strip().splitlines()[0]}"))
            continue
        runs.append((kind, res, note))
    return runs


def _collect_peers(runs: list[tuple], truth, out: Path, errors: dict, summaries: dict) -> dict[str, str]:
    """The peers' estimates (_peers_task's runs) written and scored against the log's truth; returns their notes."""
    notes = {}
    for kind, res, note in runs:
        if note:
            notes[kind] = note
        if res is None:
            continue
        est = res.estimate()
        _write(est, out, kind, kind, {}, [f"note: {note}"] if note else [])
        errors[kind] = estimate_errors(est, truth)
        summaries[kind] = summarize(errors[kind], settle_s=5.0)
    return notes
