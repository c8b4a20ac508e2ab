"""Checks of the values handed to the online filter's add calls: one line naming the call and argument."""
from __future__ import annotations

import math

import numpy as np

from ...errors import DrsError

FLOAT64 = np.dtype(np.float64)      # (an array made by compiled code has its own equal one: `is`, then ==)


def vector(x, shape: tuple, what: str, nan_ok: bool = False) -> np.ndarray:
    """x as a float array of the given shape, finite (NaN allowed with nan_ok), else a one-line error."""
    if type(x) is np.ndarray and (x.dtype is FLOAT64 or x.dtype == FLOAT64) and x.shape == shape and \
            math.isfinite(sum(x.tolist() if x.ndim == 1 else x.ravel().tolist())):
        return x                                # (the streaming calls' usual argument: checked in ~0.3 us)
    a = as_floats(x, what)
    if a.shape != shape:
        raise DrsError(f"{what}: expected shape {shape}, got {a.shape}")
    if not math.isfinite(sum(a.ravel().tolist())) and not (np.isfinite(a) | (nan_ok & np.isnan(a))).all():
        raise DrsError(f"{what}: not finite ({a.tolist()})")
    return a


def plain_values(arrays: tuple, sizes: tuple) -> list | None:
    """The values of float64 NumPy vectors of the given sizes, all finite, as one list (the streaming calls' usual
    arguments, checked in one pass); None otherwise (the caller's full checks then name what is wrong)."""
    values = []
    for x, n in zip(arrays, sizes):
        if type(x) is not np.ndarray or not (x.dtype is FLOAT64 or x.dtype == FLOAT64) or x.shape != (n,):
            return None
        values += x.tolist()
    return values if math.isfinite(sum(values)) else None


def floats(x, n: int, what: str) -> list:
    """x (n values) as a list of finite floats (vector's checks and messages)."""
    if type(x) is np.ndarray and (x.dtype is FLOAT64 or x.dtype == FLOAT64) and x.shape == (n,):
        values = x.tolist()
        if math.isfinite(sum(values)):
            return values
    return vector(x, (n,), what).tolist()


def as_floats(x, what: str) -> np.ndarray:
    """x as a float array, or a one-line error naming the argument (complex numbers, text, ragged lists)."""
    if type(x) is np.ndarray and x.dtype.kind == "f":
        return np.asarray(x, dtype=float)
    given = type(x).__name__
    try:
        if not isinstance(x, np.ndarray):
            x = np.asarray(x)
        if x.dtype.kind == "c":
            raise DrsError(f"{what}: complex numbers ({x.dtype})")      # (NumPy would drop their imaginary parts)
        return np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DrsError(f"{what}: not real numbers ({given}: {exc})") from None
