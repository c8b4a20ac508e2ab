"""Property tests of the SO(3) / SE_K(3) core, including angles near 0 and near pi."""
import numpy as np
import pytest
from scipy.linalg import expm, logm
from scipy.spatial.transform import Rotation

from drs_smoother import lie
from helpers import numerical_jacobian

RNG = np.random.default_rng(7)


def _rotvecs():
    """Rotation vectors on random axes at angles that stress the series switch, 0 and pi."""
    axes = RNG.normal(size=(9, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.array([0.0, 1e-9, 1e-4, 0.0999, 0.1001, 0.7, 2.0, np.pi - 1e-3, np.pi - 1e-7])
    return axes * angles[:, None]


ROTVECS = _rotvecs()


def test_hat_vee_roundtrip_and_cross_product():
    w, x = RNG.normal(size=(5, 3)), RNG.normal(size=(5, 3))
    np.testing.assert_allclose(lie.vee(lie.hat(w)), w, atol=1e-15)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", lie.hat(w), x), np.cross(w, x), atol=1e-14)


def test_so3_exp_matches_matrix_exponential_and_scipy():
    for phi in ROTVECS:
        np.testing.assert_allclose(lie.so3_exp(phi), expm(lie.hat(phi)), atol=1e-13)
        np.testing.assert_allclose(lie.so3_exp(phi), Rotation.from_rotvec(phi).as_matrix(), atol=1e-13)


def test_so3_log_inverts_exp_near_zero_and_pi():
    R = lie.so3_exp(ROTVECS)
    phi = lie.so3_log(R)
    np.testing.assert_allclose(lie.so3_exp(phi), R, atol=1e-12)
    # away from pi the rotation vector itself comes back
    ok = np.linalg.norm(ROTVECS, axis=1) < np.pi - 1e-2
    np.testing.assert_allclose(phi[ok], ROTVECS[ok], atol=1e-12)
    # exactly pi: angle is pi, axis up to sign
    R_pi = lie.so3_exp(np.array([0.0, np.pi, 0.0]))
    assert abs(np.linalg.norm(lie.so3_log(R_pi)) - np.pi) < 1e-9


def test_quaternion_conversions_match_scipy():
    R = Rotation.random(50, random_state=3)
    q_xyzw = R.as_quat()
    q_wxyz = np.concatenate([q_xyzw[:, 3:], q_xyzw[:, :3]], axis=1)
    q_wxyz *= np.sign(q_wxyz[:, :1])
    np.testing.assert_allclose(lie.rotation_to_quat_wxyz(R.as_matrix()), q_wxyz, atol=1e-14)
    np.testing.assert_allclose(lie.quat_wxyz_to_rotation(q_wxyz), R.as_matrix(), atol=1e-14)


@pytest.mark.parametrize("i", range(len(ROTVECS)))
def test_so3_jacobians_against_finite_differences(i):
    phi = ROTVECS[i]
    if np.linalg.norm(phi) > 3.0:
        phi = phi * 2.8 / np.linalg.norm(phi)  # J^-1 is regular below 2 pi; keep log single-valued
    R0 = lie.so3_exp(phi)
    # right: Exp(phi + d) = Exp(phi) Exp(J_r d)  ->  Log(R0^T Exp(phi + d)) = J_r d
    Jr = numerical_jacobian(lambda x: lie.so3_log(R0.T @ lie.so3_exp(x)), phi)
    np.testing.assert_allclose(lie.so3_right_jacobian(phi), Jr, atol=1e-8)
    Jl = numerical_jacobian(lambda x: lie.so3_log(lie.so3_exp(x) @ R0.T), phi)
    np.testing.assert_allclose(lie.so3_left_jacobian(phi), Jl, atol=1e-8)
    np.testing.assert_allclose(lie.so3_left_jacobian_inverse(phi) @ lie.so3_left_jacobian(phi), np.eye(3), atol=1e-12)
    np.testing.assert_allclose(lie.so3_right_jacobian_inverse(phi) @ lie.so3_right_jacobian(phi), np.eye(3), atol=1e-12)


def _random_xi(K, scale_rot):
    xi = RNG.normal(size=3 + 3 * K)
    xi[:3] *= scale_rot / np.linalg.norm(xi[:3])
    return xi


@pytest.mark.parametrize("K", [1, 3, 4])
@pytest.mark.parametrize("angle", [0.0, 1e-8, 0.05, 0.1, 1.3, np.pi - 1e-4])
def test_sek3_exp_log_and_matrix_exponential(K, angle):
    xi = _random_xi(K, angle) if angle > 0 else np.concatenate([np.zeros(3), RNG.normal(size=3 * K)])
    X = lie.sek3_exp(xi)
    np.testing.assert_allclose(X, expm(lie.sek3_hat(xi)), atol=1e-12)
    np.testing.assert_allclose(lie.sek3_vee(lie.sek3_hat(xi)), xi, atol=1e-15)
    np.testing.assert_allclose(lie.sek3_exp(lie.sek3_log(X)), X, atol=1e-10)
    if angle < np.pi - 1e-2:
        np.testing.assert_allclose(lie.sek3_log(X), xi, atol=1e-11)
        np.testing.assert_allclose(lie.sek3_hat(lie.sek3_log(X)), np.real(logm(X)), atol=1e-7)


@pytest.mark.parametrize("K", [1, 3])
def test_sek3_inverse_compose_and_adjoint_identities(K):
    X, Y = lie.sek3_exp(_random_xi(K, 1.1)), lie.sek3_exp(_random_xi(K, 2.3))
    xi = _random_xi(K, 0.7)
    np.testing.assert_allclose(lie.sek3_compose(X, lie.sek3_inverse(X)), np.eye(3 + K), atol=1e-12)
    # X Exp(xi) X^-1 = Exp(Ad_X xi)
    np.testing.assert_allclose(X @ lie.sek3_exp(xi) @ lie.sek3_inverse(X),
                               lie.sek3_exp(lie.sek3_adjoint(X) @ xi), atol=1e-11)
    # Ad_{XY} = Ad_X Ad_Y and Ad_{X^-1} = Ad_X^-1
    np.testing.assert_allclose(lie.sek3_adjoint(X @ Y), lie.sek3_adjoint(X) @ lie.sek3_adjoint(Y), atol=1e-11)
    np.testing.assert_allclose(lie.sek3_adjoint(lie.sek3_inverse(X)), np.linalg.inv(lie.sek3_adjoint(X)), atol=1e-10)


@pytest.mark.parametrize("K", [1, 3])
@pytest.mark.parametrize("angle", [0.0, 1e-7, 0.08, 0.12, 1.0, 2.9])
def test_sek3_jacobians_against_finite_differences(K, angle):
    xi = _random_xi(K, angle) if angle > 0 else np.concatenate([np.zeros(3), RNG.normal(size=3 * K)])
    X0 = lie.sek3_exp(xi)
    X0inv = lie.sek3_inverse(X0)
    Jl = numerical_jacobian(lambda x: lie.sek3_log(lie.sek3_exp(x) @ X0inv), xi)
    Jr = numerical_jacobian(lambda x: lie.sek3_log(X0inv @ lie.sek3_exp(x)), xi)
    np.testing.assert_allclose(lie.sek3_left_jacobian(xi), Jl, atol=1e-7)
    np.testing.assert_allclose(lie.sek3_right_jacobian(xi), Jr, atol=1e-7)
    n = 3 + 3 * K
    np.testing.assert_allclose(lie.sek3_left_jacobian_inverse(xi) @ lie.sek3_left_jacobian(xi), np.eye(n), atol=1e-11)
    np.testing.assert_allclose(lie.sek3_right_jacobian_inverse(xi) @ lie.sek3_right_jacobian(xi), np.eye(n), atol=1e-11)
    # J_l = Ad_{Exp(xi)} J_r
    np.testing.assert_allclose(lie.sek3_left_jacobian(xi), lie.sek3_adjoint(X0) @ lie.sek3_right_jacobian(xi), atol=1e-11)


def test_batched_calls_equal_single_calls():
    xis = np.stack([_random_xi(3, a) for a in (0.0 + 1e-9, 0.05, 0.5, 3.0)]).reshape(2, 2, 12)
    X = lie.sek3_exp(xis)
    assert X.shape == (2, 2, 6, 6)
    for i in range(2):
        for j in range(2):
            np.testing.assert_allclose(X[i, j], lie.sek3_exp(xis[i, j]), atol=0)
            np.testing.assert_allclose(lie.sek3_left_jacobian(xis)[i, j], lie.sek3_left_jacobian(xis[i, j]), atol=0)
            np.testing.assert_allclose(lie.sek3_log(X)[i, j], lie.sek3_log(X[i, j]), atol=0)


def test_the_compiled_kernels_lie_functions_equal_the_python_ones():
    """inekf/kernel.py keeps its own hat, Exp and Log for the compiled loop: equal to lie.py's, near 0, generic and
    near pi."""
    from drs_smoother.inekf import kernel
    rng = np.random.default_rng(7)
    phis = [np.zeros(3), np.array([1e-9, -2e-9, 5e-10])] + [rng.normal(size=3) for _ in range(20)]
    axis = rng.normal(size=3)
    phis += [axis / np.linalg.norm(axis) * (np.pi - 1e-6)]
    for phi in phis:
        W = np.empty((3, 3))
        kernel._hat(phi, W)
        np.testing.assert_array_equal(W, lie.hat(phi))
        np.testing.assert_allclose(kernel.so3_exp(phi), lie.so3_exp(phi), atol=1e-14)
        R = lie.so3_exp(phi)
        np.testing.assert_allclose(lie.so3_exp(kernel.so3_log(R)), R, atol=1e-12)
        np.testing.assert_allclose(kernel.so3_log(R), lie.so3_log(R), atol=1e-8)
