"""The demo: simulate Gao & Gu's rocking-treadmill walk, run every estimator, compare, plot.

Every estimator (the three filter variants, the fixed-lag and batch smoothers through
their InEKF front end, GTSAM's LeggedInvariantEKF and LeggedFixedLagSmoother) starts
from Gao & Gu's large initial errors (10 deg roll and pitch, 30 deg yaw, 0.5 m/s
velocity), applied to the true initial state, with the same prior. GTSAM's run in a worker process on another
core while ours run here (the same results as in turn: the worker gets the log and the initial state, and
returns the trajectories).
"""
from __future__ import annotations

import multiprocessing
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


def run_demo(out: Path, duration_s: float = 30.0, seed: int = 0, stream=None) -> dict:
    """Simulate, filter with every variant, print the table (on stream, default: sys.stdout when called), write
    estimates and the figure."""
    stream = sys.stdout if stream is None else stream
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    progress = Progress("demo")
    log, extra = simulate(SimConfig(scenario="rocking-treadmill", duration_s=duration_s, seed=seed),
                          progress=progress)
    write_simulation(log, extra, out / "log")
    init = seed_initial_errors(log, FilterConfig())
    peers = peers_in_background(log, init)
    try:
        summaries, errors = _ours(log, init, out, progress)
        progress("GTSAM's legged estimators" + ("" if peers is None else " (a worker process)"), 0.0)
        runs = _peers_task(log, init) if peers is None else peers.result()
    finally:
        if peers is not None:
            peers.stop()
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


def peers_in_background(log, init: InitialState) -> PeersInBackground | None:
    """GTSAM's estimators started in a worker process on another core (PeersInBackground), None with a single core
    or without the fork start method (they then run after ours, in this process)."""
    from .compile_plan import usable_cores
    if usable_cores() < 2 or not sys.platform.startswith("linux"):
        return None
    return PeersInBackground(log, init)


class PeersInBackground:
    """_peers_task in a forked worker process (it ignores Ctrl-C: this process stops it); the log and the initial
    state are pickled here, before our estimators run."""

    def __init__(self, log, init: InitialState):
        self._pool = multiprocessing.get_context("fork").Pool(1, initializer=signal.signal,
                                                              initargs=(signal.SIGINT, signal.SIG_IGN))
        self._run = self._pool.apply_async(_peers_task_of, (pickle.dumps((log.shippable(), init)),))

    def result(self) -> list[tuple]:
        """_peers_task's result (waits for it; its exception, if it raised)."""
        return self._run.get()

    def stop(self) -> None:
        """End the worker, done or not (the demo failed or was interrupted: it must not outlive it)."""
        self._pool.terminate()
        self._pool.join()


def _peers_task_of(shipped: bytes) -> list[tuple]:
    """_peers_task of the pickled (log, initial state)."""
    return _peers_task(*pickle.loads(shipped))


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
