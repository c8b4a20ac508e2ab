"""The demo's GTSAM peers run in a worker process on another core while our estimators run: the same estimates and
table as the peers run in turn (a single core)."""
import io
import os

from drs_smoother.demo import run_demo


def test_the_demos_peers_in_a_worker_process_give_what_a_run_in_turn_gives(tmp_path, monkeypatch):
    outputs = {}
    for cores in (2, 1):
        if cores == 1:
            monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0}, raising=False)
        text = io.StringIO()
        run_demo(tmp_path / str(cores), duration_s=5.5, stream=text)
        table = text.getvalue().split("\nlog: ")[0]
        files = {p.name: p.read_bytes() for p in sorted((tmp_path / str(cores)).glob("est_*.csv"))}
        outputs[cores] = (table, files)
    table, files = outputs[2]
    assert {"est_gtsam-legged-iekf.csv", "est_gtsam-legged-fls.csv"} <= set(files) or "failed" in table
    assert outputs[1] == outputs[2]
