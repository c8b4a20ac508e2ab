"""The demo's GTSAM peers run in a worker process on another core while our estimators run: the same estimates and
table as the peers run in turn (a single core); the worker does not outlive a demo that fails."""
import io
import multiprocessing

import pytest

from drs_smoother import demo


def _recording(started: list):
    """demo.peers_in_background that always starts the worker, recording (PeersInBackground, its worker process)."""
    def start(log, init):
        before = set(multiprocessing.active_children())
        peers = demo.PeersInBackground(log, init)
        started.append((peers, *(set(multiprocessing.active_children()) - before)))
        return peers
    return start


def test_the_demos_peers_in_a_worker_process_give_what_a_run_in_turn_gives(tmp_path, monkeypatch):
    started = []
    monkeypatch.setattr(demo, "peers_in_background", _recording(started))
    outputs = {}
    for how in ("worker", "in turn"):
        if how == "in turn":
            monkeypatch.setattr(demo, "peers_in_background", lambda log, init: None)
        text = io.StringIO()
        demo.run_demo(tmp_path / how.replace(" ", "_"), duration_s=5.5, stream=text)
        table = text.getvalue().split("\nlog: ")[0]
        files = {p.name: p.read_bytes() for p in sorted((tmp_path / how.replace(" ", "_")).glob("est_*.csv"))}
        outputs[how] = (table, files)
    assert len(started) == 1
    table, files = outputs["worker"]
    assert {"est_gtsam-legged-iekf.csv", "est_gtsam-legged-fls.csv"} <= set(files) or "failed" in table
    assert outputs["in turn"] == outputs["worker"]


def test_a_failing_demo_stops_its_worker(tmp_path, monkeypatch):
    """Our estimators fail while the peers run in the worker: the demo raises at once and the worker is ended."""
    started = []

    def failing(*args):
        raise RuntimeError("our estimators failed")

    monkeypatch.setattr(demo, "peers_in_background", _recording(started))
    monkeypatch.setattr(demo, "_ours", failing)
    with pytest.raises(RuntimeError, match="our estimators failed"):
        demo.run_demo(tmp_path / "d", duration_s=5.5, stream=io.StringIO())
    workers = [w for _, *ws in started for w in ws]
    assert len(workers) == 1 and not workers[0].is_alive()
