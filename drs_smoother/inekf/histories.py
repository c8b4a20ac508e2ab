"""Causal histories of the input streams: what the online estimators know at time t.

Measurements are appended as they arrive (in time order); a query at time t uses only
samples at or before t, so the log-based runs and the online ones see the same values:
- the surface: the latest sample extrapolated with its own twist (exact for a
  stationary floor and for constant twists), its velocities also to first order
  (surface_motion_at), and a trailing-window mean normal;
- the measured contact-point velocity v~d: the latest sample, valid while it is at most
  `max_gap_s` old (zero-order hold), and its integral over an interval.
"""
from __future__ import annotations

import math

import numpy as np

from ..lie import quat_rotation_into, quat_wxyz_to_rotation
from ..numba_cache import CompiledCall, njit
from .borrowed import borrowed_field
from .kernel import small_matvec, so3_exp_tuple
from .loop_args import args_type, bundle


@njit(cache=True)
def surface_velocity_field(surf_t, surf_R, surf_p, surf_v, surf_w, n, t, u_belt_surface, first_order):
    """(3, 4) [a | W]: the surface's material velocity a + W x at world point x at t, from its first n samples:
    W = w_s^, a = v_s - w_s x p_s + R_s u_belt (the twist first-order between samples, surface_motion_at, or held,
    surface_at)."""
    if first_order:
        R_s, p_s, v_s, w_s = surface_motion_at(surf_t, surf_R, surf_p, surf_v, surf_w, n, t)
    else:
        R_s, p_s, v_s, w_s = surface_at(surf_t, surf_R, surf_p, surf_v, surf_w, n, t)
    belt = small_matvec(R_s, u_belt_surface)
    out = np.zeros((3, 4))
    out[0, 2], out[0, 3], out[1, 3] = -w_s[2], w_s[1], -w_s[0]          # W = w_s x
    out[1, 1], out[2, 1], out[2, 2] = w_s[2], -w_s[1], w_s[0]
    for i in range(3):
        out[i, 0] = v_s[i] - (out[i, 1] * p_s[0] + out[i, 2] * p_s[1] + out[i, 3] * p_s[2]) + belt[i]
    return out


@njit(cache=True, internal=True)
def latest_index(ts, n, t):
    """Index of the latest of the first n samples at or before t (-1: none)."""
    return np.searchsorted(ts[:n], t, side="right") - 1


@njit(cache=True, internal=True)
def _row_times(e, Ri, c):
    """Element c of the row e (3-tuple) times the 3x3 Ri, skipping e's zeros (small_matmul's order)."""
    acc = 0.0
    for k in range(3):
        if e[k] != 0.0:
            acc += e[k] * Ri[k, c]
    return acc


