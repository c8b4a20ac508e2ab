"""Small linear-algebra helpers shared by the factors (NumPy only)."""
import numpy as np


def hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix of a 3-vector: hat(w) @ x = w x x."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of one rotation matrix (GTSAM's Rot3.Logmap)."""
    import gtsam
    return np.asarray(gtsam.Rot3.Logmap(gtsam.Rot3(np.asarray(R, float))))


def so3_right_jacobian_inverse(phi: np.ndarray) -> np.ndarray:
    """J_r^-1(phi) = I + phi^/2 + (1/t^2 - (1 + cos t) / (2 t sin t)) phi^2 (series below 1e-4 rad):
    Log(Exp(phi) Exp(d)) = phi + J_r^-1(phi) d + O(d^2)."""
    t = float(np.linalg.norm(phi))
    W = hat(phi)
    c = 1.0 / 12.0 + t * t / 720.0 if t < 1e-4 else 1.0 / t ** 2 - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t))
    return np.eye(3) + 0.5 * W + c * W @ W
