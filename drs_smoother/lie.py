"""SO(3) and SE_K(3) in closed form, batched over leading axes.

SE_K(3) ("extended poses" with K point columns) is the group of matrices

    X = [[R, t_1, ..., t_K], [0, I_K]]    (size 3+K),

with tangent vector xi = [phi, rho_1, ..., rho_K] (size 3+3K) in this
project's order (Hartley's): rotation first, then the columns in their
order, e.g. [xi_R, xi_v, xi_p, xi_d] for the biped state [R, v, p, d].
Every function accepts arrays with any number of leading batch axes.

Conventions: Exp(xi) = expm(xi^); the left Jacobian J_l satisfies
Exp(xi + d) ~ Exp(J_l(xi) d) Exp(xi), the right Jacobian
Exp(xi + d) ~ Exp(xi) Exp(J_r(xi) d); J_r(xi) = J_l(-xi).
Closed forms follow Barfoot, "State Estimation for Robotics" (2017), with
Taylor series below SMALL_ANGLE so that nothing divides by a tiny angle.
"""
from __future__ import annotations

import numpy as np

from .numba_cache import njit

SMALL_ANGLE = 0.1  # rad; below it the trigonometric coefficients use 8th-order series


# --------------------------------------------------------------------------- SO(3)

# hat(w) = w @ _HAT_MAP reshaped: one matrix product (fast on small batches)
_LEVI = np.zeros((3, 3, 3))
_LEVI[0, 1, 2] = _LEVI[1, 2, 0] = _LEVI[2, 0, 1] = 1.0
_LEVI[0, 2, 1] = _LEVI[2, 1, 0] = _LEVI[1, 0, 2] = -1.0
_HAT_MAP = -_LEVI.reshape(9, 3).T.copy()
I3 = np.eye(3)


def hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix w^ (..., 3, 3) of w (..., 3): w^ x = w x x."""
    w = np.asarray(w, dtype=float)
    return (w @ _HAT_MAP).reshape(w.shape[:-1] + (3, 3))


def vee(W: np.ndarray) -> np.ndarray:
    """Inverse of hat: (..., 3, 3) -> (..., 3), using the antisymmetric part."""
    W = np.asarray(W, dtype=float)
    return 0.5 * np.stack([W[..., 2, 1] - W[..., 1, 2],
                           W[..., 0, 2] - W[..., 2, 0],
                           W[..., 1, 0] - W[..., 0, 1]], axis=-1)


# Taylor coefficients in powers of t^2 (rows: a, b, c, q2, q3; columns: t^0 .. t^8), below SMALL_ANGLE
SERIES = np.array([
    [1, -1 / 6, 1 / 120, -1 / 5040, 1 / 362880],
    [1 / 2, -1 / 24, 1 / 720, -1 / 40320, 1 / 3628800],
    [1 / 6, -1 / 120, 1 / 5040, -1 / 362880, 1 / 39916800],
    [1 / 24, -1 / 720, 1 / 40320, -1 / 3628800, 1 / 479001600],
    [1 / 120, -1 / 2520, 1 / 120960, -1 / 9979200, 0.0],
])


def _series(t2):
    powers = t2[..., None] ** np.arange(5)
    out = powers @ SERIES.T
    return tuple(out[..., k] for k in range(5))


def _exact(t):
    sn, cs = np.sin(t), np.cos(t)
    t2 = t * t
    return (sn / t, (1 - cs) / t2, (t - sn) / (t2 * t), (t2 + 2 * cs - 2) / (2 * t2 * t2),
            (2 * t - 3 * sn + t * cs) / (2 * t2 * t2 * t))


def _coefficients(theta: np.ndarray):
    """Return (a, b, c, q2, q3) as functions of the angle t, series-safe near 0.

    a = sin t / t, b = (1 - cos t)/t^2, c = (t - sin t)/t^3 (SO(3)), and the
    two coefficients of Barfoot's Q matrix (eq. 7.86):
    q2 = (t^2 + 2 cos t - 2)/(2 t^4), q3 = (2 t - 3 sin t + t cos t)/(2 t^5).
    Below SMALL_ANGLE, 8th-order Taylor series (error < 1e-16 relative).
    """
    t = np.asarray(theta, dtype=float)
    small = t < SMALL_ANGLE
    if small.all():
        return _series(t * t)
    if not small.any():
        return _exact(t)
    ser = _series(t * t)
    ex = _exact(np.where(small, SMALL_ANGLE, t))
    return tuple(np.where(small, s_, e_) for s_, e_ in zip(ser, ex))


def _angle(phi: np.ndarray) -> np.ndarray:
    return np.sqrt(np.sum(phi * phi, axis=-1))


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix Exp(phi) (Rodrigues) for rotation vectors phi (..., 3)."""
    phi = np.asarray(phi, dtype=float)
    a, b, *_ = _coefficients(_angle(phi))
    W = hat(phi)
    return np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (broadcasting), faster than np.cross for small arrays."""
    if a.ndim == 1 and b.ndim == 1:
        x0, x1, x2 = float(a[0]), float(a[1]), float(a[2])
        y0, y1, y2 = float(b[0]), float(b[1]), float(b[2])
        return np.array([x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0])
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def rotation_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of rotation matrices (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    if R.ndim == 3 and len(R) > 50000:          # in pieces: the candidates take 16 numbers per matrix
        return np.concatenate([_rotation_to_quat(R[a:a + 50000]) for a in range(0, len(R), 50000)])
    return _rotation_to_quat(R)


def _rotation_to_quat(R: np.ndarray) -> np.ndarray:
    tr = np.trace(R, axis1=-2, axis2=-1)
    d0, d1, d2 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    # Four candidate expressions; each is well conditioned where its pivot is largest.
    cand = np.stack([
        np.stack([1 + tr, R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1),
        np.stack([R[..., 2, 1] - R[..., 1, 2], 1 + d0 - d1 - d2, R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0]], -1),
        np.stack([R[..., 0, 2] - R[..., 2, 0], R[..., 0, 1] + R[..., 1, 0], 1 - d0 + d1 - d2, R[..., 1, 2] + R[..., 2, 1]], -1),
        np.stack([R[..., 1, 0] - R[..., 0, 1], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1], 1 - d0 - d1 + d2], -1),
    ], axis=-2)
    pivot = np.argmax(np.stack([tr, d0, d1, d2], -1), axis=-1)
    q = np.take_along_axis(cand, pivot[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_wxyz_to_rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions (w, x, y, z); the quaternion is normalised first."""
    q = np.asarray(q, dtype=float)
    return _quat_rotations(np.ascontiguousarray(q.reshape(-1, 4))).reshape(q.shape[:-1] + (3, 3))


