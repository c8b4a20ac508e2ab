"""Process model, measurement models, update and jump of the InEKF against references."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from numpy_measurements import orientation_model, plane_basis, position_model, update
from numpy_process import error_dynamics, propagate, propagate_mean, transition
from drs_smoother.inekf.state import FilterState
from drs_smoother.lie import hat, sek3_exp, sek3_log, sek3_make, sek3_split, so3_exp
from helpers import numerical_jacobian

RNG = np.random.default_rng(21)
G = np.array([0.0, 0.0, -9.81])


def _random_state(with_bias=False, M=1):
    R = so3_exp(RNG.normal(size=(M, 3)))
    b = RNG.normal(0, 0.05, (M, 6)) if with_bias else None
    n = 12 + (6 if with_bias else 0)
    return FilterState(R, RNG.normal(size=(M, 3)), RNG.normal(size=(M, 3)) * 3, RNG.normal(size=(M, 1, 3)) * 3,
                       b, np.broadcast_to(np.eye(n) * 0.01, (M, n, n)).copy())


def _X(s: FilterState, m=0):
    return sek3_make(s.R[m], np.stack([s.v[m], s.p[m], s.d[m, 0]]))


def _from_X(X, bias=None):
    R, cols = sek3_split(X)
    n = 12 + (0 if bias is None else 6)
    return FilterState(R[None].copy(), cols[0][None].copy(), cols[1][None].copy(), cols[2][None, None].copy(),
                       None if bias is None else bias[None].copy(), np.eye(n)[None] * 0.01)


def test_mean_propagation_is_exact_for_held_inputs():
    """The closed-form ZOH step equals a tight ODE integration of the continuous model (large dt)."""
    s = _random_state()
    w, a, vd = np.array([-0.9, 0.2, 1.3]), np.array([1.0, -0.5, 9.0]), np.array([0.2, -0.1, 0.05])
    dt = 0.05

    def rhs(t, y):
        R = y[:9].reshape(3, 3)
        return np.concatenate([(R @ hat(w)).ravel(), R @ a + G, y[9:12], vd])

    y0 = np.concatenate([s.R[0].ravel(), s.v[0], s.p[0], s.d[0, 0]])
    ref = solve_ivp(rhs, (0, dt), y0, rtol=1e-12, atol=1e-12, method="DOP853").y[:, -1]
    propagate_mean(s, w, a, vd[None, None], dt, G)
    np.testing.assert_allclose(s.R[0].ravel(), ref[:9], atol=1e-10)
    np.testing.assert_allclose(s.v[0], ref[9:12], atol=1e-10)
    np.testing.assert_allclose(s.p[0], ref[12:15], atol=1e-10)
    np.testing.assert_allclose(s.d[0, 0], ref[15:18], atol=1e-12)


@pytest.mark.parametrize("vd", [np.zeros(3), np.array([0.3, -0.2, 0.1])])
def test_transition_is_the_exact_error_propagation(vd):
    """Group affine: Log(X^+ X+^-1) is exactly linear in xi, with Jacobian Phi = expm(A dt)."""
    s = _random_state()
    X = _X(s)
    w, a, dt = np.array([0.5, 0.1, -0.3]), np.array([0.2, 0.4, 9.9]), 0.01
    vdb = vd[None, None]

    def step(Xm):
        st = _from_X(Xm)
        propagate_mean(st, w, a, vdb, dt, G)
        return _X(st)

    X1 = step(X)
    X1inv = np.linalg.inv(X1)
    xi0 = RNG.normal(0, 0.3, 12)          # a large error: linearity is exact, not first order
    f = lambda xi: sek3_log(step(sek3_exp(xi) @ X) @ X1inv)  # noqa: E731
    Phi = transition(error_dynamics(s, vdb, G), dt, False)[0]
    np.testing.assert_allclose(numerical_jacobian(f, xi0, eps=1e-6), Phi, atol=1e-7)
    np.testing.assert_allclose(f(xi0), Phi @ xi0, atol=1e-9)


def test_bias_columns_of_the_error_dynamics():
    """d xi+ / d e_b matches finite differences; the discretisation error shrinks as dt^2."""
    s = _random_state(with_bias=True)
    X = _X(s)
    b = s.bias[0].copy()
    w, a = np.array([0.5, 0.1, -0.3]), np.array([0.2, 0.4, 9.9])
    errors = []
    for dt in (2e-3, 1e-3):
        def step(Xm, bias):
            st = _from_X(Xm, bias)
            propagate_mean(st, w, a, np.zeros((1, 1, 3)), dt, G)
            return _X(st)

        X1inv = np.linalg.inv(step(X, b))
        f = lambda eb: sek3_log(step(X, b + eb) @ X1inv)  # noqa: E731
        Phi = transition(error_dynamics(s, np.zeros((1, 1, 3)), G), dt, True)[0]
        J = numerical_jacobian(f, np.zeros(6))
        np.testing.assert_allclose(J, Phi[:12, 12:], atol=20 * dt * dt)   # first-order exact
        errors.append(np.abs(J - Phi[:12, 12:]).max())
    assert 3.0 < errors[0] / errors[1] < 5.0       # O(dt^2) remainder


def test_covariance_propagation_matches_monte_carlo():
    """P after 50 noisy steps agrees with the sample covariance of the right-invariant error."""
    s = _random_state(M=1)
    s.P[:] = np.diag([0.02] * 3 + [0.05] * 3 + [0.01] * 3 + [0.01] * 3)
    Qc = np.diag([0.05**2] * 3 + [0.3**2] * 3 + [0] * 3 + [0.02**2] * 3)
    w, a, dt, n = np.array([0.3, -0.2, 0.5]), np.array([0.1, 0.2, 9.7]), 0.01, 50
    vd = np.array([[[0.1, 0.0, -0.05]]])
    M = 4000
    L = np.linalg.cholesky(s.P[0])
    xi0 = RNG.normal(size=(M, 12)) @ L.T
    Xs = sek3_exp(xi0) @ _X(s)
    R, cols = sek3_split(Xs)
    mc = FilterState(R, cols[:, 0].copy(), cols[:, 1].copy(), cols[:, 2][:, None].copy(), None, np.zeros((M, 12, 12)))
    ref = s.copy()
    for _ in range(n):
        propagate(ref, w, a, vd, dt, G, Qc)
        # each sample: same inputs plus its own body-frame noise drawn from Qc / dt
        nw = RNG.normal(size=(M, 3)) * 0.05 / np.sqrt(dt)
        na = RNG.normal(size=(M, 3)) * 0.3 / np.sqrt(dt)
        nd = RNG.normal(size=(M, 1, 3)) * 0.02 / np.sqrt(dt)
        vd_noisy = vd + np.einsum("mij,mkj->mki", mc.R, nd)
        propagate_mean(mc, w - nw, a - na, vd_noisy, dt, G)
    xi = sek3_log(sek3_make(mc.R, np.stack([mc.v, mc.p, mc.d[:, 0]], 1)) @ np.linalg.inv(_X(ref)))
    C = np.cov(xi.T)
    rel = np.abs(C - ref.P[0]) / np.sqrt(np.outer(np.diag(C), np.diag(C)))
    assert rel.max() < 0.12, rel.max()


def _consistent_kinematics(s):
    """Sole position and normal (base frame) and surface normal consistent with state s."""
    R, p, d = s.R[0], s.p[0], s.d[0, 0]
    h = R.T @ (d - p)
    n_s = so3_exp(np.array([0.05, -0.04, 0.3])) @ np.array([0, 0, 1.0])
    return h, R.T @ n_s, n_s


def test_position_and_orientation_jacobians():
    """z(Exp(xi) X) = -H xi to first order, at a consistent measurement."""
    s = _random_state()
    X = _X(s)
    h, n_b, n_s = _consistent_kinematics(s)
    B = plane_basis(n_s)

    def z_pos(xi):
        return position_model(_from_X(sek3_exp(xi) @ X), 0, h, np.eye(3))[0][0]

    def z_ori(xi):
        return orientation_model(_from_X(sek3_exp(xi) @ X), n_b, np.eye(3), n_s, 0.01, B)[0][0]

    _, Hp, _ = position_model(s, 0, h, np.eye(3))
    _, Ho, No = orientation_model(s, n_b, np.eye(3) * 1e-4, n_s, 0.01, B)
    np.testing.assert_allclose(z_pos(np.zeros(12)), 0, atol=1e-12)
    np.testing.assert_allclose(numerical_jacobian(z_pos, np.zeros(12)), -Hp, atol=1e-8)
    np.testing.assert_allclose(numerical_jacobian(z_ori, np.zeros(12)), -Ho, atol=1e-8)
    # the 3-D orientation innovation is rank 2: rotations about n_s are not seen
    H3 = hat(n_s)
    assert np.linalg.matrix_rank(H3) == 2 and np.linalg.matrix_rank(Ho) == 2
    assert np.all(np.linalg.eigvalsh(No[0]) > 0)


def test_update_equals_information_form():
    s = _random_state()
    A = RNG.normal(size=(12, 12))
    s.P[0] = A @ A.T * 0.01 + np.eye(12) * 1e-3
    h, n_b, n_s = _consistent_kinematics(s)
    z, H, N = position_model(s, 0, h + np.array([0.01, -0.02, 0.005]), np.eye(3) * 1e-4)
    P0 = s.P[0].copy()
    u = update(s, z, H, N)
    info = np.linalg.inv(P0) + H.T @ np.linalg.inv(N[0]) @ H
    np.testing.assert_allclose(s.P[0], np.linalg.inv(info), atol=1e-12)
    assert u.nis.shape == (1,) and u.nis[0] > 0


def test_jump_is_identity_on_the_right_invariant_error():
    """d+ = d + R h_d maps the error xi to itself exactly (identity jump map)."""
    s = _random_state()
    X = _X(s)
    h_d = np.array([0.25, -0.2, 0.01])

    def jump(Xm):
        R, cols = sek3_split(Xm)
        cols = cols.copy()
        cols[2] = cols[2] + R @ h_d
        return sek3_make(R, cols)

    X1inv = np.linalg.inv(jump(X))
    xi0 = RNG.normal(0, 0.2, 12)
    np.testing.assert_allclose(sek3_log(jump(sek3_exp(xi0) @ X) @ X1inv), xi0, atol=1e-12)


@pytest.mark.parametrize("M", [1, 3])
def test_isotropic_propagation_equals_the_general_one(M):
    from numpy_process import IsotropicNoise, propagate_isotropic
    s = _random_state(M=M)
    s.P[:] = np.eye(12) * 0.02 + 0.001
    noise = IsotropicNoise(0.01, 0.2, 0.03)
    w, a = np.array([[0.5, -0.2, 0.9]]), np.array([[0.3, 0.1, 9.6]])
    vd = RNG.normal(size=(M, 1, 3))
    dt = 0.0023
    ref = s.copy()
    propagate(ref, w[0], a[0], vd, dt, G, noise.qc(1))
    propagate_isotropic(s, w[0], a[0], vd, dt, G, noise)
    for x, y in ((s.R, ref.R), (s.v, ref.v), (s.p, ref.p), (s.d, ref.d), (s.P, ref.P)):
        np.testing.assert_allclose(x, y, atol=1e-14, rtol=1e-12)


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


@pytest.mark.parametrize("K, with_bias, separate_linearization",
                         [(1, False, False), (2, False, True), (1, True, True), (2, True, False)])
def test_update_mean_is_the_right_invariant_correction(K, with_bias, separate_linearization):
    """The update's mean against X+ = expm((K z)^) X^ and b+ = b^ + (K z)_b, with z, H, N, S, K
    built here from the formulas (not the package's builders) for the stacked position (every
    contact column) and orientation measurements, as the online filter stacks them. The
    orientation's 2-D projection uses SciPy's null-space basis (K z does not depend on the basis);
    with separate_linearization H and the plane use a smoothed normal n_lin != n_s (online.py)."""
    from scipy.linalg import block_diag, expm, null_space
    from scipy.spatial.transform import Rotation

    from numpy_reference import _stack

    rng = np.random.default_rng(40 + 4 * K + 2 * with_bias + separate_linearization)
    R = Rotation.random(random_state=rng).as_matrix()
    v, p, d = rng.normal(size=3), rng.normal(size=3) * 3, rng.normal(size=(K, 3)) * 3
    bias = rng.normal(0, 0.05, 6) if with_bias else None
    n = 9 + 3 * K + (6 if with_bias else 0)
    A = rng.normal(size=(n, n))
    P = A @ A.T * 0.01 + np.eye(n) * 1e-3
    state = FilterState(R[None].copy(), v[None].copy(), p[None].copy(), d[None].copy(),
                        None if bias is None else bias[None].copy(), P[None].copy())

    def spd(scale):
        B = rng.normal(size=(3, 3))
        return (B @ B.T + np.eye(3)) * scale

    h = [R.T @ (d[k] - p) + rng.normal(0, 0.02, 3) for k in range(K)]     # sole positions, base frame
    C_pos = [spd(1e-4) for _ in range(K)]
    e3 = np.array([0.0, 0.0, 1.0])
    n_s = Rotation.from_rotvec(rng.normal(0, 0.2, 3)).apply(e3)            # measured surface normal
    n_lin = Rotation.from_rotvec(rng.normal(0, 0.01, 3)).apply(n_s) if separate_linearization else n_s
    n_b = R.T @ Rotation.from_rotvec(rng.normal(0, 0.05, 3)).apply(n_s)   # sole normal, base frame
    C_rot, s_s = spd(1e-4), 0.01

    # the package: its models stacked and its update
    models = [position_model(state, k, h[k], C_pos[k]) for k in range(K)]
    models.append(orientation_model(state, n_b, C_rot, n_s, s_s, None, n_lin if separate_linearization else None))
    update(state, *_stack(models, 1))

    # the reference
    zs, Hs, Ns = [], [], []
    for k in range(K):
        H = np.zeros((3, n))
        H[:, 6:9], H[:, 9 + 3 * k:12 + 3 * k] = -np.eye(3), np.eye(3)
        zs.append(R @ h[k] + p - d[k])
        Hs.append(H)
        Ns.append(R @ C_pos[k] @ R.T)
    Bp = null_space(n_lin[None])                                            # (3, 2), orthonormal, _|_ n_lin
    H3 = np.zeros((3, n))
    H3[:, 0:3] = _skew(n_lin)
    N3 = R @ _skew(n_b) @ C_rot @ _skew(n_b).T @ R.T + s_s ** 2 * _skew(n_lin) @ _skew(n_lin).T
    zs.append(Bp.T @ (R @ n_b - n_s))
    Hs.append(Bp.T @ H3)
    Ns.append(Bp.T @ N3 @ Bp)
    z, H, N = np.concatenate(zs), np.vstack(Hs), block_diag(*Ns)
    S = H @ P @ H.T + N
    Kg = P @ H.T @ np.linalg.inv(S)
    delta = Kg @ z
    m = 5 + K                                                               # (3 + (2 + K)) square
    Xi = np.zeros((m, m))
    Xi[:3, :3] = _skew(delta[:3])
    for c in range(2 + K):
        Xi[:3, 3 + c] = delta[3 + 3 * c:6 + 3 * c]
    X = np.eye(m)
    X[:3, :3], X[:3, 3], X[:3, 4], X[:3, 5:] = R, v, p, d.T
    X_new = expm(Xi) @ X

    assert np.linalg.norm(delta[:3]) > 1e-3 and np.linalg.norm(delta[3:9 + 3 * K]) > 1e-3   # a real correction
    np.testing.assert_allclose(state.R[0], X_new[:3, :3], atol=1e-10)
    np.testing.assert_allclose(state.v[0], X_new[:3, 3], atol=1e-10)
    np.testing.assert_allclose(state.p[0], X_new[:3, 4], atol=1e-10)
    np.testing.assert_allclose(state.d[0], X_new[:3, 5:].T, atol=1e-10)
    if with_bias:
        assert np.linalg.norm(delta[-6:]) > 1e-4
        np.testing.assert_allclose(state.bias[0], bias + delta[-6:], atol=1e-10)
    else:
        assert state.bias is None
    np.testing.assert_allclose(state.P[0], (np.eye(n) - Kg @ H) @ P, atol=1e-10)


def test_error_dynamics_of_the_surface_twist_at_the_estimated_contact_point():
    """v~d = v_s + w_s x (d - p_s) + R_s u at each state's own d: the Jacobian of one step's
    Log(X^+ X+^-1) in xi (finite differences) is Phi = expm(A dt) with A's d rows
    [(v~d)^ - w_s^ d^, 0, 0, w_s^] up to O(dt^2) (the dynamics are not group affine and the mean
    is a ZOH step), while A with v~d as a known input is wrong at O(dt)."""
    s = _random_state()
    X = _X(s)
    w, a = np.array([0.5, 0.1, -0.3]), np.array([0.2, 0.4, 9.9])
    v_s, w_s, p_s, belt = np.array([0.3, -0.1, 0.2]), np.array([0.4, -0.7, 0.25]), np.array([5.0, -3.0, 1.0]), \
        np.array([0.1, 0.05, 0.0])

    def twist(d):
        return (v_s + np.cross(w_s, d - p_s) + belt)[None, None]

    A = error_dynamics(s, twist(s.d[0, 0]), G, w_s)
    np.testing.assert_allclose(A[0, 9:12, 9:12], hat(w_s), atol=1e-15)
    np.testing.assert_allclose(A[0, 9:12, 0:3], hat(twist(s.d[0, 0])[0, 0]) - hat(w_s) @ hat(s.d[0, 0]), atol=1e-14)
    ours, as_input = [], []
    for dt in (4e-3, 2e-3):
        def step(Xm):
            st = _from_X(Xm)
            propagate_mean(st, w, a, twist(st.d[0, 0]), dt, G)
            return _X(st)

        X1inv = np.linalg.inv(step(X))
        f = lambda xi: sek3_log(step(sek3_exp(xi) @ X) @ X1inv)  # noqa: E731
        J = numerical_jacobian(f, np.zeros(12), eps=1e-6)
        ours.append(np.abs(J - transition(A, dt, False)[0]).max())
        as_input.append(np.abs(J - transition(error_dynamics(s, twist(s.d[0, 0]), G), dt, False)[0]).max())
    assert ours[0] < 0.02 * as_input[0]
    assert 3.0 < ours[0] / ours[1] < 5.0          # O(dt^2)
    assert 1.7 < as_input[0] / as_input[1] < 2.3  # O(dt)


@pytest.mark.parametrize("M,K", [(1, 1), (3, 2)])
def test_isotropic_propagation_equals_the_general_one_with_a_rotating_surface(M, K):
    """The isotropic kernel's blockwise Phi (the (d, d) blocks applied first) equals the general one."""
    from numpy_process import IsotropicNoise, propagate_isotropic
    R = so3_exp(RNG.normal(size=(M, 3)))
    n = 9 + 3 * K
    P = np.broadcast_to(np.eye(n) * 0.02 + 0.001, (M, n, n)).copy()
    s = FilterState(R, RNG.normal(size=(M, 3)), RNG.normal(size=(M, 3)) * 3, RNG.normal(size=(M, K, 3)) * 10, None, P)
    noise = IsotropicNoise(0.01, 0.2, 0.03)
    w, a = np.array([0.5, -0.2, 0.9]), np.array([0.3, 0.1, 9.6])
    vd = RNG.normal(size=(M, K, 3))
    wl = RNG.normal(size=(M, K, 3))
    wl[0, 0] = 0.0                                   # one measured v~d among them
    ref = s.copy()
    propagate(ref, w, a, vd, 0.0023, G, noise.qc(K), w_surface=wl)
    propagate_isotropic(s, w, a, vd, 0.0023, G, noise, w_surface=wl)
    for x, y in ((s.R, ref.R), (s.v, ref.v), (s.p, ref.p), (s.d, ref.d), (s.P, ref.P)):
        np.testing.assert_allclose(x, y, atol=1e-13, rtol=1e-12)


def test_camera_pose_measurement_jacobian():
    """kernel.pose_models: z = [Log(R_m R^^T), p_m - p^] of a measurement of the true pose X, with
    X^ = Exp(xi) X, equals -H xi to first order (central differences in xi)."""
    from drs_smoother.inekf.kernel import pose_models
    s = _random_state()
    X = _X(s)
    R_true, cols = sek3_split(X)

    def z_of(xi):
        st = _from_X(sek3_exp(xi) @ X)
        return pose_models(st.R, st.p, 12, R_true, cols[1])[0][0]

    st = _from_X(sek3_exp(np.zeros(12)) @ X)
    H = pose_models(st.R, st.p, 12, R_true, cols[1])[1][0]
    np.testing.assert_allclose(numerical_jacobian(z_of, np.zeros(12), eps=1e-6), -H, atol=1e-8)
    xi = RNG.normal(0, 1e-3, 12)
    assert np.abs(z_of(xi) + H @ xi).max() < 10 * (1 + np.abs(cols[1]).max()) * np.dot(xi, xi)   # second order
