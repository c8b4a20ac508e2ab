"""The contact probability (FilterConfig.contact_probability, `--contact-probability`): Bayes' rule between a
foot that stays and one that slips, against a direct evaluation of the two Gaussian densities; the force prior
at the trigger's thresholds; foot_force.csv read as a stream (the streaming call equals the log runner, and
without the contact probability the forces change nothing)."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from drs_smoother.errors import DrsError, SettingError
from drs_smoother.inekf import FilterConfig, OnlineFilter, run_filter
from drs_smoother.inekf.filter import log_events, send
from drs_smoother.inekf.contact_models.contact_probability import prior_of_force as contact_prior_of_force
from drs_smoother.inekf.contact_models.contact_probability import probability as contact_probability
from drs_smoother.logs import read_log
from filter_helpers import streamed_estimates

ICUB = Path(__file__).resolve().parents[1] / "data" / "icub-walk-1m"


def _gauss3(u_sq, var):
    return np.exp(-0.5 * u_sq / var) / (2 * np.pi * var) ** 1.5


@pytest.mark.parametrize("speed", [0.0, 0.1, 0.3, 0.8, 2.0, 40.0])
@pytest.mark.parametrize("prior", [0.05, 0.5, 0.9, 0.99])
def test_the_probability_is_bayes_rule_over_two_gaussians(speed, prior):
    var_stance, var_slip = 0.3 ** 2, 1.0 ** 2
    u = np.array([speed, -0.5 * speed, 0.25 * speed])          # a 3-D velocity; only its norm matters
    u_sq = float(u @ u)
    stay, slip = prior * _gauss3(u_sq, var_stance), (1 - prior) * _gauss3(u_sq, var_stance + var_slip)
    expected = stay / (stay + slip) if stay + slip > 0 else 0.0
    assert contact_probability(u_sq, var_stance, var_slip, prior) == pytest.approx(expected, abs=1e-12)


def test_the_force_prior_is_a_logistic_between_the_thresholds():
    on, off, prior = 150.0, 120.0, 0.999
    assert contact_prior_of_force(on, on, off, prior) == pytest.approx(prior / (1 + np.exp(-2)))      # 0.88
    assert contact_prior_of_force(off, on, off, prior) == pytest.approx(prior / (1 + np.exp(2)))      # 0.12
    assert contact_prior_of_force(135.0, on, off, prior) == pytest.approx(0.5 * prior)
    assert contact_prior_of_force(333.0, on, off, prior) == pytest.approx(prior, rel=1e-8)
    assert contact_prior_of_force(0.0, on, off, prior) == 0.01 and contact_prior_of_force(-1e6, on, off, prior) == 0.01
    assert contact_prior_of_force(np.nan, on, off, 0.7) == 0.7          # no reading: the prior
    assert contact_prior_of_force(333.0, 0.0, 0.0, 0.7) == 0.7          # no thresholds: the prior


def test_settings_are_checked():
    for kw in ({"stance_speed_std_m_s": 0.0}, {"slip_speed_std_m_s": -1.0}, {"contact_prior": 1.0},
               {"slip_density_m_s_sqrt_hz": 0.0}, {"foot_force_max_gap_s": -0.1},
               {"contact_force_on_n": 100.0}, {"contact_force_on_n": 100.0, "contact_force_off_n": 120.0}):
        with pytest.raises(SettingError):
            FilterConfig(**kw)


def _icub():
    return read_log(ICUB).without_groundtruth()


def test_without_the_probability_the_forces_change_nothing():
    """The iCub walk with and without its foot_force.csv (read as a stream either way): the same estimate."""
    log = _icub()
    assert log.foot_force is not None
    cfg = FilterConfig(estimate_bias=False)
    a, b = run_filter(log, cfg), run_filter(replace(log, foot_force=None), cfg)
    assert np.array_equal(a.p, b.p) and np.array_equal(a.R, b.R)


def test_the_streaming_call_equals_the_log_runner_and_the_thresholds_come_from_the_log():
    """add_foot_force as the log's rows arrive (joints through add_joints) gives the log runner's estimate, which
    takes the thresholds from the log's contact trigger (the standing weight's 150 / 120 N on the iCub); the
    forces move it."""
    log = _icub()
    cfg = FilterConfig(estimate_bias=False, contact_probability=True)
    ref = run_filter(log, cfg)
    assert ref.stats.contacts_doubted >= 0
    given = replace(cfg, contact_force_on_n=150.0, contact_force_off_n=120.0)
    f = OnlineFilter(log.metadata, given, robot=log.robot_model())
    seen_t, seen_p, _ = streamed_estimates(f, log)
    assert len(seen_t) > 0.8 * len(ref.t)
    np.testing.assert_allclose(seen_p, ref.p[0, np.searchsorted(ref.t, seen_t)], atol=1e-9)
    assert f.stats.contacts_doubted == ref.stats.contacts_doubted
    unforced = run_filter(replace(log, foot_force=None), cfg)
    assert not np.allclose(unforced.p, ref.p, atol=1e-6)
    with pytest.raises(DrsError, match="add_foot_force: force_n"):
        f.add_foot_force(100.0, [1.0, 2.0, 3.0])


def test_streaming_without_thresholds_is_refused_and_the_metadatas_are_taken():
    """A streamed force needs the thresholds: refused in one line without them; metadata.json's "contact_force"
    gives them (SensorSetup.contact_force); a log streamed by replay takes its trigger's."""
    from drs_smoother.replay import make_estimator
    log = _icub()
    cfg = FilterConfig(estimate_bias=False, contact_probability=True)
    f = OnlineFilter(log.metadata, cfg, robot=log.robot_model())
    with pytest.raises(SettingError, match="contact_force_on_n"):
        f.add_foot_force(0.0, [300.0, 10.0])
    meta = replace(log.metadata, extra={**log.metadata.extra, "contact_force": {"on_n": 90, "off_n": 60}})
    g = OnlineFilter(meta, cfg, robot=log.robot_model())
    assert (g.config.contact_force_on_n, g.config.contact_force_off_n) == (90.0, 60.0)
    g.add_foot_force(0.0, [300.0, np.nan])
    from drs_smoother.inekf.setup import SensorSetup
    with pytest.raises(DrsError, match="SensorSetup.contact_force: metadata.json: 'contact_force' must be"):
        OnlineFilter(SensorSetup(("left", "right"), contact_force={"on": 90}), cfg)
    r = make_estimator(log, "filter", cfg)
    assert (r.config.contact_force_on_n, r.config.contact_force_off_n) == (150.0, 120.0)