@njit(cache=True)
def _quat_rotations(q):
    """(N, 3, 3) rotations of (N, 4) quaternions (w, x, y, z), compiled."""
    R = np.empty((q.shape[0], 3, 3))
    for i in range(q.shape[0]):
        quat_rotation_into(q[i, 0], q[i, 1], q[i, 2], q[i, 3], R[i])
    return R


@njit(cache=True, internal=True, inline="always")
def quat_rotation_into(qw, qx, qy, qz, R):
    """R (3, 3) <- the rotation of the quaternion (w, x, y, z) normalised (NaN for a zero one), compiled."""
    s = np.sqrt(qw ** 2 + qx ** 2 + qy ** 2 + qz ** 2)
    if s == 0.0:
        s = np.nan                  # no rotation: NaN, as NumPy's division gave
    w, x, y, z = qw / s, qx / s, qy / s, qz / s
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector Log(R) in [0, pi], via the quaternion (accurate near 0 and near pi)."""
    q = rotation_to_quat_wxyz(R)
    w, v = q[..., 0], q[..., 1:]
    n = np.linalg.norm(v, axis=-1)
    # phi = v * 2 atan2(n, w) / n; the ratio -> 2/w (1 - n^2/(3 w^2)) as n -> 0 (w ~ 1 there).
    small = n < 1e-6
    ratio = np.where(small, 2.0 / np.maximum(w, 0.5) * (1 - n**2 / (3 * np.maximum(w, 0.5) ** 2)),
                     2.0 * np.arctan2(n, w) / np.where(small, 1.0, n))
    return v * ratio[..., None]


def so3_left_jacobian(phi: np.ndarray) -> np.ndarray:
    """J_l(phi) = I + b phi^ + c phi^2: d Exp(phi) ~ Exp(J_l d) Exp(phi)."""
    _, b, c, _, _ = _coefficients(_angle(phi))
    W = hat(phi)
    return np.eye(3) + b[..., None, None] * W + c[..., None, None] * (W @ W)


def so3_right_jacobian(phi: np.ndarray) -> np.ndarray:
    """J_r(phi) = J_l(-phi): Exp(phi + d) ~ Exp(phi) Exp(J_r d)."""
    return so3_left_jacobian(-np.asarray(phi, dtype=float))


def so3_left_jacobian_inverse(phi: np.ndarray) -> np.ndarray:
    """J_l(phi)^-1 = I - phi^/2 + (1/t^2 - cot(t/2)/(2t)) phi^2, regular on [0, 2 pi)."""
    phi = np.asarray(phi, dtype=float)
    t = _angle(phi)
    small = t < SMALL_ANGLE
    ts = np.where(small, 1.0, t)
    t2 = t * t
    k = np.where(small, 1 / 12 + t2 / 720 + t2 * t2 / 30240 + t2**3 / 1209600,
                 1 / ts**2 - 1 / (2 * ts * np.tan(ts / 2)))
    W = hat(phi)
    return np.eye(3) - 0.5 * W + k[..., None, None] * (W @ W)


def so3_right_jacobian_inverse(phi: np.ndarray) -> np.ndarray:
    """J_r(phi)^-1 = J_l(-phi)^-1."""
    return so3_left_jacobian_inverse(-np.asarray(phi, dtype=float))


# --------------------------------------------------------------------------- SE_K(3)

def n_columns(xi_or_X: np.ndarray, is_matrix: bool) -> int:
    """K of a tangent vector (3+3K,) or a group matrix (3+K, 3+K)."""
    size = xi_or_X.shape[-1]
    return size - 3 if is_matrix else (size - 3) // 3


def sek3_hat(xi: np.ndarray) -> np.ndarray:
    """Lie-algebra matrix (..., 3+K, 3+K) of xi = [phi, rho_1..rho_K] (..., 3+3K)."""
    xi = np.asarray(xi, dtype=float)
    K = n_columns(xi, False)
    M = np.zeros(xi.shape[:-1] + (3 + K, 3 + K))
    M[..., :3, :3] = hat(xi[..., :3])
    M[..., :3, 3:] = np.swapaxes(xi[..., 3:].reshape(xi.shape[:-1] + (K, 3)), -1, -2)
    return M


def sek3_vee(M: np.ndarray) -> np.ndarray:
    """Inverse of sek3_hat."""
    M = np.asarray(M, dtype=float)
    rho = np.swapaxes(M[..., :3, 3:], -1, -2).reshape(M.shape[:-2] + (-1,))
    return np.concatenate([vee(M[..., :3, :3]), rho], axis=-1)


def sek3_make(R: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """Group matrix from R (..., 3, 3) and point columns (..., K, 3)."""
    R = np.asarray(R, dtype=float)
    columns = np.asarray(columns, dtype=float)
    K = columns.shape[-2]
    X = np.zeros(R.shape[:-2] + (3 + K, 3 + K))
    X[..., :3, :3] = R
    X[..., :3, 3:] = np.swapaxes(columns, -1, -2)
    X[..., 3:, 3:] = np.eye(K)
    return X


def sek3_split(X: np.ndarray):
    """(R (..., 3, 3), columns (..., K, 3)) of a group matrix."""
    return X[..., :3, :3], np.swapaxes(X[..., :3, 3:], -1, -2)


def sek3_exp(xi: np.ndarray) -> np.ndarray:
    """Exp(xi) = [[Exp(phi), J_l(phi) rho_1, ...], [0, I]]."""
    xi = np.asarray(xi, dtype=float)
    K = n_columns(xi, False)
    phi = xi[..., :3]
    rho = xi[..., 3:].reshape(xi.shape[:-1] + (K, 3))
    Jl = so3_left_jacobian(phi)
    cols = np.einsum("...ij,...kj->...ki", Jl, rho)
    return sek3_make(so3_exp(phi), cols)


def sek3_log(X: np.ndarray) -> np.ndarray:
    """Log(X) = [Log(R), J_l(phi)^-1 t_1, ...]."""
    R, cols = sek3_split(np.asarray(X, dtype=float))
    phi = so3_log(R)
    rho = np.einsum("...ij,...kj->...ki", so3_left_jacobian_inverse(phi), cols)
    return np.concatenate([phi, rho.reshape(rho.shape[:-2] + (-1,))], axis=-1)


def sek3_inverse(X: np.ndarray) -> np.ndarray:
    """X^-1 = [[R^T, -R^T t_1, ...], [0, I]] without a general matrix inverse."""
    R, cols = sek3_split(np.asarray(X, dtype=float))
    Rt = np.swapaxes(R, -1, -2)
    return sek3_make(Rt, -np.einsum("...ij,...kj->...ki", Rt, cols))


def sek3_compose(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """X Y (plain matrix product; kept for readability and batching)."""
    return np.asarray(X, dtype=float) @ np.asarray(Y, dtype=float)


def sek3_adjoint(X: np.ndarray) -> np.ndarray:
    """Ad_X (..., 3+3K, 3+3K): X Exp(xi) X^-1 = Exp(Ad_X xi); blocks [[R, 0], [t_i^ R, R]]."""
    R, cols = sek3_split(np.asarray(X, dtype=float))
    K = cols.shape[-2]
    n = 3 + 3 * K
    Ad = np.zeros(R.shape[:-2] + (n, n))
    Ad[..., :3, :3] = R
    tR = hat(cols) @ R[..., None, :, :]
    for i in range(K):
        s = 3 + 3 * i
        Ad[..., s:s + 3, s:s + 3] = R
        Ad[..., s:s + 3, :3] = tR[..., i, :, :]
    return Ad


def se3_q_matrix(phi: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Barfoot's Q(phi, rho): the off-diagonal block of the SE(3) left Jacobian."""
    phi = np.asarray(phi, dtype=float)
    rho = np.asarray(rho, dtype=float)
    _, _, c, q2, q3 = _coefficients(_angle(phi))
    P, Rh = hat(phi), hat(rho)
    PR, RP = P @ Rh, Rh @ P
    PRP = PR @ P
    c, q2, q3 = (x[..., None, None] for x in (c, q2, q3))
    return (0.5 * Rh + c * (PR + RP + PRP)
            + q2 * (P @ PR + RP @ P - 3 * PRP)
            + q3 * (PRP @ P + P @ PRP))


