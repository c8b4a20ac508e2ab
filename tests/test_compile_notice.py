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


def _first_run_env(tmp_path, **extra):
    env = {k: v for k, v in os.environ.items() if k != "DRS_SMOOTHER_INTERPRET"}
    return {**env, "NUMBA_CACHE_DIR": str(tmp_path / "empty"), "DRS_SMOOTHER_NO_WARMUP": "1", **extra}


def test_a_first_run_on_a_short_log_interprets_the_core_and_gives_the_compiled_result(tmp_path):
    """With numba's cache empty, `filter` on a 2 s log runs the core as plain Python (numba_cache.interpret_uncompiled)
    and says so; its estimate is the compiled core's (the same NumPy operations: to 1e-9)."""
    import numpy as np
    from drs_smoother.cli import main
    from drs_smoother.estimates import read_estimate_csv
    log = tmp_path / "walk"
    assert main(["simulate", str(log), "--duration", "2", "--seed", "1"]) == 0
    assert main(["filter", str(log), "-o", str(tmp_path / "compiled.csv")]) == 0
    run = subprocess.run([sys.executable, "-m", "drs_smoother.cli", "filter", str(log), "-o", str(tmp_path / "i.csv")],
                         env=_first_run_env(tmp_path), capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "this run interprets it" in run.stderr and "background" not in run.stderr      # no warm-up asked
    a, b = read_estimate_csv(tmp_path / "compiled.csv"), read_estimate_csv(tmp_path / "i.csv")
    for name in ("p_world_base", "v_world_base", "quat_world_base_wxyz", "d_world"):
        assert np.allclose(getattr(a, name), getattr(b, name), atol=1e-9, equal_nan=True), name


def test_the_first_run_interprets_only_short_logs_and_only_when_the_core_is_not_cached(tmp_path):
    """The decision (cli._interpret_first_run, before anything is compiled): a log over INTERPRET_MAX_IMU_ROWS
    IMU rows compiles; DRS_SMOOTHER_INTERPRET=never compiles; other commands compile."""
    from drs_smoother.cli import INTERPRET_MAX_IMU_ROWS
    for rows, argv, extra, expected in ((10, ["filter"], {}, "True"), (INTERPRET_MAX_IMU_ROWS + 10, ["filter"], {}, "False"),
                                        (10, ["smooth"], {}, "True"), (10, ["tune"], {}, "False"),
                                        (10, ["filter"], {"DRS_SMOOTHER_INTERPRET": "never"}, "False")):
        log = tmp_path / f"log{rows}"
        log.mkdir(exist_ok=True)
        (log / "imu.csv").write_text("t,gx,gy,gz,ax,ay,az\n" + "0,0,0,0,0,0,9.8\n" * rows)
        code = ("from drs_smoother.cli import _interpret_first_run; from drs_smoother import numba_cache; "
                f"_interpret_first_run({argv + ['-o', 'x.csv', str(log)]!r}); print(numba_cache.interpreted())")
        out = subprocess.run([sys.executable, "-c", code], env=_first_run_env(tmp_path, **extra), capture_output=True,
                             text=True, check=True).stdout.strip()
        assert out == expected, (rows, argv, extra, out)


def test_the_warm_up_runs_the_commands_and_releases_its_lock(tmp_path):
    """python -m drs_smoother.warmup (what a first run starts in the background) runs filter and smooth on a
    simulated walk in a temporary folder (here with the cache filled by the same commands in this process first:
    quick) and removes its lock."""
    from drs_smoother import warmup
    from drs_smoother.cli import main
    for argv in (["simulate", str(tmp_path / "w"), "--duration", "2", "--seed", "1"],
                 ["filter", str(tmp_path / "w"), "-o", str(tmp_path / "f.csv")],
                 ["smooth", str(tmp_path / "w"), "-o", str(tmp_path / "s.csv"), "--mode", "batch", "--no-cov"]):
        assert main(argv) == 0
    run = subprocess.run([sys.executable, "-m", "drs_smoother.warmup"], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert warmup.running() is None and not warmup.LOCK.exists()
