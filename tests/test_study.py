"""The Monte Carlo study on a small case: the estimators' ordering on yaw, outputs, and the Dask path."""
import numpy as np
import pytest

from drs_smoother.sim import SimConfig, simulate
from drs_smoother.study import StudyConfig, markdown_table, run_study, write_study

CASE = StudyConfig(duration_s=8.0, trials=3, seed=2, settle_s=4.0)


@pytest.fixture(scope="module")
def log():
    return simulate(SimConfig(duration_s=CASE.duration_s, seed=CASE.seed))[0]


@pytest.fixture(scope="module")
def study(log):
    return run_study(log, CASE, workers=2)


def _mean(study, est, metric):
    """Mean over the trials that ran (GTSAM's legged smoother may fail: counted, reported)."""
    return np.nanmean([r.summary[metric] for r in study.by_estimator()[est]])


def test_yaw_converges_only_with_the_orientation_measurement(study):
    """The seed's claim, plus the smoothers: yaw after settling is small for the proposed filter,
    the fixed-lag and the batch smoother, and stays large for the estimators without the sole-normal
    measurement (position-only, static-contact, GTSAM's legged estimators); the batch smoother has
    the smallest whole-log yaw error (no convergence transient)."""
    good = ("proposed", "fixed-lag", "batch")
    bad = ("position-only", "static-contact", "gtsam-legged-iekf", "gtsam-legged-fls")
    yaw = {e: _mean(study, e, "rmse_yaw_deg") for e in good + bad}
    ran = [e for e in bad if np.isfinite(yaw[e])]
    # measured (8 s, 3 trials): at most 0.24 deg for the good ones, at least 22.9 deg for the others
    assert len(ran) >= 3 and max(yaw[e] for e in good) < 0.4 and min(yaw[e] for e in ran) > 15.0, yaw
    whole = {e: _mean(study, e, "rmse_yaw_all_deg") for e in good}
    # whole log: batch 0.17 deg against 2.16 (fixed-lag) and 2.35 (filter)
    assert whole["batch"] < 0.11 * min(whole["fixed-lag"], whole["proposed"]), whole
    # a belt at 0.4 m/s: static footholds put the velocity off by about the belt speed (0.42 measured);
    # the proposed filter 0.023 m/s
    assert _mean(study, "static-contact", "rmse_v_m_s") > 0.35 and _mean(study, "proposed", "rmse_v_m_s") < 0.035
    assert len(study.results) == 7 * CASE.trials
    failed = [r for r in study.results if r.note.startswith("failed")]
    assert all(r.estimator == "gtsam-legged-fls" for r in failed)          # ours never fail
    rows = {(r["estimator"], r["metric"]): r for r in study.table()}
    assert rows[("gtsam-legged-fls", "failed")]["mean"] == len(failed)    # and failures are reported


def test_study_outputs(study, tmp_path):
    paths = write_study(study, tmp_path)
    assert all(p.is_file() for p in paths.values())
    md = paths["markdown"].read_text()
    assert "DRS InEKF, proposed (Gao & Gu)" in md and "3 trials" in md
    assert "+-" in markdown_table(study)
    curves = np.load(paths["curves"])
    assert curves["proposed"].shape == (CASE.trials, len(curves["t"]), 7)
    # the initial yaw errors were drawn within +-45 deg and the filter starts from them
    assert np.nanmax(np.abs(curves["proposed"][:, 0, 5])) <= 45.0


def test_study_on_a_dask_cluster_equals_the_local_run(log, study):
    distributed = pytest.importorskip("distributed")
    small = StudyConfig(duration_s=CASE.duration_s, trials=2, seed=CASE.seed, settle_s=4.0,
                        estimators=("proposed", "batch", "gtsam-legged-iekf"))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        remote = run_study(log, small, scheduler=client)
    assert remote.workers.startswith("dask")
    local = {(r.estimator, r.trial): r.summary["rmse_yaw_deg"] for r in study.results}
    for r in remote.results:
        # GTSAM's TBB-parallel elimination sums in a thread-dependent order: 1e-3 for the smoother
        rel = 1e-9 if r.estimator == "proposed" else 1e-3
        assert r.summary["rmse_yaw_deg"] == pytest.approx(local[(r.estimator, r.trial)], rel=rel), r.estimator


