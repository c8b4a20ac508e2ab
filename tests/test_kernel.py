"""The compiled core (inekf/kernel.py) equals the filter's former NumPy implementation (numpy_reference.py)
at random states: M trials in lockstep, one to three contact columns, with and without biases."""
import numpy as np
import pytest

import numpy_reference as ref
from drs_smoother.inekf import kernel
from numpy_measurements import contact_update, plane_basis
from numpy_process import IsotropicNoise, propagate, propagate_isotropic
from drs_smoother.inekf.state import FilterState, add_contact, remove_contact
from drs_smoother.lie import so3_exp

G = np.array([0.0, 0.0, -9.81])
CASES = [(1, 1, False), (3, 2, False), (2, 1, True), (3, 3, True)]


def _state(rng, M, K, with_bias):
    n = 9 + 3 * K + (6 if with_bias else 0)
    A = rng.normal(size=(M, n, n))
    return FilterState(so3_exp(rng.normal(size=(M, 3))), rng.normal(size=(M, 3)), rng.normal(size=(M, 3)) * 3,
                       rng.normal(size=(M, K, 3)) * 3, rng.normal(size=(M, 6)) * 0.01 if with_bias else None,
                       (A @ np.swapaxes(A, -1, -2) + n * np.eye(n)) * 1e-3)


def _assert_equal(a: FilterState, b: FilterState, tol=1e-12):
    for x, y in ((a.R, b.R), (a.v, b.v), (a.p, b.p), (a.d, b.d), (a.P, b.P)):
        np.testing.assert_allclose(x, y, rtol=tol, atol=tol)
    if a.bias is not None:
        np.testing.assert_allclose(a.bias, b.bias, rtol=tol, atol=tol)


@pytest.mark.parametrize("M, K, with_bias", CASES)
def test_propagation_equals_the_numpy_reference(M, K, with_bias):
    rng = np.random.default_rng(M + 10 * K + with_bias)
    s = _state(rng, M, K, with_bias)
    o = s.copy()
    gyro, accel = rng.normal(size=3), rng.normal(size=3) * 3
    vd, vl, dt = rng.normal(size=(M, K, 3)), rng.normal(size=(M, K, 3)), 0.0025
    noise = IsotropicNoise(0.002, 0.04, 0.01, 1e-4 if with_bias else None, 1e-3 if with_bias else None)
    if with_bias:
        propagate(s, gyro, accel, vd, dt, G, noise.qc(K), vl)
    else:
        propagate_isotropic(s, gyro, accel, vd, dt, G, noise, vl)
    ref.propagate(o, gyro, accel, vd, dt, G, noise.qc(K), vl)
    _assert_equal(s, o)


def _contact_inputs(rng, K):
    """(columns, sole positions, their covariances, the sole-orientation inputs) of a contact update."""
    cols = [0, K - 1] if K > 1 else [0]
    h = rng.normal(size=(len(cols), 3)) * 0.5
    cov_h = np.stack([np.eye(3) * 1e-4 * (i + 1) for i in range(len(cols))])
    n_b = rng.normal(size=(len(cols), 3))
    n_b /= np.linalg.norm(n_b, axis=1, keepdims=True)
    cov_r = np.stack([np.diag([1e-5, 2e-5, 3e-5])] * len(cols))
    n_s, n_lin = np.array([0.05, 0.02, 1.0]), np.array([0.04, 0.02, 1.0])
    n_s, n_lin = n_s / np.linalg.norm(n_s), n_lin / np.linalg.norm(n_lin)
    return cols, h, cov_h, (n_b, cov_r, n_s, n_lin, plane_basis(n_lin), 0.0005 ** 2, 0.001 ** 2)


