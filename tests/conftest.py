"""Shared, session-scoped logs and estimator runs: built once, on first use, for the whole suite."""
import os
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
# the commands the tests start compile the core as a library call does (no interpreted first run, no warm-up in
# the background: tests/test_compile_notice.py sets these itself)
os.environ.setdefault("DRS_SMOOTHER_INTERPRET", "never")
os.environ.setdefault("DRS_SMOOTHER_NO_WARMUP", "1")


def pytest_configure(config):
    """On a fresh clone the core is built once, by two processes (compile_plan.build, in a process of its own: the
    controller does not keep its memory), before the test workers start: they load it instead of each compiling it."""
    if not hasattr(config, "workerinput"):
        from drs_smoother.compile_plan import buildable
        if buildable() is not None:
            print("conftest: compiling the filter core into numba's cache, once (two processes, about 1.5 minutes)",
                  file=sys.stderr, flush=True)
            subprocess.run([sys.executable, "-c", "from drs_smoother.compile_plan import build; build()"], check=False)


# seeds of the accuracy tests: figures that depend on the noise are bounded over all of them
SEEDS = (1, 2, 3)
ROCKING_DURATION_S = 15.0


class SeedRuns:
    """The seed's experiment (rocking treadmill, 15 s, seed's initial errors) per noise seed,
    each estimator run at most once per session. The proposed filter's run is the batch
    smoother's front end (the same filter, configuration and initial state)."""

    @lru_cache(maxsize=None)
    def log(self, seed: int):
        from drs_smoother.sim import SimConfig, simulate
        return simulate(SimConfig(scenario="rocking-treadmill", duration_s=ROCKING_DURATION_S, seed=seed))[0]

    @lru_cache(maxsize=None)
    def batch(self, seed: int):
        from drs_smoother.smoother.batch import smooth_batch
        from drs_smoother.smoother.graph import SmootherConfig
        from filter_helpers import seed_initial_state
        cfg = SmootherConfig()
        return smooth_batch(self.log(seed), cfg, seed_initial_state(self.log(seed), cfg.filter))

    @lru_cache(maxsize=None)
    def fixed_lag(self, seed: int, estimates: str = "online"):
        from drs_smoother.smoother.fixed_lag import smooth_fixed_lag
        from drs_smoother.smoother.graph import SmootherConfig
        from filter_helpers import seed_initial_state
        cfg = SmootherConfig()
        return smooth_fixed_lag(self.log(seed), cfg, 1.0, seed_initial_state(self.log(seed), cfg.filter),
                                covariances=False, estimates=estimates)

    @lru_cache(maxsize=None)
    def filter(self, seed: int, variant: str = "proposed", contacts: str = "support"):
        from drs_smoother.inekf import FilterConfig, run_filter
        from filter_helpers import seed_initial_state
        if (variant, contacts) == ("proposed", "support"):
            return self.batch(seed).front
        cfg = FilterConfig(variant=variant, contacts=contacts)
        return run_filter(self.log(seed), cfg, seed_initial_state(self.log(seed), cfg))


@pytest.fixture(scope="session")
def seed_runs() -> SeedRuns:
    return SeedRuns()
