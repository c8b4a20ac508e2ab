"""The project's numerical derivatives (the factors' tests and every other test): central differences.

numerical_jacobian: one argument, with an optional retraction of the input and local coordinates
of the output (vector spaces and manifolds alike). numerical_jacobians: every argument of a factor's
error, each perturbed through its own retract, the error difference taken in R^n, so the result is
comparable to a factor's analytic Jacobians (GTSAM's numericalDerivative convention)."""
from __future__ import annotations

import numpy as np


def retract(value, delta: np.ndarray):
    """x (+) delta for GTSAM manifold objects and numpy vectors."""
    if isinstance(value, np.ndarray):
        return value + delta
    return value.retract(delta)


def dimension(value) -> int:
    if isinstance(value, np.ndarray):
        return value.shape[0]
    return len(value.localCoordinates(value))


def numerical_jacobian(f, x, eps: float = 1e-6, plus=None, minus=None, n: int | None = None) -> np.ndarray:
    """d f / d x by central differences. plus(x, d) is the retraction (default x + d), minus(y, y0) the local
    coordinates of the output (default y - y0); n: the tangent dimension (default x's length)."""
    plus = plus or (lambda x0, d: x0 + d)
    minus = minus or (lambda y, y0: np.asarray(y) - np.asarray(y0))
    if n is None:                         # a vector
        x = np.asarray(x, dtype=float)
        n = x.shape[-1] if x.ndim else 1
    y0 = f(x)
    cols = []
    for i in range(n):
        d = np.zeros(n)
        d[i] = eps
        cols.append((np.ravel(minus(f(plus(x, d)), y0)) - np.ravel(minus(f(plus(x, -d)), y0))) / (2 * eps))
    return np.stack(cols, axis=-1)


def numerical_jacobians(error, values: list, eps: float = 1e-6) -> list[np.ndarray]:
    """d error(*values) / d value_i for every argument, by central differences of its retract."""
    def one(i):
        def f(v):
            args = list(values)
            args[i] = v
            return np.asarray(error(*args))
        return numerical_jacobian(f, values[i], eps, plus=retract, n=dimension(values[i]))
    return [one(i) for i in range(len(values))]
