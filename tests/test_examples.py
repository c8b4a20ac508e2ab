"""Every script in examples/ runs and prints what it promises; the public API is drs_smoother's __all__, imported
without loading GTSAM or the compiled core."""
import re
import runpy
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize("script, expected", [
    ("stream_filter.py", r"t = 3\.000 s, v = \["),
    ("fixed_lag_stream.py", r"online at t = 3\.9\d+ s, lagged at t = 2\.9\d+ s"),
    ("log_to_report.py", r"batch: velocity 0\.0\d\d m/s, tilt 0\.\d+ deg.*\nreport -> .*report\.html"),
])
def test_each_example_runs(script, expected, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", [script, str(tmp_path / "out")])
    runpy.run_path(str(EXAMPLES / script), run_name="__main__")
    assert re.search(expected, capsys.readouterr().out), script


def test_every_example_is_tested():
    tested = {"stream_filter.py", "fixed_lag_stream.py", "log_to_report.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_the_public_api_imports_lazily_and_whole():
    code = ("import sys, drs_smoother as d; assert 'gtsam' not in sys.modules and 'numba' not in sys.modules; "
            "assert 'drs_smoother.numba_cache' not in sys.modules; "            # no cache check at import
            "assert d.__version__ and all(getattr(d, n) is not None for n in d.__all__); "
            "from drs_smoother import smooth_batch, read_log, OnlineFilter; print(len(d.__all__))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert int(out) >= 25
