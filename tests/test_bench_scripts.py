"""The benchmark scripts run (tiny sizes; their figures are not tested): a refactor once left
scripts/bench_smoother.py reading the statistics as a dict."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


@pytest.mark.parametrize("script,args,expect", [
    ("bench_smoother.py", ["--durations", "1", "--peer-max", "1"], "gtsam.LeggedFixedLagSmoother"),
    ("bench_filter.py", ["--durations", "1", "--trials", "2"], "gtsam LeggedInvariantEKF"),
    ("bench_vision.py", ["--duration", "0.5"], "frames/s"),
])
def test_a_benchmark_script_runs(script, args, expect, tmp_path):
    r = subprocess.run([sys.executable, str(SCRIPTS / script), *args], capture_output=True, text=True,
                       cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert expect in r.stdout, r.stdout[-2000:]
