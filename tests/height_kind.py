"""A measurement kind the package does not have, for tests/test_kinds.py: the base's height above the
world's origin (an altimeter), z = h - p_z with Hartley's sign convention z = -H xi. It is one module
of the kinds/ protocol, registered with one line (REGISTRY.extended(height_kind))."""
import numpy as np

from drs_smoother.errors import DrsError
from drs_smoother.inekf import kernel
from drs_smoother.inekf.histories import Growing
from drs_smoother.inekf.kinds.counting import count_innovations, skip_nothing
from drs_smoother.numba_cache import njit

LABEL = "base_height"
CODE = 7
PRIORITY = 2
PROPAGATES = True
COUNTERS = ("updates_height",)
FLOAT_COUNTERS = ()
INNOVATIONS = ("base height",)
N_UPDATES = 0
skip = skip_nothing


def payload(f, height_m, std_m):
    if not (np.isfinite(height_m) and std_m > 0):
        raise DrsError(f"add base_height: height {height_m} m, std {std_m} m: finite and positive std needed")
    return float(height_m), float(std_m) ** 2


class History:
    per_batch = False

    def __init__(self, f):
        self.h, self.var = Growing(), Growing()

    def append(self, t, payload):
        self.h.append(payload[0])
        self.var.append(payload[1])
        return self.h.n - 1

    def begin_log(self, log, kin):
        return

    def arrays(self):
        return self.h.buffer, self.var.buffer


def log_times(log, kin_t):
    return None                  # logs have no such stream: it is streamed with OnlineFilter.add


def send(f, log, t, r, kin):
    raise DrsError("base_height: logs have no such stream")


@njit(cache=False)
def apply(t, r, d, P, x, reg, streams, out):
    M, n = P.shape[0], P.shape[1]
    z, H, N = np.empty((M, 1)), np.zeros((M, 1, n)), np.empty((M, 1, 1))
    for m in range(M):
        z[m, 0] = streams[CODE][0][r] - x.p[m, 2]
        H[m, 0, 0], H[m, 0, 1] = x.p[m, 1], -x.p[m, 0]          # row z of -p^
        H[m, 0, 8] = 1.0
        N[m, 0, 0] = streams[CODE][1][r]
    w2, logd = kernel.update_rows(x.R, x.v, x.p, d, x.bias, P, z, H, N, x.Rf)
    count_innovations(reg, CODE, w2, logd, 1, 1)
    reg.counts[CODE, N_UPDATES] += 1
    return d, P
