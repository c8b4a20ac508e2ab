"""The line a fresh install's first run prints while the filter core compiles (engine.compile_notice)."""
import os
import subprocess
import sys


def test_the_notice_is_said_with_an_empty_cache_and_not_once_the_core_is_cached(tmp_path):
    code = "from drs_smoother.inekf.engine import compile_notice; print(compile_notice())"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "empty")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert "compiling the filter core, once" in out
    from drs_smoother.inekf import FilterConfig, engine, run_filter
    from drs_smoother.sim import SimConfig, simulate
    run_filter(simulate(SimConfig(duration_s=1.0, seed=1))[0], FilterConfig(estimate_bias=False))
    assert engine.compile_notice() is None