def test_the_stance_variance_is_the_robots_own_and_a_plain_walk_is_seldom_doubted():
    """On a plain simulated walk the running stance variance settles at the soles' own speed noise (its median
    speed about 0.46 m/s: a per-axis variance of a few 0.01 m^2/s^2), not at a first raw difference, and under
    1 % of the measured contacts are doubted."""
    from drs_smoother.sim import SimConfig, simulate
    log = simulate(SimConfig(duration_s=6.0, seed=3))[0].without_groundtruth()
    f = OnlineFilter(log.metadata, FilterConfig(estimate_bias=False, contact_probability=True), robot=log.robot_model())
    times, kinds, rows = log_events(log, log.joints.t)
    early = None
    for t, kind, r in zip(times.tolist(), kinds.tolist(), rows.tolist()):
        send(f, log, t, kind, r)
        if early is None and t > log.imu.t[0] + 1.0 and f.registers is not None:
            early = float(f.registers.stance[0, 0])
    f.flush()
    final = float(f.registers.stance[0, 0])
    assert 0.005 < final < 0.3 and 0.005 < early < 0.5, (early, final)
    assert f.stats.contacts_doubted < 0.01 * f.stats.updates_position


def test_the_smoothers_slip_variance_sums_the_filters_intervals():
    """graph.slip_variance over (t0, t1]: (1 - p_j) slip_density^2 (t_j - t_{j-1}) for the samples t0 < t_j <= t1,
    the filter's inflation at each of them (dt since the previous sample)."""
    from drs_smoother.smoother.graph import slip_variance
    t = np.array([0.0, 0.004, 0.009, 0.012, 0.020, 0.024])
    p = np.array([[1, 1], [0.5, 1], [1, 0.2], [0.9, 1], [0.0, 1], [1, 1]], float)
    expected = 4.0 * ((1 - 1.0) * 0.005 + (1 - 0.9) * 0.003 + (1 - 0.0) * 0.008)
    assert slip_variance(t, p, 0.004, 0.020, 0, 2.0) == pytest.approx(expected)
    assert slip_variance(t, p, 0.0, 0.004, 1, 2.0) == 0.0 and slip_variance(t, p, 0.009, 0.012, 1, 2.0) == 0.0
    assert slip_variance(t, p, 0.004, 0.009, 1, 2.0) == pytest.approx(4.0 * 0.8 * 0.005)


def test_trials_in_lockstep_are_independent_runs():
    """Two trials in lockstep (run_filter with M = 2) give each trial's single run: the stance variance is kept
    per trial."""
    from drs_smoother.inekf.config import InitialState, default_initial_state
    from drs_smoother.sim import SimConfig, simulate
    log = simulate(SimConfig(duration_s=4.0, seed=2))[0].without_groundtruth()
    cfg = FilterConfig(estimate_bias=False, contact_probability=True)
    one = default_initial_state(log, cfg, False)
    two = InitialState(np.repeat(one.R, 2, 0), np.stack([one.v[0], one.v[0] + 0.3]), np.repeat(one.p, 2, 0),
                       np.repeat(one.P0, 2, 0))
    both = run_filter(log, cfg, two)
    for m in range(2):
        single = run_filter(log, cfg, InitialState(two.R[m:m + 1], two.v[m:m + 1], two.p[m:m + 1], two.P0[m:m + 1]))
        np.testing.assert_allclose(both.p[m], single.p[0], atol=1e-12)
