"""Multi-contact filtering (`--contacts all`): column augmentation, marginalisation, the schedule, accuracy."""
import numpy as np
import pytest

from drs_smoother.inekf import FilterConfig, run_filter
from drs_smoother.inekf.contact_models.columns import contact_schedule
from drs_smoother.inekf.state import FilterState, add_contact, remove_contact, sl_d
from drs_smoother.lie import so3_exp
from drs_smoother.smoother.batch import smooth_batch
from drs_smoother.smoother.graph import SmootherConfig
from conftest import SEEDS
from filter_helpers import errors, rms, seed_initial_state


def _random_state(rng, K, with_bias):
    n = 9 + 3 * K + (6 if with_bias else 0)
    A = rng.normal(size=(n, n))
    return FilterState(so3_exp(rng.normal(size=3))[None], rng.normal(size=(1, 3)), rng.normal(size=(1, 3)),
                       rng.normal(size=(1, K, 3)), rng.normal(size=(1, 6)) if with_bias else None,
                       (A @ A.T + n * np.eye(n))[None])


@pytest.mark.parametrize("with_bias", [False, True])
def test_touchdown_augmentation_is_the_linearised_map_of_d_equals_p_plus_R_h(with_bias):
    """The new column's covariance equals the Monte Carlo covariance of d = p + R h under the
    right-invariant errors of (R, p) and the kinematics noise, with the biases kept last."""
    rng = np.random.default_rng(0)
    st = _random_state(rng, 2, with_bias)
    st.P *= 1e-6                                  # small errors: first order holds
    h, cov_h = rng.normal(size=3), np.diag([1e-6, 2e-6, 3e-6])
    old = st.copy()
    add_contact(st, h, cov_h)
    assert st.n_contacts == 3 and st.dim == old.dim + 3
    np.testing.assert_allclose(st.d[0, 2], old.p[0] + old.R[0] @ h)
    # right-invariant error of d_new: xi_d = d^ - Exp(xi_R) d (first order: xi_p + R^ h~)
    N = 20000
    xi = rng.multivariate_normal(np.zeros(old.dim), old.P[0], size=N)
    noise = rng.multivariate_normal(np.zeros(3), cov_h, size=N)
    R_true = np.swapaxes(so3_exp(xi[:, :3]), -1, -2) @ old.R[0]          # X^ = Exp(xi) X
    # p_true from xi_p = p^ - Exp(xi_R) p  (first order)
    p_true = np.einsum("nij,nj->ni", np.swapaxes(so3_exp(xi[:, :3]), -1, -2), old.p[0] - xi[:, 6:9])
    d_true = p_true + np.einsum("nij,nj->ni", R_true, h - noise)        # the reading h = h_true + noise
    xi_d = st.d[0, 2] - np.einsum("nij,nj->ni", so3_exp(xi[:, :3]), d_true)
    emp = np.cov(np.hstack([xi[:, :9], xi_d]).T)
    idx = np.r_[0:9, sl_d(2)]
    np.testing.assert_allclose(st.P[0][np.ix_(idx, idx)], emp, atol=5e-7, rtol=0.05)
    # everything that was there is unchanged, biases included
    keep = np.arange(old.dim)
    keep_new = np.r_[0:9 + 6, 18:st.dim] if with_bias else np.arange(old.dim)
    np.testing.assert_array_equal(st.P[0][np.ix_(keep_new, keep_new)], old.P[0][np.ix_(keep, keep)])


def test_liftoff_marginalises_the_column():
    rng = np.random.default_rng(1)
    st = _random_state(rng, 3, True)
    old = st.copy()
    remove_contact(st, 1)
    keep = np.r_[0:12, 15:old.dim]
    np.testing.assert_array_equal(st.P[0], old.P[0][np.ix_(keep, keep)])
    np.testing.assert_array_equal(st.d[0], old.d[0, [0, 2]])
    np.testing.assert_array_equal(st.bias, old.bias)
    assert st.n_contacts == 2 and st.dim == old.dim - 3


def test_schedule_adds_at_touchdown_removes_at_liftoff_and_waits_for_missing_kinematics():
    t = np.arange(8) * 0.1
    flags = np.array([[1, 0], [1, 1], [1, 1], [0, 1], [0, 1], [1, 1], [1, 0], [1, 0]], bool)
    finite = np.ones((8, 2), bool)
    finite[5, 0] = False                           # foot 0's touchdown sample has no kinematics
    s = contact_schedule(t, t, flags, 0.0, finite)
    np.testing.assert_array_equal(s.has_column[:, 0], [1, 1, 1, 0, 0, 0, 1, 1])
    np.testing.assert_array_equal(s.has_column[:, 1], [0, 1, 1, 1, 1, 1, 0, 0])
    assert list(s.added(1)) == [1] and list(s.removed(3)) == [0] and list(s.added(6)) == [0]
    assert not s.measure[5, 0]
    assert s.n_touchdowns == 3 and s.n_liftoffs == 2


def test_all_contacts_policy_meets_the_seed_targets_on_the_biped(seed_runs):
    """On the biped (double support phases) the multi-contact filter converges like the seed's:
    both feet measured in double support, each column driven by its own foot's v~d. Measured over
    seeds 1-3 (RMS over seeds): v after 5 s 0.028 m/s, roll 0.055, pitch 0.067 deg after 5 s, yaw after
    10 s 0.41 deg; v over the seed's policy's 0.95-0.98 (bounds ~1.5x, the ratio 1.1)."""
    figs = []
    for seed in SEEDS:
        log = seed_runs.log(seed)
        res, support = seed_runs.filter(seed, contacts="all"), seed_runs.filter(seed)
        t, dv, rpy = errors(log, res)
        _, dv_s, _ = errors(log, support)
        figs.append((rms(dv[t >= 5]), rms(rpy[t >= 5, 0]), rms(rpy[t >= 5, 1]), rms(rpy[t >= 10, 2])))
        assert figs[-1][0] < 1.1 * rms(dv_s[t >= 5]), seed
        stats = res.stats
        assert stats.contacts.max_columns == 2 and stats.contacts.touchdowns > 10
        # more measurements (both feet in double support)
        assert stats.updates_position > support.stats.updates_position
    v, roll, pitch, yaw = np.sqrt(np.mean(np.square(figs), axis=0))
    assert v < 0.041 and roll < 0.083 and pitch < 0.10 and yaw < 0.62, (v, roll, pitch, yaw)


def test_smoother_with_the_multi_contact_graph(seed_runs):
    log = seed_runs.log(1)
    cfg = SmootherConfig(filter=FilterConfig(contacts="all"))
    res = smooth_batch(log, cfg, seed_initial_state(log, cfg.filter), covariances=False)
    truth_v = np.array([np.interp(res.t, log.groundtruth.t, log.groundtruth.v_world_base[:, c])
                        for c in range(3)]).T
    after = res.t >= 5.0
    v = rms(np.linalg.norm(res.v - truth_v, axis=1)[after])
    assert v < 0.03, v
    assert res.stats.switch == 0 and res.stats.kinematics_readings > 0.9 * res.stats.foot_motion
    assert res.stats.converged


def test_contact_policy_is_checked():
    """The library names its setting; the command line names the flag that sets it (cli.FLAG_OF)."""
    from drs_smoother.cli import FLAG_OF
    from drs_smoother.errors import SettingError
    with pytest.raises(SettingError, match="FilterConfig.contacts: unknown policy 'some'") as caught:
        FilterConfig(contacts="some")
    assert caught.value.named(FLAG_OF[caught.value.setting]).startswith("--contacts: unknown policy 'some'")

