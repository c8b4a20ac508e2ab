"""The right-invariant EKF on SE_K(3) for walking on dynamic rigid surfaces, and its baselines."""
from .filter import VARIANTS, FilterConfig, FilterResult, InitialState, run_filter  # noqa: F401
from .online import OnlineEstimate, OnlineFilter  # noqa: F401
