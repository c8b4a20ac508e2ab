"""Shared, session-scoped logs and estimator runs: built once, on first use, for the whole suite."""
import sys
from functools import lru_cache
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

# Test modules that do not run the compiled filter (the first run on a fresh clone compiles it for about
# a minute and a half, in every worker that needs it at once). With pytest-xdist's load scheduling the first
# worker gets the first 1/4 of its share of the tests and the second the next: the order below gives the
# first worker tests that compile the filter and the second these, so that the second does not compile the
# same code at the same time (it finds it in numba's cache later). It changes only the order.
NOT_COMPILING_THE_FILTER = ("test_lie", "test_factors", "test_logs", "test_import_gtsam_legged", "test_evaluation",
                            "test_import_rosbag", "test_robot", "test_chain", "test_stats", "test_numba_cache",
                            "test_simulator", "test_trajectory_metrics")


def pytest_collection_modifyitems(config, items):
    workers = config.getoption("numprocesses", None) if config.pluginmanager.hasplugin("xdist") else None
    if not workers or not isinstance(workers, int) or workers < 2:
        return
    light = [i for i in items if i.path.stem in NOT_COMPILING_THE_FILTER]
    heavy = [i for i in items if i.path.stem not in NOT_COMPILING_THE_FILTER]
    first = max(len(items) // workers // 4, 2)          # xdist's first chunk per worker
    items[:] = heavy[:first] + light + heavy[first:]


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