def test_a_failing_estimator_is_recorded_not_hidden():
    from unittest import mock

    from drs_smoother.study import run_task
    log = simulate(SimConfig(duration_s=2.0, seed=0))[0]
    cfg = StudyConfig(duration_s=2.0, trials=1, settle_s=1.0)
    with mock.patch("drs_smoother.smoother.batch.smooth_batch", side_effect=RuntimeError("Indeterminate system")):
        (r,) = run_task(log, cfg, "batch", [0])
    assert r.note == "failed: Indeterminate system"
    assert np.isnan(r.summary["rmse_yaw_deg"]) and np.all(np.isnan(r.curves))


def test_both_smoothers_share_their_front_end():
    """The study runs both smoothers of a trial as one task on one front-end run: the same estimates as
    each run alone; one failing leaves the other's trial, each named."""
    from unittest import mock

    from drs_smoother.study import BOTH_SMOOTHERS, run_task, tasks
    log = simulate(SimConfig(duration_s=3.0, seed=0))[0]
    cfg = StudyConfig(duration_s=3.0, trials=2, settle_s=1.0)
    both = {r.estimator: r for r in run_task(log, cfg, BOTH_SMOOTHERS, [1])}
    assert set(both) == {"batch", "fixed-lag"}
    for est in ("batch", "fixed-lag"):
        (alone,) = run_task(log, cfg, est, [1])
        np.testing.assert_array_equal(both[est].curves, alone.curves)
        assert both[est].summary == alone.summary and both[est].trial == 1
    todo = tasks(cfg)
    assert [t for t in todo if t[0] == BOTH_SMOOTHERS] == [(BOTH_SMOOTHERS, [0]), (BOTH_SMOOTHERS, [1])]
    assert not [t for t in todo if t[0] in ("batch", "fixed-lag")]
    only_batch = StudyConfig(duration_s=3.0, trials=2, settle_s=1.0, estimators=("proposed", "batch"))
    assert [t for t in tasks(only_batch) if t[0] != "proposed"] == [("batch", [0]), ("batch", [1])]
    with mock.patch("drs_smoother.smoother.batch.smooth_batch", side_effect=RuntimeError("Indeterminate system")):
        out = {r.estimator: r for r in run_task(log, cfg, BOTH_SMOOTHERS, [0])}
    assert out["batch"].note == "failed: Indeterminate system" and np.isnan(out["batch"].summary["rmse_yaw_deg"])
    assert out["fixed-lag"].note == "" and np.isfinite(out["fixed-lag"].summary["rmse_yaw_deg"])


def test_a_cold_study_compiles_once_while_the_peers_run(monkeypatch):
    """While numba's cache lacks the core: one compiled task first, GTSAM's peers next (no compiled code), the
    rest after; a worker's first compiled task runs under the compile lock, which it takes at most once, and
    not at all once the cache holds the core; the lock excludes another process."""
    import subprocess
    import sys

    from drs_smoother import study, warmup
    todo = [("fixed-lag+batch", [0]), ("fixed-lag+batch", [1]), ("gtsam-legged-fls", [0]), ("proposed", [0, 1]),
            ("gtsam-legged-iekf", [0])]
    assert study.cold_order(todo) == [todo[0], todo[2], todo[4], todo[1], todo[3]]
    assert study.cold_order([todo[2]]) == [todo[2]]
    ran, locked, cached = [], [], [False]
    monkeypatch.setattr(study, "run_task", lambda log, cfg, est, tr: ran.append((est, locked[-1] if locked else None)))
    monkeypatch.setattr("drs_smoother.numba_cache.core_is_cached", lambda: cached[0])

    class Lock:
        def __enter__(self):
            locked.append(True)

        def __exit__(self, *exc):
            locked.append(False)
    monkeypatch.setattr(warmup, "compile_lock", Lock)
    monkeypatch.setattr(study, "_COMPILED_HERE", False)
    cfg = StudyConfig(trials=2)
    study._run_in_worker(cfg, "gtsam-legged-fls", [0])            # a peer: no lock
    study._run_in_worker(cfg, "batch", [0])                       # the first compiled task: under the lock
    study._run_in_worker(cfg, "fixed-lag", [1])                   # this worker has compiled: no lock again
    assert ran == [("gtsam-legged-fls", None), ("batch", True), ("fixed-lag", False)]
    monkeypatch.setattr(study, "_COMPILED_HERE", False)
    cached[0] = True
    study._run_in_worker(cfg, "proposed", [0])                    # the cache holds the core: no lock
    assert len(locked) == 2
    code = ("import fcntl, sys; f = open(sys.argv[1], 'a')\n"
            "try:\n    fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB); print('free')\n"
            "except BlockingIOError:\n    print('held')")
    monkeypatch.undo()
    with warmup.compile_lock():
        held = subprocess.run([sys.executable, "-c", code, str(warmup.COMPILE_LOCK)], capture_output=True, text=True)
    free = subprocess.run([sys.executable, "-c", code, str(warmup.COMPILE_LOCK)], capture_output=True, text=True)
    assert (held.stdout.strip(), free.stdout.strip()) == ("held", "free")


