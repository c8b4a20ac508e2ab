"""Whether to estimate the IMU's biases on a log: two models, and the log's own data decide.

Bias states cost accuracy where the IMU has no bias to find (they take up part of every
correction; on a static floor the yaw-axis gyro bias is unobservable and absorbs model errors) and
gain it where it has one. Neither choice is right for every log, so the command line's default
runs both filters and keeps the model the data favour:

1. A still start (still_start.py) gives the biases it can tell: both models start from them (the
   bias-free model runs on the IMU with them subtracted, the bias model takes them as its prior
   with their std).
2. Each filter's innovation log-likelihood over the log is the marginal likelihood of the data
   under its model, the bias prior integrated out, if the model is right. On a real log it is not
   (kinematic and timing errors make the innovations correlated), and six bias states that random-walk
   fit such errors: on GTSAM's staircase (no still start) the bias model is +12.8 ahead and ends
   1.23 m from gtsam.LeggedInvariantEKF's displacement, the bias-free one 0.24 m. So the bias model
   must also pay the BIC's price of its parameters, (6/2) ln(n) for n IMU samples (21-24 on 12 s
   logs; never below log(20), a Bayes factor of 20). Measured leads: bias-free simulated logs -30 to
   -3; the iCub walk (still start) +41, kept; simulated constant biases of 0.005 rad/s, 0.05 m/s^2
   about +630.

Measured against holding the bias states until the bias-free filter's attitude std has converged
(tilt and yaw std below 2 deg, then released with their prior): on four 30 s logs with constant
biases (ship, ship 120 deg off, platform) holding gave yaw RMSE after 10 s of 0.79/0.44/0.85/0.27
deg, estimating from the start 0.69/0.58/0.65/0.27 deg (bias-free filter: 1.27/1.22/1.39/1.21);
on bias-free logs the choice keeps the bias-free model either way. Not holding is the simpler
and, on the whole, the better; the likelihood, not the hold, keeps a large initial error from
costing accuracy on a bias-free log.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .inekf.config import FilterConfig, InitialState, default_initial_state, resolve_noise
from .streams import WalkingLog
from .still_start import StillStart, find_still_start

LOG_BAYES_FACTOR = math.log(20.0)
N_BIAS_PARAMS = 6


def keep_threshold(n_imu: int) -> float:
    """The bias model's log-likelihood lead needed to keep it: the BIC's (k/2) ln(n), k = 6 bias
    parameters, n IMU samples, never below log(20) (module docstring)."""
    return max(LOG_BAYES_FACTOR, 0.5 * N_BIAS_PARAMS * math.log(max(n_imu, 1)))


@dataclass
class BiasChoice:
    """The model kept and what it rests on."""

    estimate_bias: bool
    log: WalkingLog                 # the log the estimators run on (bias-free: the still start's biases subtracted)
    config: FilterConfig            # estimate_bias set
    init: InitialState | None       # the initial state (the bias model: the still start's biases and prior)
    result: object                  # the kept model's filter.FilterResult
    loglik_no_bias: float
    loglik_bias: float
    still: StillStart | None
    still_note: str
    threshold: float                # the lead kept above (keep_threshold)

    def note(self) -> str:
        d = self.loglik_bias - self.loglik_no_bias
        kept = ("IMU biases estimated" if self.estimate_bias else "no bias states")
        why = (f"the bias model's innovation log-likelihood {d:+.1f} against the bias-free model's "
               f"(kept above {self.threshold:+.1f})")
        return f"{kept}: {why}; {self.still_note} (--bias or --no-bias to choose)"


def choose_bias_model(log: WalkingLog, config: FilterConfig, init: InitialState | None = None,
                      progress=None, states_at_kinematics: bool = False, keeper=None) -> BiasChoice:
    """Run the bias-free and the bias filter on `log` (one trial; init: the caller's initial state
    without biases, None for the command line's start) and keep the one the data favour (module
    docstring). config's estimate_bias is ignored; its other settings are both runs'.
    states_at_kinematics: both runs keep them (the kept run is then a smoother's front end) and run on one
    computation of the log's kinematics, which the kept run's result keeps (FilterResult.kinematics).
    keeper: makes each run's run_filter keeper (fixed_lag.WindowStates: the kept run is a fixed-lag front end)."""
    from .inekf.filter import run_filter
    from .inekf.inputs import kinematics_from_log
    noise = resolve_noise(log, config)
    kin = kinematics_from_log(log, noise["encoder"]) if states_at_kinematics else None
    still, still_note = find_still_start(log, noise["gyro_bias"], noise["accel_bias"], config.init_std["ba"])
    free_log = log if still is None else corrected_log(log, still)
    free_cfg = replace(config, estimate_bias=False)
    free = run_filter(free_log, free_cfg, init, progress=_stage(progress, "bias-free model"), kinematics=kin,
                      states_at_kinematics=states_at_kinematics, keeper=keeper() if keeper else None)
    bias_cfg = replace(config, estimate_bias=True)
    bias_init = bias_initial_state(log, bias_cfg, init, still)
    biased = run_filter(log, bias_cfg, bias_init, progress=_stage(progress, "bias model"), kinematics=kin,
                        states_at_kinematics=states_at_kinematics, keeper=keeper() if keeper else None)
    ll_free, ll_bias = free.stats.innovation_log_likelihood(), biased.stats.innovation_log_likelihood()
    threshold = keep_threshold(len(log.imu.t))
    if ll_bias - ll_free > threshold:
        return BiasChoice(True, log, bias_cfg, bias_init, biased, ll_free, ll_bias, still, still_note, threshold)
    return BiasChoice(False, free_log, free_cfg, init, free, ll_free, ll_bias, still, still_note, threshold)


def corrected_log(log: WalkingLog, still: StillStart) -> WalkingLog:
    """The log with the still start's biases subtracted from every IMU sample."""
    imu = replace(log.imu, gyro_base=log.imu.gyro_base - still.gyro_bias,
                  accel_base=log.imu.accel_base - still.accel_bias)
    return replace(log, imu=imu)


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


def _stage(progress, name: str):
    return None if progress is None else (lambda what, f: progress(f"{name}: {what}", f))