@njit(cache=True, internal=True)
def surface_values(surf_t, surf_R, surf_p, surf_v, surf_w, n, t, first_order):
    """(R, p, v, w) of the surface at t as tuples (R: its rows; no array made: the loop calls this at every step),
    from the latest of the first n samples at or before t (the first one before the first), extrapolated with its
    own twist; with first_order, v and w interpolated linearly between the samples around t, or past the latest one
    extrapolated with the rate of change of the last two (for at most twice their interval; held beyond, and with a
    single sample), the position also with that acceleration."""
    latest = latest_index(surf_t, n, t)
    i = max(latest, 0)
    h = max(t - surf_t[i], 0.0)
    Ri = surf_R[i]
    if h > 0:
        E = so3_exp_tuple(surf_w[i, 0] * h, surf_w[i, 1] * h, surf_w[i, 2] * h)
        R = ((_row_times(E[0], Ri, 0), _row_times(E[0], Ri, 1), _row_times(E[0], Ri, 2)),
             (_row_times(E[1], Ri, 0), _row_times(E[1], Ri, 1), _row_times(E[1], Ri, 2)),
             (_row_times(E[2], Ri, 0), _row_times(E[2], Ri, 1), _row_times(E[2], Ri, 2)))
    else:
        R = ((Ri[0, 0], Ri[0, 1], Ri[0, 2]), (Ri[1, 0], Ri[1, 1], Ri[1, 2]), (Ri[2, 0], Ri[2, 1], Ri[2, 2]))
    p = (surf_p[i, 0] + surf_v[i, 0] * h, surf_p[i, 1] + surf_v[i, 1] * h, surf_p[i, 2] + surf_v[i, 2] * h)
    v = (surf_v[i, 0], surf_v[i, 1], surf_v[i, 2])
    w = (surf_w[i, 0], surf_w[i, 1], surf_w[i, 2])
    if not first_order or latest < 0:                 # (before the first sample: held)
        return R, p, v, w
    if i + 1 < n:                                     # a sample after t: interpolate
        j, k = i, i + 1
    elif i >= 1:                                      # extrapolate from the last two
        j, k = i - 1, i
    else:
        return R, p, v, w
    span = surf_t[k] - surf_t[j]
    if not span > 0.0 or h > 2.0 * span:
        return R, p, v, w
    a0, a1, a2 = ((surf_v[k, 0] - surf_v[j, 0]) / span, (surf_v[k, 1] - surf_v[j, 1]) / span,
                  (surf_v[k, 2] - surf_v[j, 2]) / span)
    v = (surf_v[i, 0] + a0 * h, surf_v[i, 1] + a1 * h, surf_v[i, 2] + a2 * h)
    p = (p[0] + 0.5 * a0 * h * h, p[1] + 0.5 * a1 * h * h, p[2] + 0.5 * a2 * h * h)
    w = (surf_w[i, 0] + (surf_w[k, 0] - surf_w[j, 0]) / span * h,
         surf_w[i, 1] + (surf_w[k, 1] - surf_w[j, 1]) / span * h,
         surf_w[i, 2] + (surf_w[k, 2] - surf_w[j, 2]) / span * h)
    return R, p, v, w


@njit(cache=True, internal=True)
def _as_arrays(values):
    """surface_values' (R, p, v, w) as arrays (3, 3), (3,), (3,), (3,)."""
    R_t, p_t, v_t, w_t = values
    R, p, v, w = np.empty((3, 3)), np.empty(3), np.empty(3), np.empty(3)
    for r in range(3):
        for c in range(3):
            R[r, c] = R_t[r][c]
        p[r], v[r], w[r] = p_t[r], v_t[r], w_t[r]
    return R, p, v, w


@njit(cache=True)
def surface_at(surf_t, surf_R, surf_p, surf_v, surf_w, n, t):
    """(R, p, v, w) of the surface at t from the latest of the first n samples at or before t (the first
    one before the first), extrapolated with its own twist (surface_values, as arrays)."""
    return _as_arrays(surface_values(surf_t, surf_R, surf_p, surf_v, surf_w, n, t, False))


@njit(cache=True)
def surface_motion_at(surf_t, surf_R, surf_p, surf_v, surf_w, n, t):
    """(R, p, v, w) of the surface at t with its velocities first-order (surface_values, as arrays). The contact
    point's v~d at an IMU step's own time: a held twist misses the surface's acceleration (10 m/s^2 on a platform:
    5 mm/s per ms)."""
    return _as_arrays(surface_values(surf_t, surf_R, surf_p, surf_v, surf_w, n, t, True))


@njit(cache=True)
def surface_normals_at(surf_t, surf_R, surf_p, surf_v, surf_w, n, times):
    """(T, 3) surface normals R_s e3 at each of times (surface_at)."""
    out = np.empty((len(times), 3))
    for i in range(len(times)):
        R, _, _, _ = surface_at(surf_t, surf_R, surf_p, surf_v, surf_w, n, times[i])
        out[i] = R[:, 2]
    return out