def test_study_on_a_recorded_log(tmp_path, capsys):
    """study --log: a recording with groundtruth.csv (here a simulated one on disk, its clock starting at
    1000 s) instead of a simulated log; the initial errors are drawn around its ground truth where the
    estimators start; a log without ground truth is one line."""
    import csv
    import shutil

    from drs_smoother.cli import main
    folder = tmp_path / "rec"
    assert main(["simulate", str(folder), "--scenario", "ship", "--duration", "7", "--seed", "5"]) == 0
    for path in folder.glob("*.csv"):            # a recording's clock: shifted by 1000 s
        rows = list(csv.reader(path.open()))
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(rows[0])
            w.writerows([[repr(float(r[0]) + 1000.0)] + r[1:] for r in rows[1:]])
    out = tmp_path / "out"
    capsys.readouterr()
    assert main(["study", "--log", str(folder), "--trials", "3", "--estimators", "proposed,batch", "--workers", "1",
                 "--out", str(out)]) == 0
    table = (out / "results.md").read_text()
    assert table.startswith("3 trials, log rec, 7 s")
    row = table.split("| velocity RMSE after settling [m/s] |")[1].split("\n")[0]
    means = [float(cell.split("+-")[0]) for cell in row.split("|") if cell.strip()]
    assert len(means) == 2 and max(means) < 0.1          # converged from the drawn errors around the truth
    shutil.rmtree(out)
    (folder / "groundtruth.csv").unlink()
    capsys.readouterr()
    assert main(["study", "--log", str(folder), "--trials", "2", "--out", str(out)]) != 0
    assert "--log: " in capsys.readouterr().err and not out.exists()


def test_the_peers_run_on_the_first_peer_trials(log):
    """GTSAM's legged estimators are references: StudyConfig.peer_trials (the command line's --peer-trials,
    default 20) of them; the table's first row says how many trials each estimator ran."""
    small = StudyConfig(duration_s=CASE.duration_s, trials=3, seed=CASE.seed, settle_s=4.0, peer_trials=1,
                        estimators=("proposed", "gtsam-legged-iekf"))
    res = run_study(log, small, workers=1)
    ran = {e: sorted(r.trial for r in rs) for e, rs in res.by_estimator().items()}
    assert ran == {"proposed": [0, 1, 2], "gtsam-legged-iekf": [0]}
    assert "| trials | 3 | 1 |" in markdown_table(res)
    assert StudyConfig().peer_trials == 20 and StudyConfig(peer_trials=None).trials_of("gtsam-legged-fls") == 100


def test_the_tables_wall_time_is_the_median_and_the_max(study):
    """A cold study's first trial of an estimator includes numba's compile (seconds, against the others' fraction of
    one): the table gives the median per trial and the max beside it, not a mean the compile dominates."""
    import copy
    cold = copy.copy(study)
    cold.results = [copy.copy(r) for r in study.results]
    first = next(r for r in cold.results if r.estimator == "fixed-lag")
    first.seconds = 60.0
    seconds = sorted(r.seconds for r in cold.results if r.estimator == "fixed-lag")
    row = next(ln for ln in markdown_table(cold).splitlines() if ln.startswith("| wall time per trial"))
    cells = [c.strip() for c in row.strip("|").split("|")[1:]]
    col = list(cold.config.estimators).index("fixed-lag")
    assert cells[col] == f"{np.median(seconds):.2f} (max 60.00)"
