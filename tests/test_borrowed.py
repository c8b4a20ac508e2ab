"""inekf.borrowed: a StructRef's arrays taken for a call without reference counting."""
import sys

import numpy as np
from numba import njit

from drs_smoother.inekf.borrowed import borrowed_field
from drs_smoother.inekf.loop_args import bundle


@njit
def _scale_through_borrowed(kept, k):
    g = borrowed_field(kept, "arrays")
    a, (b, flag), c = g[0], g[1], g[2]
    for i in range(a.shape[0]):
        a[i] *= k
    if flag:
        b[:] += c
    return a.sum() + b.sum()


def test_borrowed_arrays_are_the_callers_data_and_leak_no_reference():
    a, b = np.arange(4.0), np.ones((2, 2))[:, 0]          # b: a strided view
    kept = bundle((a, (b, True), 0.5))
    before = sys.getrefcount(a), sys.getrefcount(b)
    total = 0.0
    for _ in range(1000):
        total = _scale_through_borrowed(kept, 1.0)
    assert (sys.getrefcount(a), sys.getrefcount(b)) == before
    assert total == 6.0 + 2 * (1.0 + 1000 * 0.5)
    _scale_through_borrowed(kept, 2.0)
    np.testing.assert_array_equal(a, [0.0, 2.0, 4.0, 6.0])   # written through: the same memory
    np.testing.assert_array_equal(b, [501.5, 501.5])
