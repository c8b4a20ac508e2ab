"""What the kinds' compiled updates share: the innovation terms of an update added to the counters."""
from __future__ import annotations

from ...numba_cache import njit
from ..registers import F_NIS_SUM, I_NIS_DOF


@njit(cache=True, internal=True, inline="always")
def count_innovations(reg, code, w2, logd, rows_per_column, first_rows):
    """Add an update's per-row NIS and log det S terms (kernel.update_rows; the trials' mean) to the
    total and to the innovation kinds of kind `code`: within each column of rows_per_column rows, the
    first first_rows to its innovation kind 0, the rest to kind 1."""
    M, k = w2.shape
    for a in range(k):
        slot = 0 if a % rows_per_column < first_rows else 1
        nis, ld = 0.0, 0.0
        for m in range(M):
            nis += w2[m, a]
            ld += logd[m, a]
        reg.sf[F_NIS_SUM] += nis / M
        reg.si[I_NIS_DOF] += 1
        reg.innovations[code, slot, 0] += nis / M
        reg.innovations[code, slot, 1] += ld / M
        reg.innovations[code, slot, 2] += 1.0


@njit(cache=True, internal=True)
def skip_nothing(t, r, reg, streams, out):
    """The skip of a kind that counts nothing before the first IMU sample."""
    return

