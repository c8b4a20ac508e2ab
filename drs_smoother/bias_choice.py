"""Whether to estimate the IMU's biases on a log: two models, and the log's own data decide.

Bias states cost accuracy where the IMU has no bias to find (they take up part of every
correction; on a static floor the yaw-axis gyro bias is unobservable and absorbs model errors) and
gain it where it has one. Neither choice is right for every log, so the command line's default
runs both filters and keeps the model the data favour:

1. A still start (still_start.py) gives the biases it can tell: both models start from them (the
   bias-free model runs on the IMU with them subtracted, the bias model takes them as its prior
   with their std).
2. The bias-free model runs first. Its attitude std tells when the attitude has converged
   (`release_time`); the bias model's states are held until then (FilterConfig.bias_release_s),
   so a large initial attitude error is corrected as the seed's filter corrects it, not absorbed
   as a bias.
3. Each filter's innovation log-likelihood over the log is the marginal likelihood of the data
   under its model (the bias prior integrated out: the extra states pay for themselves). The bias
   model is kept when it is higher by more than log(20) (a Bayes factor of 20, "strong" evidence).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .inekf.config import FilterConfig, InitialState, default_initial_state, resolve_noise
from .logs import WalkingLog
from .still_start import StillStart, find_still_start

LOG_BAYES_FACTOR = math.log(20.0)
TILT_CONVERGED_RAD = math.radians(2.0)      # the attitude has converged: tilt std below this, and
YAW_CONVERGED_RAD = math.radians(2.0)       # yaw std below this or no longer falling
YAW_STILL_FALLING = 0.9                     # ... (falling: below this fraction of its value 1 s before)


@dataclass
class BiasChoice:
    """The model kept and what it rests on."""

    estimate_bias: bool
    log: WalkingLog                 # the log the estimators run on (bias-free: the still start's biases subtracted)
    config: FilterConfig            # estimate_bias and bias_release_s set
    init: InitialState | None       # the initial state (the bias model: the still start's biases and prior)
    result: object                  # the kept model's filter.FilterResult
    loglik_no_bias: float
    loglik_bias: float
    release_s: float | None
    still: StillStart | None
    still_note: str

    def note(self) -> str:
        d = self.loglik_bias - self.loglik_no_bias
        kept = ("IMU biases estimated" if self.estimate_bias else "no bias states")
        why = (f"the bias model's innovation log-likelihood {d:+.1f} against the bias-free model's "
               f"(kept above {LOG_BAYES_FACTOR:+.1f})")
        held = (f"; bias states held until the attitude converged at {self.release_s:.2f} s"
                if self.estimate_bias and self.release_s is not None else "")
        return f"{kept}: {why}{held}; {self.still_note} (--bias or --no-bias to choose)"


def choose_bias_model(log: WalkingLog, config: FilterConfig, init: InitialState | None = None,
                      progress=None) -> BiasChoice:
    """Run the bias-free and the bias filter on `log` (one trial; init: the caller's initial state
    without biases, None for the command line's start) and keep the one the data favour (module
    docstring). config's estimate_bias is ignored; its cov_every and std_every are the runs' (the std at
    least every 10 ms, for the release time)."""
    from .inekf.filter import run_filter
    noise = resolve_noise(log, config)
    still, still_note = find_still_start(log, noise["gyro_bias"], noise["accel_bias"], config.init_std["ba"])
    free_log = log if still is None else corrected_log(log, still)
    free_cfg = replace(config, estimate_bias=False, bias_release_s=None)
    every = min(config.cov_every if config.std_every is None else config.std_every, _std_every(log))
    free = run_filter(free_log, replace(free_cfg, std_every=every), init, progress=_stage(progress, "bias-free model"))
    release = None if still is not None else release_time(free.t_std, free.std_world[0])
    bias_cfg = replace(config, estimate_bias=True, bias_release_s=release)
    bias_init = bias_initial_state(log, bias_cfg, init, still)
    biased = run_filter(log, replace(bias_cfg, std_every=every), bias_init, progress=_stage(progress, "bias model"))
    ll_free, ll_bias = free.stats.innovation_log_likelihood(), biased.stats.innovation_log_likelihood()
    keep = bool(ll_bias - ll_free > LOG_BAYES_FACTOR)
    if keep:
        return BiasChoice(True, log, bias_cfg, bias_init, biased, ll_free, ll_bias, release, still, still_note)
    return BiasChoice(False, free_log, free_cfg, init, free, ll_free, ll_bias, release, still, still_note)


def corrected_log(log: WalkingLog, still: StillStart) -> WalkingLog:
    """The log with the still start's biases subtracted from every IMU sample."""
    imu = replace(log.imu, gyro_base=log.imu.gyro_base - still.gyro_bias,
                  accel_base=log.imu.accel_base - still.accel_bias)
    out = replace(log, imu=imu)
    out._robot = log._robot
    return out


def bias_initial_state(log: WalkingLog, config: FilterConfig, init: InitialState | None,
                       still: StillStart | None) -> InitialState:
    """The bias model's initial state: `init` (or the command line's start) with the still start's
    biases and their covariance, else zero biases with config.init_std's prior."""
    from .inekf.config import with_bias_prior
    base = init if init is not None else default_initial_state(log, replace(config, estimate_bias=False), False)
    out = with_bias_prior(base, config)
    if still is not None:
        P0 = out.P0.copy()
        P0[:, 9:12, 9:12] = np.diag(still.gyro_bias_std ** 2)
        P0[:, 12:15, 12:15] = still.accel_bias_cov
        out = replace(out, P0=P0, bias=np.broadcast_to(np.r_[still.gyro_bias, still.accel_bias], (P0.shape[0], 6)).copy())
    return out


def release_time(t_std: np.ndarray, std_world: np.ndarray) -> float:
    """The first time at which a filter's attitude has converged (module constants): tilt std below
    TILT_CONVERGED_RAD and yaw std below YAW_CONVERGED_RAD or no longer falling (on a static floor it
    never converges). std_world: (S, >= 3) world-frame std of [dtheta, ...] at t_std; the log's end
    when it never converges."""
    tilt, yaw = np.maximum(std_world[:, 0], std_world[:, 1]), std_world[:, 2]
    before = np.interp(t_std - 1.0, t_std, yaw, left=np.inf)
    ok = (tilt < TILT_CONVERGED_RAD) & ((yaw < YAW_CONVERGED_RAD) | ((t_std - t_std[0] >= 1.0)
                                                                     & (yaw > YAW_STILL_FALLING * before)))
    hit = np.flatnonzero(ok)
    return float(t_std[hit[0]] if len(hit) else t_std[-1])


def _std_every(log: WalkingLog) -> int:
    """The std kept about every 10 ms."""
    rate = 1.0 / max(float(np.median(np.diff(log.imu.t))), 1e-6) if len(log.imu.t) > 1 else 100.0
    return max(1, int(rate / 100))


def _stage(progress, name: str):
    return None if progress is None else (lambda what, f: progress(f"{name}: {what}", f))
