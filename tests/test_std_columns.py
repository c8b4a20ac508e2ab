"""The estimate CSV's std_* columns against their own covariances, by independent code.

Filter: the std columns are the first-order map of the right-invariant covariance P_xi to the
world-frame errors [dtheta, dv, dp, dd (, bg, ba)]; the reference here is a Monte Carlo of that
map: xi ~ N(0, P_xi), truth X = Exp(xi)^-1 X^ (eta = X^ X^-1 = Exp(xi), by scipy.linalg.expm of
the hat matrix), world errors from their definitions (dtheta = Log(R^ R^T) by SciPy, dv = v^ - v,
...). P_xi is scaled by 1e-4 so that first order holds; the mapped std scales by 1e-2.
Smoother: the std columns against gtsam.Marginals of the optimised graph, mapped to world-frame
errors by a numerical Jacobian through GTSAM's own NavState retraction.
"""

import gtsam
import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from drs_smoother.estimates import STD_ORDER, read_estimate_csv, write_estimate_csv
from drs_smoother.inekf import FilterConfig, run_filter
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.smoother.batch import levenberg_marquardt, prepare, smooth_batch
from drs_smoother.smoother.graph import X as XKEY
from drs_smoother.smoother.graph import SmootherConfig
from helpers import numerical_jacobian

SCALE = 1e-4          # P_xi scaled down: first order holds to ~1e-3 relative
N_MC = 15000          # relative sampling error of a std: 1 / sqrt(2 N) = 0.6 %


@pytest.fixture(scope="module")
def log3():
    return simulate(SimConfig(duration_s=3.0, seed=9))[0]


def _skew(w):
    """(..., 3, 3) cross-product matrices."""
    S = np.zeros(w.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    return S - np.swapaxes(S, -1, -2)


def _monte_carlo_world_std(R, v, p, d, P, rng):
    """Empirical std of [dtheta, dv, dp, dd, e_b...] with [xi, e_b] ~ N(0, P), X = Exp(-xi) X^."""
    n = P.shape[0]
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    xi = rng.standard_normal((N_MC, n)) @ (V * np.sqrt(np.maximum(w, 0.0))).T
    M = np.zeros((N_MC, 6, 6))                       # SE_3(3): columns v, p, d
    M[:, :3, :3] = _skew(xi[:, 0:3])
    for c in range(3):
        M[:, :3, 3 + c] = xi[:, 3 + 3 * c:6 + 3 * c]
    X_hat = np.eye(6)
    X_hat[:3, :3], X_hat[:3, 3], X_hat[:3, 4], X_hat[:3, 5] = R, v, p, d
    X_true = expm(-M) @ X_hat                         # Exp(xi)^-1 X^
    R_t = X_true[:, :3, :3]
    err = np.concatenate([Rotation.from_matrix(R @ np.swapaxes(R_t, -1, -2)).as_rotvec(),
                          v - X_true[:, :3, 3], p - X_true[:, :3, 4], d - X_true[:, :3, 5],
                          xi[:, 12:]], axis=1)        # biases: e_b = b^ - b
    return err.std(axis=0), err


@pytest.mark.parametrize("with_bias", [False, True])
def test_filter_std_columns_match_a_monte_carlo_of_the_error_map(log3, tmp_path, with_bias):
    res = run_filter(log3, FilterConfig(estimate_bias=with_bias))
    n = 18 if with_bias else 12
    assert res.P_xi.shape[-1] == n and np.array_equal(res.t_cov, res.t)
    # the std columns as the CSV holds them
    est = read_estimate_csv(write_estimate_csv(res.estimate(), tmp_path / "est.csv"))
    names = STD_ORDER[:n]
    assert set(est.std) == set(names)
    rng = np.random.default_rng(19 + with_bias)
    worst, naive_gap = 0.0, 0.0
    for t_query in (0.3, 1.5, 2.95):
        i = int(np.searchsorted(res.t, t_query))
        assert np.all(np.isfinite(res.d[0, i]))
        columns = np.array([est.std[name][i] for name in names])
        mc, _ = _monte_carlo_world_std(res.R[0, i], res.v[0, i], res.p[0, i], res.d[0, i], SCALE * res.P_xi[0, i], rng)
        rel = np.abs(mc / (np.sqrt(SCALE) * columns) - 1.0)
        worst = max(worst, rel.max())
        # the test has power: the std of xi itself (no v^ x xi_R, p^ x xi_R terms) is far off
        naive_gap = max(naive_gap, np.max(np.abs(np.sqrt(np.diag(res.P_xi[0, i])) / columns - 1.0)))
    assert worst < 0.03, worst
    assert naive_gap > 0.2, naive_gap


# --------------------------------------------------------------------------- smoother

def _world_errors_of(nav_est: gtsam.NavState, nav_true: gtsam.NavState) -> np.ndarray:
    """[dtheta, dv, dp] (world, estimate minus truth) from their definitions."""
    R_e, R_t = nav_est.attitude().matrix(), nav_true.attitude().matrix()
    return np.concatenate([Rotation.from_matrix(R_e @ R_t.T).as_rotvec(),
                           nav_est.velocity() - nav_true.velocity(), nav_est.position() - nav_true.position()])


def test_smoother_std_columns_are_the_gtsam_marginals(log3, tmp_path):
    """smooth_batch's graph and values are not kept in its result: the graph is rebuilt with the
    same (deterministic) front end and optimised with the same Levenberg-Marquardt; its values must equal
    the result's keyframes, then gtsam.Marginals gives each keyframe's covariance in NavState
    tangent coordinates, mapped to [dtheta, dv, dp] by d(world error)/d(tangent) through
    NavState.retract (the chart the marginals are stated in)."""
    cfg = SmootherConfig()
    res = smooth_batch(log3, cfg)
    est = read_estimate_csv(write_estimate_csv(res.estimate(), tmp_path / "est.csv"))
    kg, _, _ = prepare(log3, cfg, None)
    values, _ = levenberg_marquardt(kg.graph, kg.values, cfg.max_iterations, cfg.relative_tolerance)
    marginals = gtsam.Marginals(kg.graph, values)
    K = len(res.t)
    assert len(est.t) == K
    worst = 0.0
    for k in (K // 3, K - 1):
        nav = values.atNavState(XKEY(k))
        np.testing.assert_allclose(nav.attitude().matrix(), res.R[k], atol=1e-12)
        np.testing.assert_allclose(nav.velocity(), res.v[k], atol=1e-12)
        np.testing.assert_allclose(nav.position(), res.p[k], atol=1e-12)
        C = marginals.marginalCovariance(XKEY(k))
        J = numerical_jacobian(lambda delta: -_world_errors_of(nav, nav.retract(delta)), np.zeros(9), eps=1e-6)
        C_world = J @ C @ J.T                          # truth = nav.retract(delta): error = -f(delta)
        ref = np.sqrt(np.diag(C_world))
        columns = np.array([est.std[name][k] for name in STD_ORDER[:9]])
        worst = max(worst, np.max(np.abs(columns / ref - 1.0)))
        # the support point: a Point3, world-frame tangent
        key = int(kg.d_key_of[k])
        assert key >= 0
        ref_d = np.sqrt(np.diag(marginals.marginalCovariance(key)))
        np.testing.assert_allclose([est.std[name][k] for name in ("dx", "dy", "dz")], ref_d, rtol=1e-6)
    assert worst < 1e-6, worst