def sek3_left_jacobian(xi: np.ndarray) -> np.ndarray:
    """J_l(xi) = [[J_l(phi), 0], [Q(phi, rho_i), J_l(phi)]] (block lower triangular)."""
    xi = np.asarray(xi, dtype=float)
    K = n_columns(xi, False)
    phi = xi[..., :3]
    n = 3 + 3 * K
    J = np.zeros(xi.shape[:-1] + (n, n))
    Jl = so3_left_jacobian(phi)
    J[..., :3, :3] = Jl
    for i in range(K):
        s = 3 + 3 * i
        J[..., s:s + 3, s:s + 3] = Jl
        J[..., s:s + 3, :3] = se3_q_matrix(phi, xi[..., s:s + 3])
    return J


def sek3_right_jacobian(xi: np.ndarray) -> np.ndarray:
    """J_r(xi) = J_l(-xi)."""
    return sek3_left_jacobian(-np.asarray(xi, dtype=float))


def sek3_left_jacobian_inverse(xi: np.ndarray) -> np.ndarray:
    """J_l(xi)^-1 in closed form: [[Jl^-1, 0], [-Jl^-1 Q_i Jl^-1, Jl^-1]]."""
    xi = np.asarray(xi, dtype=float)
    K = n_columns(xi, False)
    phi = xi[..., :3]
    n = 3 + 3 * K
    Ji = so3_left_jacobian_inverse(phi)
    J = np.zeros(xi.shape[:-1] + (n, n))
    J[..., :3, :3] = Ji
    for i in range(K):
        s = 3 + 3 * i
        J[..., s:s + 3, s:s + 3] = Ji
        J[..., s:s + 3, :3] = -Ji @ se3_q_matrix(phi, xi[..., s:s + 3]) @ Ji
    return J


def sek3_right_jacobian_inverse(xi: np.ndarray) -> np.ndarray:
    """J_r(xi)^-1 = J_l(-xi)^-1."""
    return sek3_left_jacobian_inverse(-np.asarray(xi, dtype=float))