@njit(cache=True)
def smoothed_normal(surf_t, surf_nsum, n, t, window_s, noise_std_rad, up):
    """The mean of the sample normals R_s e3 within (t - window_s, t] (the latest one if none) of the first
    n samples (surf_nsum: their cumulative sums), its tilt from 'up' shrunk by 3 x the mean's noise
    (noise / sqrt(samples)), so a level floor yields 'up' exactly. The filter linearises the orientation
    measurement about it: a noisy normal would make yaw falsely observable on a level floor. (In scalars: one
    array made, the result; it runs at every kinematics sample.)"""
    ts = surf_t[:n]
    hi = np.searchsorted(ts, t, side="right")
    lo = np.searchsorted(ts, t - window_s, side="right")
    if hi <= lo:
        hi = max(hi, 1)
        lo = hi - 1
    m0, m1, m2 = surf_nsum[hi - 1, 0], surf_nsum[hi - 1, 1], surf_nsum[hi - 1, 2]
    if lo > 0:
        m0, m1, m2 = m0 - surf_nsum[lo - 1, 0], m1 - surf_nsum[lo - 1, 1], m2 - surf_nsum[lo - 1, 2]
    norm = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
    m0, m1, m2 = m0 / norm, m1 / norm, m2 / norm                      # the mean normal
    a0, a1, a2 = up[1] * m2 - up[2] * m1, up[2] * m0 - up[0] * m2, up[0] * m1 - up[1] * m0      # up x mean
    s = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    tilt = math.atan2(s, m0 * up[0] + m1 * up[1] + m2 * up[2])
    shrunk = max(tilt - 3.0 * noise_std_rad / math.sqrt(hi - lo), 0.0)
    out = up.copy()
    if s > 1e-15:
        k = shrunk / s
        E = so3_exp_tuple(a0 * k, a1 * k, a2 * k)
        for i in range(3):
            out[i] = E[i][0] * up[0] + E[i][1] * up[1] + E[i][2] * up[2]
    return out


@njit(cache=True)
def median_rate_hz(ts, n, recent):
    """1 / the median interval of the latest recent + 1 of the first n samples (0 before two samples,
    inf when the median interval is 0)."""
    lo = max(n - recent - 1, 0)
    if n - lo < 2:
        return 0.0
    med = np.median(np.diff(ts[lo:n]))
    return np.inf if med <= 0 else 1.0 / med


@njit(cache=True)
def foot_velocity_at(fv_t, n, t, max_gap_s):
    """(index of the latest of the first n v~d samples at or before t (-1: none), valid: at most max_gap_s old)."""
    i = latest_index(fv_t, n, t) if n > 0 else -1
    return i, i >= 0 and t - fv_t[i] <= max_gap_s


class Growing:
    """An append-only (N, ...) float array with amortised O(1) appends; `.a` is the filled part. The
    first extend of an empty one takes the given array itself (no copy of a log's stream); it is
    copied before anything is written to it. `Growing.epoch` counts the buffers made or replaced (every
    Growing's): the streaming filter keeps the loop's tuple of stream arrays until it changes."""

    epoch = 0

    def __init__(self, shape: tuple = (), capacity: int = 256, dtype=float):
        self._buf = np.empty((capacity,) + tuple(shape), dtype)
        self.n = 0
        self._shared = False        # _buf is the caller's array: copy before writing
        Growing.epoch += 1

    def append(self, row) -> None:
        n, buf = self.n, self._buf
        if n == buf.shape[0] or self._shared:
            buf = self._buf = np.concatenate([buf, np.empty_like(buf)])
            self._shared = False
            Growing.epoch += 1
        buf[n] = row
        self.n = n + 1

    def reserve(self, n: int) -> None:
        """Room for n rows (the buffer replaced when it has less, or is the caller's)."""
        if n > len(self._buf) or self._shared:
            grown = np.empty((max(n, 2 * len(self._buf)),) + self._buf.shape[1:], self._buf.dtype)
            grown[:self.n] = self._buf[:self.n]
            self._buf, self._shared = grown, False
            Growing.epoch += 1

    def extend(self, rows: np.ndarray) -> None:
        rows = np.asarray(rows, self._buf.dtype)
        if self.n == 0 and len(rows) and rows.shape[1:] == self._buf.shape[1:] and rows.flags.c_contiguous:
            self._buf, self.n, self._shared = rows, len(rows), True
            Growing.epoch += 1
            return
        need = self.n + len(rows)
        self.reserve(need)
        self._buf[self.n:need] = rows
        self.n = need

    @property
    def a(self) -> np.ndarray:
        return self._buf[:self.n]

    @property
    def buffer(self) -> np.ndarray:
        """The whole buffer (filled up to n; readers that carry their own count take it unsliced)."""
        return self._buf


