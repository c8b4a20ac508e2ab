"""What a smoother run did: the graph's factor counts, the solver's figures and the time spent, typed
per mode (BatchStats, FixedLagStats), each with the one-line summary a command prints."""
from __future__ import annotations

from dataclasses import dataclass

from ..inekf.stats import FilterStats


@dataclass
class GraphCounts:
    """Keyframes and factors of a keyframe graph (kinematics_readings: the readings its leg-kinematics
    factors stand for; kinematics_unused: readings no factor used)."""

    keyframes: int = 0
    imu: int = 0
    kinematics: int = 0
    kinematics_readings: int = 0
    kinematics_unused: int = 0
    orientation: int = 0
    switch: int = 0
    foot_motion: int = 0
    camera: int = 0
    flat_foot: int = 0          # sole-orientation (flat-foot) factors (SmootherConfig.flat_feet)


@dataclass
class SmootherStats(GraphCounts):
    """Both modes: the counts, the front end's FilterStats and the time (s) spent in the front end,
    building the graph and in all."""

    front_end: FilterStats | None = None
    front_end_s: float = 0.0
    graph_s: float = 0.0
    total_s: float = 0.0
    front_end_given: bool = False       # the front end's run was the caller's (the bias choice's kept run)

    def summary(self) -> str:
        front = "the bias choice's run, " if self.front_end_given else ""
        return (f"{self.keyframes} keyframes, front end {front}{self.front_end_s:.1f} s, graph {self.graph_s:.1f} s, "
                f"{self._work()}")

    def notes(self) -> list[str]:
        return []

    def _work(self) -> str:
        return ""


@dataclass
class BatchStats(SmootherStats):
    """The batch smoother: Levenberg-Marquardt's figures (errors are GTSAM's graph error, 0.5 sum of
    squared whitened residuals), the time of the kinematics, the solve and the covariances; passes 2 when
    it solved twice from a wide start (first_final_error: the first solve's)."""

    method: str = "Levenberg-Marquardt"
    initial_error: float = 0.0
    final_error: float = 0.0
    iterations: int = 0
    converged: bool = False
    final_lambda: float = 0.0
    relative_tolerance: float = 0.0
    max_iterations: int = 0
    kinematics_s: float = 0.0
    optimize_s: float = 0.0
    covariance_s: float = 0.0
    passes: int = 1
    first_final_error: float | None = None

    def _work(self) -> str:
        return (f"{self.iterations} Levenberg-Marquardt iterations (error {self.initial_error:.4g} -> "
                f"{self.final_error:.4g}), solve {self.optimize_s:.1f} s, covariances {self.covariance_s:.1f} s")

    def notes(self) -> list[str]:
        out = []
        if self.passes == 2:
            out.append(f"the start's position prior is wide (the log observes the position): solved twice, the "
                       f"second time with the front end restarted from the first solve's start (final error "
                       f"{self.first_final_error:.4g} -> {self.final_error:.4g})")
        if not self.converged and self.iterations >= self.max_iterations:
            out.append(f"Levenberg-Marquardt stopped at its {self.iterations}-iteration cap before converging "
                       f"(relative decrease still above {self.relative_tolerance:g})")
        elif not self.converged:
            out.append(f"Levenberg-Marquardt stopped after {self.iterations} iterations: no step, however damped, "
                       f"lowered the error {self.final_error:.4g} (not converged)")
        return out


@dataclass
class FixedLagStats(SmootherStats):
    """The fixed-lag smoother: its lag, which estimate it reports (options.EstimatesOutput), the time of
    its window updates (sum, mean, 99th percentile, max), iSAM2 iterations per update and how many
    times the window restarted on the front end's prior."""

    lag_s: float = 0.0
    estimates: str = "online"
    fixed_lag_s: float = 0.0
    update_mean_s: float = 0.0
    update_p99_s: float = 0.0
    update_max_s: float = 0.0
    iterations_mean: float = 0.0
    iterations_max: int = 0
    restarts: int = 0

    def _work(self) -> str:
        return (f"lag {self.lag_s:g} s, {self.restarts} window restarts, update mean {1e3 * self.update_mean_s:.1f} ms, "
                f"p99 {1e3 * self.update_p99_s:.1f} ms, max {1e3 * self.update_max_s:.1f} ms, "
                f"{self.iterations_mean:.2f} iterations per update")
