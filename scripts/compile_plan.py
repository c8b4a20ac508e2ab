"""Record what numba compiles for the package's commands into drs_smoother/compile_plan.pkl (the plan by which
two processes build the core on a fresh install: drs_smoother/compile_plan.py).

Run it after editing a module with compiled functions (tests/test_compile_plan.py fails until then): it runs
`filter` (both bias models), then `simulate`, the batch and the fixed-lag `smooth` and `replay` with both
estimators on 2 s simulated walks with an empty numba cache of its own and numba's compile events on, about
2.5 minutes on 2 cores.

    python scripts/compile_plan.py
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    tmp = Path(tempfile.mkdtemp(prefix="drs-compile-plan-"))
    # the commands compile at their first calls, traced (no plan: it would compile them first, untraced)
    os.environ.update(NUMBA_CACHE_DIR=str(tmp / "cache"), DRS_SMOOTHER_INTERPRET="never", DRS_SMOOTHER_NO_WARMUP="1",
                      DRS_SMOOTHER_NO_PLAN="1")
    log = tmp / "walk"
    # the first log is simulated in another process (with another cache): the filter's compile is this one's
    subprocess.run([sys.executable, "-c", "import sys; from drs_smoother.entry import main; sys.exit(main())",
                    "simulate", str(log), "--duration", "2", "--seed", "1"], check=True, stdout=subprocess.DEVNULL,
                   env={**os.environ, "NUMBA_CACHE_DIR": str(tmp / "sim-cache")})
    from drs_smoother import compile_plan
    from drs_smoother.cli import main as cli
    from drs_smoother.inekf.engine import apply_events
    trace = compile_plan.Trace()
    t0 = time.perf_counter()
    runs = [(compile_plan.CORE_GROUP, ["filter", str(log), "-o", str(tmp / "f.csv")]),
            (compile_plan.CORE_GROUP, ["filter", str(log), "-o", str(tmp / "n.csv"), "--no-bias"]),
            (compile_plan.LATER_GROUP, ["simulate", str(tmp / "walk2"), "--duration", "2", "--seed", "2"]),
            (compile_plan.LATER_GROUP, ["smooth", str(log), "-o", str(tmp / "b.csv"), "--mode", "batch"]),
            (compile_plan.LATER_GROUP, ["smooth", str(log), "-o", str(tmp / "l.csv"), "--mode", "fixed-lag"]),
            (compile_plan.LATER_GROUP, ["replay", str(log), "--speed", "0"]),
            (compile_plan.LATER_GROUP, ["replay", str(log), "--speed", "0", "--estimator", "fixed-lag"])]
    for label, argv in runs:
        trace.label = label
        if cli(argv) != 0:
            print(f"compile_plan: `drs-smoother {' '.join(argv)}` failed", file=sys.stderr)
            return 1
    trace.close()
    from drs_smoother.numba_cache import TWIN_SUFFIX
    twins = sorted({ev[1].py_func.__qualname__ for ev in trace.events if ev[1].py_func.__name__.endswith(TWIN_SUFFIX)})
    if twins:       # an internal function a command calls from Python: compiled twice (numba_cache.python_callable)
        print(f"compile_plan: the commands call these internal functions from Python: {', '.join(twins)} "
              "(drop their njit(internal=True))", file=sys.stderr)
        return 1
    entries = compile_plan.entries_of(trace.events, apply_events)
    compile_plan.write(entries)
    for group in (compile_plan.FIRST_GROUP, compile_plan.CORE_GROUP, compile_plan.LATER_GROUP, "loop"):
        mine = [e for e in entries if e[0] == group]
        print(f"{group:6s} {len(mine):3d} functions, {sum(e[4] for e in mine):6.1f} s")
    shares = compile_plan.split(entries)
    print(f"the core's two shares: {sum(e[4] for e in shares[0]):.1f} s and {sum(e[4] for e in shares[1]):.1f} s; "
          f"recorded in {time.perf_counter() - t0:.0f} s into {compile_plan.PLAN_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
