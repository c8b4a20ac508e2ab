"""The contact probability (FilterConfig.contact_probability): whether a measured contact stays or slips, by
Bayes' rule on its sole's velocity relative to the surface, with a prior from the foot's normal force, and the
process noise a doubted contact point gets. Compiled; the kinematics update (kinds/kinematics.py) calls it with
the state, the soles' rates and the registers.

- stays: the sole's velocity u ~ N(0, var_stance I), slips: u ~ N(0, (var_stance + var_slip) I) (3-D);
- var_stance: the running mean of the measured soles' squared speed per axis (less the velocity estimate's
  variance, weighted by the probability of staying; about STANCE_TAU_S), at least the floor, plus the velocity
  estimate's variance;
- the prior: FilterConfig.contact_prior times a logistic of the normal force between the contact thresholds;
- the noise: (1 - p) slip_density^2 dt per axis on the contact point (a slipping point's random walk)."""
from __future__ import annotations

import numpy as np

from ...numba_cache import njit

STANCE_TAU_S = 2.0          # the stance speed variance: a running mean over about this time
DOUBTED = 0.5               # a measured contact whose probability is below this is counted as doubted


@njit(cache=True, internal=True)
def prior_of_force(force_n, on_n, off_n, prior):
    """P(contact) of a foot before its sole's speed: `prior` (a foot that stays) times a logistic of its normal
    force (N) centred between the contact thresholds, 0.88 at on_n and 0.12 at off_n, at least 0.01; `prior`
    alone without a force (NaN) or thresholds (on_n 0)."""
    if on_n <= 0.0 or not np.isfinite(force_n):
        return prior
    x = (force_n - 0.5 * (on_n + off_n)) / (0.25 * (on_n - off_n))
    p = 1.0 / (1.0 + np.exp(-x)) if x > -700.0 else 0.0
    return max(prior * p, 0.01)


@njit(cache=True, internal=True)
def probability(speed_sq, var_stance, var_slip, prior):
    """P(the foot stays | its sole's squared speed relative to the surface, m^2/s^2) by Bayes' rule: the sole's
    velocity ~ N(0, var_stance I) when it stays, N(0, (var_stance + var_slip) I) when it slips (3-D), `prior` the
    probability of staying before the speed."""
    v_slip = var_stance + var_slip
    # log of the slip's likelihood over the stance's
    log_ratio = 0.5 * speed_sq * (1.0 / var_stance - 1.0 / v_slip) - 1.5 * np.log(v_slip / var_stance)
    if log_ratio > 700.0:
        return 0.0
    return prior / (prior + (1.0 - prior) * np.exp(log_ratio))


@njit(cache=True, internal=True)
def sole_speed_sq(R_world_base, v_world, p_world, w_base, h_base, h_rate_base, v_ref_of_point):
    """The squared speed (m^2/s^2) of a sole relative to a reference velocity field: v + R (w x h + h_rate) -
    v_ref(p + R h) (world), w the bias-corrected angular velocity (base frame), h, h_rate the sole's position
    and rate in the base frame; v_ref_of_point (3, 4): [v0 | W] with v_ref(x) = v0 + W x."""
    u = np.cross(w_base, h_base) + h_rate_base
    sole = np.empty(3)
    for i in range(3):
        sole[i] = p_world[i] + R_world_base[i, 0] * h_base[0] + R_world_base[i, 1] * h_base[1] + \
            R_world_base[i, 2] * h_base[2]
    total = 0.0
    for i in range(3):
        vel = v_world[i] - v_ref_of_point[i, 0]
        for c in range(3):
            vel += R_world_base[i, c] * u[c] - v_ref_of_point[i, 1 + c] * sole[c]
        total += vel * vel
    return total


@njit(cache=True, internal=True)
def stance_weight(dt_s, weight_sum):
    """The running stance variance's weight of a sample of probability 1 (the weights so far weight_sum, this
    one's included): the mean over the first samples, an exponential forgetting over STANCE_TAU_S after."""
    return max(dt_s / (dt_s + STANCE_TAU_S), 1.0 / weight_sum) if weight_sum > 0.0 else 0.0