class KeptBundle:
    """A compiled function called with Growings' buffers (filled row by row together) in one Bundle (loop_args), and
    its CompiledCall: the Bundle of (before, the buffers, after) is kept while none was made or replaced
    (Growing.epoch) and they have room for the rows asked."""

    def __init__(self, compiled):
        self.call = CompiledCall(compiled)
        self._kept = None                   # (Growing.epoch, room, Bundle, its numba type)

    def kept(self, n: int) -> tuple | None:
        """(the kept Bundle, its numba type) while it holds and has room for n rows; None: to be made (bundle)."""
        kept = self._kept
        if kept is not None and kept[0] == Growing.epoch and n <= kept[1]:
            return kept[2], kept[3]
        return None

    def bundle(self, growings: tuple, n: int, before: tuple = (), after: tuple = ()) -> tuple:
        """(the Bundle, its numba type: the call's key), with room for n rows in the growings."""
        kept = self.kept(n)
        if kept is not None:
            return kept
        for g in growings:
            g.reserve(n)
        arrays = bundle((*before, *(g.buffer for g in growings), *after))
        self._kept = kept = (Growing.epoch, min(len(g.buffer) for g in growings), arrays, args_type(arrays))
        return kept[2], kept[3]


@njit(cache=True, internal=True)
def surface_append(t_buf, R_buf, p_buf, v_buf, w_buf, n_buf, n, t, px, py, pz, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz):
    """Row n of a surface history's buffers (SurfaceHistory.append) <- one sample: its rotation from the
    quaternion (normalised), the cumulative sum of the normals (R e3)."""
    t_buf[n] = t
    p_buf[n, 0], p_buf[n, 1], p_buf[n, 2] = px, py, pz
    v_buf[n, 0], v_buf[n, 1], v_buf[n, 2] = vx, vy, vz
    w_buf[n, 0], w_buf[n, 1], w_buf[n, 2] = wx, wy, wz
    quat_rotation_into(qw, qx, qy, qz, R_buf[n])
    for c in range(3):
        n_buf[n, c] = R_buf[n, c, 2] + n_buf[n - 1, c] if n else R_buf[n, c, 2]


@njit(cache=True)
def surface_append_kept(kept, n, t, px, py, pz, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz):
    """surface_append with the six buffers in one Bundle (loop_args; borrowed: the history's Bundle holds them)."""
    a = borrowed_field(kept, "arrays")
    surface_append(a[0], a[1], a[2], a[3], a[4], a[5], n, t, px, py, pz, qw, qx, qy, qz, vx, vy, vz, wx, wy, wz)