def _reference_models(o, cols, h, cov_h, sole):
    """The oracle's models of the same update, stacked per column: 3 position rows, then 2 orientation rows."""
    n_b, cov_r, n_s, n_lin, B, _, tilt_var = sole
    models = []
    for l, k in enumerate(cols):
        models.append(ref.position_model(o, k, h[l], cov_h[l]))
        z2, H2, N2 = ref.orientation_model(o, n_b[l], cov_r[l], n_s, 0.0005, B, n_lin)
        models.append((z2, H2, N2 + tilt_var * np.eye(2)))
    return models


@pytest.mark.parametrize("M, K", [(1, 1), (2, 2), (3, 3)])
def test_the_nis_per_kind_equals_a_recomputation_from_the_stacked_update(M, K):
    """tune's NIS per measurement kind: the kernel's per-row terms are the rows of L^-1 z (S = L L^T of the
    stacked update, the oracle's z and S), and the engine's counters give each kind its own rows (position:
    the first 3 of each column's 5) with the right row counts."""
    from drs_smoother.inekf import registers as rg
    from drs_smoother.inekf.kinds import REGISTRY, camera_pose, kinematics
    from drs_smoother.inekf.kinds.counting import count_innovations
    rng = np.random.default_rng(300 + M + 10 * K)
    s = _state(rng, M, K, False)
    o = s.copy()
    cols, h, cov_h, sole = _contact_inputs(rng, K)
    n_b, cov_r, n_s, n_lin, B, surface_var, tilt_var = sole
    w2, logd = kernel.contact_update(s.R, s.v, s.p, s.d, s.bias_array, s.P, np.asarray(cols, np.int64), h, cov_h,
                                     True, n_b, cov_r, n_s, n_lin, B, surface_var, tilt_var)
    z, H, N = ref._stack(_reference_models(o, cols, h, cov_h, sole), M)
    S = H @ o.P @ np.swapaxes(H, -1, -2) + N
    L = np.linalg.cholesky(S)
    white = np.linalg.solve(L, z[..., None])[..., 0]
    np.testing.assert_allclose(w2, white ** 2, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(logd, np.log(np.diagonal(L, axis1=1, axis2=2) ** 2), rtol=1e-9, atol=1e-12)
    reg = rg.EngineRegisters.start(2, 0.0, len(REGISTRY))
    si, sf, innov = reg.si, reg.sf, reg.innovations
    count_innovations(rg.named_registers(reg.loop(np.zeros(rg.N_CONFIG), np.zeros(3), np.zeros(3), np.zeros(3))),
                      kinematics.CODE,
                      w2, logd, 5, 3)
    position = np.r_[[np.arange(5 * c, 5 * c + 3) for c in range(len(cols))]].ravel()
    orientation = np.setdiff1d(np.arange(5 * len(cols)), position)
    for slot, rows in ((0, position), (1, orientation)):
        assert innov[kinematics.CODE, slot, 2] == len(rows) == (3 if slot == 0 else 2) * len(cols)
        assert innov[kinematics.CODE, slot, 0] == pytest.approx(np.mean(np.sum(white[:, rows] ** 2, axis=1)), rel=1e-9)
        assert innov[kinematics.CODE, slot, 1] == pytest.approx(np.mean(np.sum(logd[:, rows], axis=1)), rel=1e-9)
    assert kinematics.INNOVATIONS == ("kinematics position", "sole orientation")
    assert not innov[camera_pose.CODE].any()
    # the total is the stacked update's NIS, z^T S^-1 z
    assert sf[rg.F_NIS_SUM] == pytest.approx(np.mean(np.sum(z * np.linalg.solve(S, z[..., None])[..., 0], -1)),
                                             rel=1e-9)


@pytest.mark.parametrize("M, K, with_bias", CASES)
def test_contact_update_equals_the_numpy_reference(M, K, with_bias):
    """Position and orientation rows of one or two columns stacked, the update (the kernel's symmetric form
    P - K S K^T against the oracle's Joseph form), the retraction, the NIS."""
    rng = np.random.default_rng(100 + M + 10 * K + with_bias)
    s = _state(rng, M, K, with_bias)
    o = s.copy()
    cols, h, cov_h, sole = _contact_inputs(rng, K)
    upd = contact_update(s, cols, h, cov_h, sole)
    z, S = ref.update(o, *ref._stack(_reference_models(o, cols, h, cov_h, sole), M))
    _assert_equal(s, o, 1e-11)
    assert upd.dim == z.shape[1] == 5 * len(cols)
    np.testing.assert_allclose(upd.nis, np.sum(z * np.linalg.solve(S, z[..., None])[..., 0], axis=-1), rtol=1e-10)
    # without the orientation rows
    s2, o2 = _state(rng, M, K, with_bias), None
    o2 = s2.copy()
    contact_update(s2, cols, h, cov_h)
    ref.update(o2, *ref._stack([ref.position_model(o2, k, h[l], cov_h[l]) for l, k in enumerate(cols)], M))
    _assert_equal(s2, o2, 1e-11)


@pytest.mark.parametrize("M, K, with_bias", CASES)
def test_contact_add_remove_reinit_and_jump_equal_the_numpy_reference(M, K, with_bias):
    rng = np.random.default_rng(200 + M + 10 * K + with_bias)
    h, cov = rng.normal(size=3), np.diag([1e-4, 2e-4, 3e-4])
    s = _state(rng, M, K, with_bias)
    o = s.copy()
    add_contact(s, h, cov)
    ref.add_contact(o, h, cov)
    _assert_equal(s, o, 1e-15)
    remove_contact(s, 1)
    ref.remove_contact(o, 1)
    _assert_equal(s, o, 1e-15)
    s = _state(rng, M, K, with_bias)
    o = s.copy()
    kernel.reinit_contact(s.R, s.p, s.d, s.P, h, cov)
    ref._reinit_contact(o, h, cov)
    _assert_equal(s, o, 1e-15)
    # the jump d+ = d + R h on column 0, with R cov R^T added to its block
    kernel.jump(s.R, s.d, s.P, h, cov)
    o.d[:, 0] = o.d[:, 0] + np.einsum("mij,j->mi", o.R, h)
    o.P[:, 9:12, 9:12] += o.R @ cov @ np.swapaxes(o.R, -1, -2)
    _assert_equal(s, o, 1e-14)


def test_coefficients_equal_the_batched_ones_across_the_series_switch():
    t = np.concatenate([np.linspace(0, 0.2, 101), [1e-9, 0.0999999, 0.1, 0.1000001, 1.0, 3.0]])
    batched = ref._coefficients(t)
    for i, theta in enumerate(t):
        np.testing.assert_allclose(kernel.coefficients(theta), [c[i] for c in batched[:4]], rtol=1e-14, atol=1e-16)


def test_update_refuses_an_innovation_covariance_that_is_not_positive_definite():
    rng = np.random.default_rng(5)
    s = _state(rng, 1, 1, False)
    s.P[:] = -np.eye(s.P.shape[-1])
    with pytest.raises(ValueError, match="not positive definite"):
        contact_update(s, [0], np.zeros((1, 3)), np.zeros((1, 3, 3)))


def test_growing_takes_an_array_without_copy_and_never_writes_to_it():
    from drs_smoother.inekf.histories import Growing
    src = np.arange(6.0).reshape(3, 2)
    g = Growing((2,))
    g.extend(src)
    assert g.a.base is src or g.a.base is src.base or np.shares_memory(g.a, src)
    g.append([9.0, 9.0])
    g.n = 0
    g.append([7.0, 7.0])
    g.extend(np.ones((2, 2)))
    np.testing.assert_array_equal(src, np.arange(6.0).reshape(3, 2))
    np.testing.assert_array_equal(g.a, [[7.0, 7.0], [1.0, 1.0], [1.0, 1.0]])


@pytest.mark.parametrize("M, K, moving", [(1, 1, False), (3, 2, False), (2, 2, True)])
def test_the_structured_biased_propagation_equals_the_dense_one(M, K, moving):
    """propagate_biased (the loop's path with biases: Phi by its blocks, the bias coupling in closed form)
    against propagate_general (Phi = expm(A dt) to A^3, dense): equal while no contact point moves with a
    rotating surface, to O(dt^3) when one does (the blocks' series of the (d_k, d_k) part)."""
    rng = np.random.default_rng(7 * M + K + moving)
    s = _state(rng, M, K, True)
    o = s.copy()
    gyro, accel = rng.normal(size=3), rng.normal(size=3) * 3
    vd, vl, dt = rng.normal(size=(M, K, 3)), rng.normal(size=(M, K, 3)), 0.0025
    wl = rng.normal(size=(M, K, 3)) * 0.3 if moving else np.zeros((M, K, 3))
    sg, sa, sd, sgb, sab = 0.002, 0.04, 0.01, 1e-4, 1e-3
    n = s.P.shape[1]
    qc = np.zeros(n)
    qc[0:3], qc[3:6], qc[9:9 + 3 * K], qc[n - 6:n - 3], qc[n - 3:] = sg ** 2, sa ** 2, sd ** 2, sgb ** 2, sab ** 2
    kernel.propagate_general(s.R, s.v, s.p, s.d, s.bias_array, s.P, gyro, accel, vd, vl, wl, dt, G, qc)
    kernel.propagate_biased(o.R, o.v, o.p, o.d, o.bias_array, o.P, gyro, accel, vd, vl, wl, dt, G, sg, sa, sd,
                            sgb, sab)
    _assert_equal(s, o, tol=1e-12 if not moving else 1e-8)
    if moving:
        assert np.abs(s.P - o.P).max() > 1e-13          # a different series there, not the same code


def test_the_imu_hole_covariance_is_the_monte_carlo_of_its_model():
    """kernel.inflate_for_hole against a Monte Carlo: the true motion departs from the held sample by a
    constant world angular velocity w and acceleration a over T; the right-invariant error after T (exact
    integration in fine steps) has the covariance the kernel adds, to first order in (w, a)."""
    from drs_smoother.lie import hat, so3_log
    rng = np.random.default_rng(3)
    R0 = so3_exp(np.array([0.2, -0.1, 0.7]))
    v0, p0, d0 = np.array([0.4, -0.1, 0.05]), np.array([1.0, 2.0, 0.9]), np.array([1.1, 2.2, 0.0])
    f_body = np.array([0.3, -0.2, 9.7])                 # the held specific force (IMU frame)
    g = np.array([0.0, 0.0, -9.81])
    T, s_w, s_a, N, steps = 0.4, 0.03, 0.1, 20000, 200
    w, a = rng.normal(0, s_w, (N, 3)), rng.normal(0, s_a, (N, 3))
    dt = T / steps
    R_hat, v_hat, p_hat = R0.copy(), v0.copy(), p0.copy()
    R = np.broadcast_to(R0, (N, 3, 3)).copy()
    v, p = np.tile(v0, (N, 1)), np.tile(p0, (N, 1))
    for _ in range(steps):                              # the estimate (held sample) and the truth (deviated)
        acc_hat = R_hat @ f_body + g
        p_hat, v_hat = p_hat + v_hat * dt + 0.5 * acc_hat * dt ** 2, v_hat + acc_hat * dt
        acc = np.einsum("nij,j->ni", R, f_body) + a + g
        p, v = p + v * dt + 0.5 * acc * dt ** 2, v + acc * dt
        R = so3_exp(w * dt) @ R
    E = R @ R_hat.T                                     # right-invariant error
    xi = np.hstack([so3_log(E), v - E @ v_hat, p - E @ p_hat, np.tile(d0, (N, 1)) - E @ d0])
    P = np.zeros((1, 12, 12))
    kernel.inflate_for_hole(R_hat[None], v_hat[None], p_hat[None], d0[None, None], P, f_body, T, s_w, s_a)
    C = np.cov(xi.T)
    scale = np.sqrt(np.outer(np.diag(P[0]), np.diag(P[0])))
    assert np.max(np.abs(C - P[0]) / scale) < 0.05, np.max(np.abs(C - P[0]) / scale)
    assert np.abs(P[0][3:6, 0:3]).max() > 0.1 * np.sqrt(P[0][3, 3] * P[0][0, 0])   # the tilt coupling is there


def test_the_contact_gates_nis_is_the_updates_own_innovation():
    """kernel.position_nis (the gate) against the stacked model the update uses (contact_models' z, H, N:
    z^T (H P H^T + N)^-1 z), for a second column of a multi-contact state."""
    rng = np.random.default_rng(5)
    M, K = 2, 2
    R = np.stack([so3_exp(rng.normal(0, 0.3, 3)) for _ in range(M)])
    v, p, d = rng.normal(0, 1, (M, 3)), rng.normal(0, 1, (M, 3)), rng.normal(0, 1, (M, K, 3))
    n = 9 + 3 * K
    A = rng.normal(0, 0.05, (M, n, n))
    P = A @ np.swapaxes(A, 1, 2) + 1e-4 * np.eye(n)
    h = rng.normal(0, 0.5, 3)
    cov = np.diag([1e-4, 2e-4, 3e-4])
    z, H, N = kernel.contact_models(R, v, p, d, n, np.array([1]), h[None], cov[None], False, np.zeros((1, 3)),
                                    np.zeros((1, 3, 3)), np.zeros(3), np.array([0.0, 0.0, 1.0]), np.zeros((3, 2)),
                                    0.0, 0.0)
    want = np.mean([z[m] @ np.linalg.solve(H[m] @ P[m] @ H[m].T + N[m], z[m]) for m in range(M)])
    assert kernel.position_nis(R, p, d, P, 1, h, cov) == pytest.approx(want, rel=1e-10)


def test_the_rotation_series_without_temporary_arrays_match_their_closed_forms():
    """so3_exp, so3_exp_tuple and _so3_series (W and W^2 as tuples, the small-angle series in scalars) against the
    closed forms in NumPy (lie.so3_exp; J_l and the G2 term from their coefficients) at zero, small, moderate and
    large angles; so3_exp and the tuple form equal the series' first term bit for bit, and small_matmul_into equals
    small_matmul."""
    rng = np.random.default_rng(7)
    phis = [np.zeros(3), np.array([1e-9, -2e-9, 3e-9]), np.array([1e-4, 0.0, -2e-4]), np.array([0.0, 0.0, 2.5]),
            *rng.normal(0.0, 1.0, (20, 3))]
    for phi in phis:
        G0, G1, G2 = kernel._so3_series(phi)
        np.testing.assert_array_equal(kernel.so3_exp(phi), G0)
        np.testing.assert_array_equal(np.array(kernel.so3_exp_tuple(*phi)), G0)
        np.testing.assert_allclose(G0, so3_exp(phi), rtol=0, atol=1e-14)
        t = np.linalg.norm(phi)
        W = np.array([[0.0, -phi[2], phi[1]], [phi[2], 0.0, -phi[0]], [-phi[1], phi[0], 0.0]])
        if t > 1e-3:
            b, c = (1 - np.cos(t)) / t ** 2, (t - np.sin(t)) / t ** 3
            q2 = (t * t + 2 * np.cos(t) - 2) / (2 * t ** 4)
        else:
            b, c, q2 = 0.5 - t * t / 24, 1 / 6 - t * t / 120, 1 / 24 - t * t / 720
        np.testing.assert_allclose(G1, np.eye(3) + b * W + c * W @ W, rtol=0, atol=1e-12)
        np.testing.assert_allclose(G2, 0.5 * np.eye(3) + c * W + q2 * W @ W, rtol=0, atol=1e-12)
    A, B = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    A[0, 1] = A[2, 2] = 0.0
    out = np.full((3, 3), np.nan)
    kernel.small_matmul_into(A, B, out)
    np.testing.assert_array_equal(out, kernel.small_matmul(A, B))
