"""The one numerical-derivative helper the tests share (central differences)."""
from __future__ import annotations

import numpy as np


def numerical_jacobian(f, x: np.ndarray, eps: float = 1e-6, plus=None, minus=None) -> np.ndarray:
    """d f / d x by central differences.

    plus(x, d) is the retraction (default x + d) and minus(y, y0) the local
    coordinates of the output (default y - y0), so the same helper serves
    vector spaces and manifolds.
    """
    plus = plus or (lambda x0, d: x0 + d)
    minus = minus or (lambda y, y0: np.asarray(y) - np.asarray(y0))
    x = np.asarray(x, dtype=float)
    y0 = f(x)
    n = x.shape[-1] if x.ndim else 1
    cols = []
    for i in range(n):
        d = np.zeros(n)
        d[i] = eps
        cols.append((np.ravel(minus(f(plus(x, d)), y0)) - np.ravel(minus(f(plus(x, -d)), y0))) / (2 * eps))
    return np.stack(cols, axis=-1)
