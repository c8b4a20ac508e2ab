"""`--rerun OUT.rrd` on filter, smooth and replay: a Rerun recording the rerun tool verifies and lists."""
from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
import rerun  # noqa: F401  (a test extra: pip install -e '.[test]')

from drs_smoother.cli import main
from drs_smoother.estimates import Estimate
from drs_smoother.logs import read_log


def chunks(rrd) -> dict[str, int]:
    """Entity path -> rows of its largest chunk (`rerun rrd print`), after `rerun rrd verify` passes."""
    ok = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr[-2000:]
    out = subprocess.run([sys.executable, "-m", "rerun", "rrd", "print", str(rrd)], capture_output=True, text=True)
    rows = {}
    for n, entity in re.findall(r"with (\d+) rows \([^)]*\) - (/[\w/]+)", out.stdout):
        rows[entity] = max(rows.get(entity, 0), int(n))
    return rows


@pytest.fixture(scope="module")
def deck_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("rerun")
    assert main(["simulate", str(d / "log"), "--scenario", "deck", "--duration", "4", "--seed", "6",
                 "--imu-rate", "350"]) == 0
    return d


def test_filter_and_smooth_write_a_recording(deck_log):
    d = deck_log
    assert main(["filter", str(d / "log"), "-o", str(d / "f.csv"), "--rerun", str(d / "f.rrd")]) == 0
    log = read_log(d / "log")
    rows = chunks(d / "f.rrd")
    n = len(log.imu.t)
    assert rows["/world/estimate/base"] == n and rows["/world/truth/base"] == len(log.groundtruth.t)
    assert rows["/world/surface"] == len(log.surface.t) and rows["/world/estimate/feet"] >= 0.95 * len(log.joints.t)
    for entity in ("/world/estimate/path", "/world/truth/path", "/world/truth/feet", "/world/surface/plate",
                   "/plots/speed/estimate", "/plots/yaw_deg/truth", "/world/estimate/support"):
        assert entity in rows, entity
    assert main(["smooth", str(d / "log"), "-o", str(d / "s.csv"), "--no-cov", "--rerun", str(d / "s.rrd")]) == 0
    assert chunks(d / "s.rrd")["/world/estimate/base"] == len(np.loadtxt(d / "s.csv", delimiter=",", skiprows=1))


def test_replay_writes_what_the_estimator_gave_online(deck_log):
    d = deck_log
    assert main(["replay", str(d / "log"), "--speed", "0", "--rerun", str(d / "r.rrd")]) == 0
    rows = chunks(d / "r.rrd")
    # the filter's estimate after each IMU sample once it has initialised (its first second of IMU data)
    n = len(read_log(d / "log").imu.t)
    assert 0.7 * n < rows["/world/estimate/base"] <= n


def test_the_feet_are_the_leg_kinematics_at_the_base_pose(deck_log):
    """With the true base pose as the estimate, the drawn soles are the true soles (within the encoders' noise)."""
    from drs_smoother.rerun_export import feet_world
    log = read_log(deck_log / "log")
    gt = log.groundtruth
    t, feet = feet_world(log, Estimate(gt.t, gt.p_world_base, gt.quat_world_base_wxyz, gt.v_world_base))
    gf = log.groundtruth_feet
    i = np.searchsorted(gf.t, t)
    i = np.clip(i, 0, len(gf.t) - 1)
    err = np.linalg.norm(feet - gf.p_world_sole[i], axis=2)
    assert np.median(err) < 0.01 and err.max() < 0.05, (np.median(err), err.max())


def test_the_init_estimate_is_an_input_the_recording_may_not_overwrite(deck_log, tmp_path, capsys):
    d = deck_log
    assert main(["filter", str(d / "log"), "-o", str(tmp_path / "a.csv"), "--no-bias"]) == 0
    before = (tmp_path / "a.csv").read_bytes()
    assert main(["filter", str(d / "log"), "-o", str(tmp_path / "b.csv"), "--no-bias", "--init",
                 f"estimate:{tmp_path / 'a.csv'}", "--rerun", str(tmp_path / "a.csv")]) == 1
    assert "--rerun: " in capsys.readouterr().err and (tmp_path / "a.csv").read_bytes() == before
    assert not (tmp_path / "b.csv").exists()


def test_without_rerun_sdk_one_line_and_nothing_written(deck_log, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)          # as if not installed
    assert main(["filter", str(deck_log / "log"), "-o", str(tmp_path / "e.csv"), "--rerun", str(tmp_path / "e.rrd")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == "drs-smoother filter: error: --rerun: needs the rerun-sdk package (pip install 'drs-smoother[rerun]')"
    assert not list(tmp_path.iterdir())
