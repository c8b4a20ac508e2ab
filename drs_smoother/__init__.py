"""drs-smoother: legged-robot state estimation on a dynamic rigid surface (InEKF and GTSAM smoothers).

The public API, imported on first use (`import drs_smoother` loads neither GTSAM nor the compiled core)::

    from drs_smoother import read_log, FilterConfig, run_filter, smooth_batch, SmootherConfig, run_estimation

docs/api.md describes each name.
"""
from __future__ import annotations

from importlib import import_module

try:
    from importlib.metadata import PackageNotFoundError, version as _version
    __version__ = _version("drs-smoother")
except PackageNotFoundError:             # run from a source tree that is not installed
    __version__ = "0.0.0+unknown"

_EXPORTS = {
    # logs and the simulator
    "WalkingLog": "logs", "read_log": "logs", "write_log": "logs",
    "SimConfig": "sim", "simulate": "sim",
    # the filter, on a log and streaming
    "FilterConfig": "inekf", "InitialState": "inekf", "FilterResult": "inekf", "run_filter": "inekf",
    "OnlineFilter": "inekf", "OnlineEstimate": "inekf", "SensorSetup": "inekf.setup", "log_events": "inekf.events", "send": "inekf.filter",
    # the smoothers
    "SmootherConfig": "smoother.graph", "smooth_batch": "smoother.batch", "SmootherResult": "smoother.batch",
    "smooth_fixed_lag": "smoother.fixed_lag", "OnlineFixedLag": "smoother.fixed_lag",
    # a case end to end (read, check, estimate, write the CSV and its sidecar) and the options
    "EstimationCase": "pipeline", "EstimationRun": "pipeline", "run_estimation": "pipeline",
    "Variant": "options", "ContactPolicy": "options", "SmootherMode": "options", "EstimatesOutput": "options",
    "Covariances": "options", "BatchStats": "smoother.stats", "FixedLagStats": "smoother.stats",
    # estimates and their scores
    "Estimate": "estimates", "read_estimate_csv": "estimates", "write_estimate_csv": "estimates",
    "estimate_errors": "evaluation", "summarize": "evaluation", "trajectory_metrics": "evaluation",
    "DrsError": "errors",
}
__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str):
    """The public names, imported from their modules on first use (PEP 562)."""
    if name not in _EXPORTS:
        raise AttributeError(f"module 'drs_smoother' has no attribute '{name}'")
    value = getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
