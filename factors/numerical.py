"""The one numerical-derivative helper of the factors: central differences on the manifold.

Each variable is perturbed through its own retract, and the error difference is taken
in R^n, so the result is comparable to a factor's analytic Jacobians (GTSAM's
numericalDerivative convention)."""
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


def numerical_jacobians(error, values: list, eps: float = 1e-6) -> list[np.ndarray]:
    """d error(*values) / d value_i for every argument, by central differences of retract."""
    out = []
    for i, v in enumerate(values):
        n = dimension(v)
        cols = []
        for k in range(n):
            d = np.zeros(n)
            d[k] = eps
            plus = list(values)
            minus = list(values)
            plus[i], minus[i] = retract(v, d), retract(v, -d)
            cols.append((np.asarray(error(*plus)) - np.asarray(error(*minus))) / (2 * eps))
        out.append(np.stack(cols, axis=-1))
    return out