class SurfaceHistory:
    """surface.csv samples: pose, origin velocity and angular velocity in the world."""

    def __init__(self, gravity: np.ndarray):
        self.t, self.p, self.v, self.w = Growing(), Growing((3,)), Growing((3,)), Growing((3,))
        self.R, self.n_sum = Growing((3, 3)), Growing((3,))     # rotations, cumulative sums of normals
        g = np.asarray(gravity, float)
        n = float(np.linalg.norm(g))
        # 'up' (against gravity); without gravity (the relative form: relative.py) the surface frame's z axis
        self.up = -g / n if n > 0 else np.array([0.0, 0.0, 1.0])
        self._cache = None
        self._append = KeptBundle(surface_append_kept)
        self.growings = (self.t, self.R, self.p, self.v, self.w, self.n_sum)     # (surface_append's order)

    def append(self, t: float, p, q_wxyz, v, w) -> None:
        """One sample: position, orientation (w, x, y, z; normalised), velocity, angular velocity, world (arrays)."""
        self.append_values(t, (*np.asarray(p, float).tolist(), *np.asarray(q_wxyz, float).tolist(),
                               *np.asarray(v, float).tolist(), *np.asarray(w, float).tolist()))

    def append_values(self, t: float, values) -> None:
        """One sample as 13 floats: p (3), q_wxyz (4), v (3), w (3) (the compiled surface_append)."""
        out = self.growings
        n = out[0].n
        buffers, key = self._append.bundle(out, n + 1)
        self._append.call(key, (buffers, n, float(t), *values))
        g0, g1, g2, g3, g4, g5 = out
        g0.n = g1.n = g2.n = g3.n = g4.n = g5.n = n + 1

    def extend(self, t, p, q_wxyz, v, w) -> None:
        R = quat_wxyz_to_rotation(np.asarray(q_wxyz, float))
        last = self.n_sum.a[-1] if self.n_sum.n else np.zeros(3)
        self.t.extend(t)
        self.p.extend(p)
        self.v.extend(v)
        self.w.extend(w)
        self.R.extend(R)
        self.n_sum.extend(last + np.cumsum(R[:, :, 2], axis=0))

    def __len__(self) -> int:
        return self.t.n

    def at(self, t: float):
        """(R, p, v, w) at t from the latest sample at or before t (the first one before the first)."""
        if self._cache is not None and self._cache[0] == t and self._cache[1] == self.t.n:
            return self._cache[2]
        out = surface_at(self.t.a, self.R.a, self.p.a, self.v.a, self.w.a, self.t.n, t)
        self._cache = (t, self.t.n, out)
        return out

    def normals_at(self, times: np.ndarray) -> np.ndarray:
        """(T, 3) surface normals at times (each from the latest sample at or before it)."""
        return surface_normals_at(self.t.buffer, self.R.buffer, self.p.buffer, self.v.buffer, self.w.buffer, self.t.n,
                                  np.ascontiguousarray(times, dtype=float))

    def smoothed_normal(self, t: float, window_s: float, noise_std_rad: float) -> np.ndarray:
        """The trailing-window mean normal at t (the module function smoothed_normal)."""
        return smoothed_normal(self.t.a, self.n_sum.a, self.t.n, t, window_s, noise_std_rad, self.up)

    def velocity_field(self, t: float, u_belt_surface: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(a, W): the surface's material velocity at world point x is a + W x (W = w_s^, a = v_s - w_s x p_s +
        R_s u_belt), the twist first-order between samples (surface_motion_at, as the filter's v~d: a held twist
        lags by half the stream's period; surface_velocity_field, the loop's own: the smoothers' factors are built
        with it)."""
        aW = surface_velocity_field(self.t.buffer, self.R.buffer, self.p.buffer, self.v.buffer, self.w.buffer,
                                    self.t.n, float(t), np.ascontiguousarray(u_belt_surface, dtype=float), True)
        return aW[:, 0], aW[:, 1:]


class FootVelocityHistory:
    """foot_velocity.csv samples: world velocity of the surface point under each foot."""

    def __init__(self, n_feet: int, max_gap_s: float):
        self.t, self.v = Growing(), Growing((n_feet, 3))
        self.max_gap_s = max_gap_s

    def append(self, t: float, v_world: np.ndarray) -> None:
        self.t.append(t)
        self.v.append(v_world)

    def extend(self, t: np.ndarray, v_world: np.ndarray) -> None:
        self.t.extend(t)
        self.v.extend(v_world)

    def __len__(self) -> int:
        return self.t.n

    def at(self, t: float) -> tuple[np.ndarray | None, bool]:
        """(v (F, 3), valid): the latest sample at or before t, valid while at most max_gap_s old."""
        i, valid = foot_velocity_at(self.t.a, self.t.n, t, self.max_gap_s)
        return (None, False) if i < 0 else (self.v.a[i], bool(valid))

    def _held(self, t0: float, t1: float) -> tuple[range, np.ndarray]:
        """The samples held over [t0, t1] (at or before t1 only) and the edges of the piece each holds."""
        ts = self.t.a
        i0 = max(int(np.searchsorted(ts, t0, side="right")) - 1, 0)
        i1 = int(np.searchsorted(ts, t1, side="right"))
        return range(i0, i1), np.clip(np.concatenate([[t0], ts[i0 + 1:i1], [t1]]), t0, t1)

    def integral(self, t0: float, t1: float, foot: int) -> np.ndarray:
        """Integral of the held samples of one foot over [t0, t1] (samples at or before t1 only)."""
        held, edges = self._held(t0, t1)
        return np.sum(self.v.a[held, foot] * np.diff(edges)[:, None], axis=0) if len(held) else np.zeros(3)

    def carried_integral(self, t0: float, t1: float, foot: int, surface: "SurfaceHistory", x_world: np.ndarray,
                         u_belt_surface: np.ndarray) -> np.ndarray:
        """Integral over [t0, t1] of the held samples of one foot, each carried to its time with the surface's
        motion since the sample (the filter's v~d, vd_model "state"), the surface point under the foot taken at
        x_world (carried_foot_integral)."""
        s = surface
        return carried_foot_integral(self.t.buffer, self.v.buffer, self.t.n, int(foot), float(t0), float(t1),
                                     s.t.buffer, s.R.buffer, s.p.buffer, s.v.buffer, s.w.buffer, s.t.n,
                                     np.ascontiguousarray(x_world, dtype=float), np.ascontiguousarray(u_belt_surface, dtype=float))

    def rate_hz(self, recent: int = 50) -> float | None:
        """1 / the median interval of the latest samples (None before two samples)."""
        rate = median_rate_hz(self.t.a, self.t.n, recent)
        return None if rate == 0.0 else float(rate)


@njit(cache=True, internal=True)
def _surface_point_velocity(surf_t, surf_R, surf_p, surf_v, surf_w, n, t, x_world, u_belt_surface):
    """World velocity a + W x of the surface's material point at x_world at t (surface_velocity_field)."""
    aW = surface_velocity_field(surf_t, surf_R, surf_p, surf_v, surf_w, n, t, u_belt_surface, np.bool_(True))
    out = np.empty(3)
    for i in range(3):
        out[i] = aW[i, 0] + aW[i, 1] * x_world[0] + aW[i, 2] * x_world[1] + aW[i, 3] * x_world[2]
    return out


@njit(cache=True)
def carried_foot_integral(fv_t, fv_v, n_fv, foot, t0, t1, surf_t, surf_R, surf_p, surf_v, surf_w, n_surf, x_world,
                          u_belt_surface):
    """Integral over [t0, t1] of one foot's held foot-velocity samples (the first n_fv; those at or before t1),
    each carried to its time with the surface's motion since the sample: with s(t) the world velocity of the
    surface point at x_world, a piece [a, b] held from sample i adds (v_i - s(t_i)) (b - a) + (s(a) + s(b)) (b - a)
    / 2 (without the carry a held sample lags by half the stream's period: 17 ms at 30 Hz)."""
    ts = fv_t[:n_fv]
    out = np.zeros(3)
    i0 = max(np.searchsorted(ts, t0, side="right") - 1, 0)
    i1 = np.searchsorted(ts, t1, side="right")
    m = i1 - i0                                            # the held samples i0 .. i1 - 1
    if m <= 0:
        return out
    edges = np.empty(m + 1)                                # each piece's [edges[k], edges[k + 1]], within [t0, t1]
    edges[0], edges[m] = t0, t1
    for k in range(1, m):
        edges[k] = ts[i0 + k]
    s_edge = np.empty((m + 1, 3))                          # each edge once (a piece's end is the next's start)
    for k in range(m + 1):
        edges[k] = min(max(edges[k], t0), t1)
        s_edge[k] = _surface_point_velocity(surf_t, surf_R, surf_p, surf_v, surf_w, n_surf, edges[k], x_world,
                                            u_belt_surface)
    for k in range(m):
        a, b = edges[k], edges[k + 1]
        if b > a:
            # a piece after the first starts at its own sample (inside (t0, t1]): s(t_i) is its edge's
            s_i = s_edge[k] if k > 0 else _surface_point_velocity(surf_t, surf_R, surf_p, surf_v, surf_w, n_surf,
                                                                  ts[i0], x_world, u_belt_surface)
            for c in range(3):
                out[c] += (fv_v[i0 + k, foot, c] - s_i[c] + 0.5 * (s_edge[k, c] + s_edge[k + 1, c])) * (b - a)
    return out


class CameraPoseHistory:
    """The camera's base-pose measurements (logs.BasePoseStream), as the loop reads them."""

    def __init__(self):
        self.t, self.R, self.p, self.cov = Growing(), Growing((3, 3)), Growing((3,)), Growing((6, 6))

    def append(self, t: float, R_world_base, p_world_base, cov) -> None:
        self.t.append(t)
        self.R.append(R_world_base)
        self.p.append(p_world_base)
        self.cov.append(cov)

    def extend(self, stream) -> None:
        self.t.extend(stream.t)
        self.R.extend(stream.R_world_base)
        self.p.extend(stream.p_world_base)
        self.cov.extend(stream.cov)

    def __len__(self) -> int:
        return self.t.n
