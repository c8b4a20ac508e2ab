"""The demo's walk and GTSAM's peers run in a worker process on another core while our estimators run: the same
estimates and table as everything run in turn (a single core), also when the worker starts in the middle of the core's
build (a fresh install); the worker does not outlive a demo that fails, and its own failure is raised here."""
import io

import pytest

from drs_smoother import demo, pipeline
from drs_smoother.errors import DrsError


def _recording(started: list):
    """demo.walk_in_background that always starts the worker, recording each WalkInBackground."""
    def start(config, folder, nice=False):
        worker = demo.WalkInBackground(config, folder, nice)
        started.append(worker)
        return worker
    return start


def _outputs(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.glob("est_*.csv"))}


def test_the_demos_worker_gives_what_a_run_in_turn_gives(tmp_path, monkeypatch):
    started, callbacks = [], []
    monkeypatch.setattr(demo, "walk_in_background", _recording(started))

    def building(before_loop=None):
        """The command's start on a fresh install: the build lets the worker go before the loop compiles."""
        callbacks.append(before_loop)
        before_loop()
    monkeypatch.setattr(pipeline, "say_if_compiling", building)
    outputs = {}
    for how in ("worker", "during the build", "in turn"):
        if how == "in turn":
            monkeypatch.setattr(demo, "walk_in_background", lambda *args, **kw: None)
        text = io.StringIO()
        folder = tmp_path / how.replace(" ", "_")
        demo.run_demo(folder, duration_s=5.5, stream=text, compile_first=how == "during the build")
        outputs[how] = (text.getvalue().split("\nlog: ")[0], _outputs(folder), (folder / "log" / "imu.csv").read_bytes())
    assert len(started) == 2 and callbacks == [started[1].go]
    assert all(not w.process.is_alive() for w in started)
    table, files, _ = outputs["worker"]
    assert {"est_gtsam-legged-iekf.csv", "est_gtsam-legged-fls.csv"} <= set(files) or "failed" in table
    assert outputs["in turn"] == outputs["worker"] == outputs["during the build"]


def test_a_failing_demo_stops_its_worker(tmp_path, monkeypatch):
    """Our estimators fail while the peers run in the worker: the demo raises at once and the worker is ended."""
    started = []

    def failing(*args):
        raise RuntimeError("our estimators failed")

    monkeypatch.setattr(demo, "walk_in_background", _recording(started))
    monkeypatch.setattr(demo, "_ours", failing)
    with pytest.raises(RuntimeError, match="our estimators failed"):
        demo.run_demo(tmp_path / "d", duration_s=5.5, stream=io.StringIO())
    assert len(started) == 1 and not started[0].process.is_alive()


def test_the_workers_failure_is_raised_by_the_demo(tmp_path, monkeypatch):
    """The simulation fails in the worker: the demo raises its error (not a hang, not a lost message)."""
    started = []

    def failing_walk(config, folder, progress=None):
        raise DrsError(f"{folder}: the walk could not be simulated")

    monkeypatch.setattr(demo, "walk_in_background", _recording(started))
    monkeypatch.setattr(demo, "walk", failing_walk)
    with pytest.raises(DrsError, match="the walk could not be simulated"):
        demo.run_demo(tmp_path / "d", duration_s=5.5, stream=io.StringIO())
    assert len(started) == 1 and not started[0].process.is_alive()
