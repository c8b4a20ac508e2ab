"""The compiled event loop of the InEKF (numba): measurements applied in time order, in one call.

`apply_events` runs the filter over a sequence of already ordered events (events.py). Each event
goes to its measurement kind's compiled `apply` (kinds/: one module per kind, the registry's order
is the kinds' codes; the generic loop calls them through the registry's tuple, the package's own
kinds are also called by name in a loop that inlines them, `_apply_events_builtin`); for a kind that is a measurement of the state (`PROPAGATES`), the state is
first propagated from the previous event to the event's stamp with the held IMU sample, v~d and
the surface as known then (the process model, `_propagate`), and an event before the first IMU
sample goes to the kind's `skip`. Both the log runner (every event of a log in one call) and the
streaming filter (the events it releases, usually one) use it, so there is one implementation.

Its state lives in arrays owned by the caller: the filter state (R, v, p, d, bias, P) and the
registers (registers.py). The contact columns change the sizes of d and P: every apply returns both.
"""
from __future__ import annotations

import hashlib
import inspect
import warnings

import numpy as np
from numba import literal_unroll

from . import kernel
from .borrowed import borrowed_field
from ..numba_cache import njit, renamed
from .config import density_of
from .histories import foot_velocity_at, median_rate_hz, surface_motion_at, surface_values
from .kinds import REGISTRY, camera_pose, contacts, foot_force, foot_velocity, imu, kinematics, surface
from .registers import named_outputs, named_registers, named_state
from .registers import (C_ACCEL, C_ACCEL_BIAS, C_FV_GAP, C_FV_NOISE, C_GYRO, C_GYRO_BIAS, C_LIN_MEASURED, C_MULTI,
                        C_USE_VD, C_VD_FLOOR, C_VD_STATE, C_FOOT_TURN,
                        F_DENSITY, F_T_CUR, F_T_IMU0, I_DENSITY_N, I_FALLBACK,
                        I_HAS_SUPPORT, I_HELD, I_HELD_ROW, I_N_FV, I_N_SURF, I_SUP_CUR)

# the registry's kinds are called through a tuple of compiled functions (numba's first-class functions;
# unrolled, each call is resolved at compile time)
warnings.filterwarnings("ignore", message=".*First-class function type feature is experimental")


@njit(cache=True, internal=True)
def _density(reg, fv_t):
    """Process-noise density of a contact point (config.contact_velocity_density), recomputed when the
    number of applied v~d samples changes: the rate is 1 / the median of the latest 50 intervals."""
    si, sf, cfg = reg.si, reg.sf, reg.cfg
    n = si[I_N_FV]
    if si[I_DENSITY_N] != n:
        sf[F_DENSITY] = density_of(cfg[C_VD_FLOOR], cfg[C_FV_NOISE], median_rate_hz(fv_t, n, np.int64(50)), cfg[C_USE_VD] == 0.0)
        si[I_DENSITY_N] = n
    return sf[F_DENSITY]


@njit(cache=True, internal=True)
def _dot3(row, x):
    """row (3-tuple) . x (3,), summed from 0.0 in order (kernel.small_matvec's)."""
    acc = 0.0
    for k in range(3):
        acc += row[k] * x[k]
    return acc


@njit(cache=True, internal=True)
def _point_velocities(surf, n, t, d, u_belt, out, first_order):
    """out (M, K, 3) <- the world velocity v_s + w_s x (d - p_s) + R_s u_belt of the surface's material
    points at the contact point estimates d at t (histories.surface_values: with first_order its velocities
    first-order, else the twist held); returns w_s (a 3-tuple). surf: the surface kind's arrays."""
    R_s, p_s, v_s, w_s = surface_values(surf[0], surf[1], surf[2], surf[3], surf[4], n, t, first_order)
    belt = (_dot3(R_s[0], u_belt), _dot3(R_s[1], u_belt), _dot3(R_s[2], u_belt))     # R_s u_belt
    for m in range(d.shape[0]):
        for k in range(d.shape[1]):
            r0, r1, r2 = d[m, k, 0] - p_s[0], d[m, k, 1] - p_s[1], d[m, k, 2] - p_s[2]
            out[m, k, 0] = v_s[0] + w_s[1] * r2 - w_s[2] * r1 + belt[0]
            out[m, k, 1] = v_s[1] + w_s[2] * r0 - w_s[0] * r2 + belt[1]
            out[m, k, 2] = v_s[2] + w_s[0] * r1 - w_s[1] * r0 + belt[2]
    return w_s


@njit(cache=True, internal=True)
def _propagate(d, P, x, reg, surf, fv_t, fv_v, gyro, accel, dt, count):
    """One step of dt from t_cur with the IMU sample (gyro, accel), v~d (fv_t, fv_v: the foot velocity's
    arrays) and the surface (surf: its arrays) known at t_cur."""
    R, v, p, bias = x.R, x.v, x.p, x.bias
    si, sf, cfg, u_belt = reg.si, reg.sf, reg.cfg, reg.u_belt
    M, K = R.shape[0], d.shape[1]
    # each column's foot: views, no array made (this runs before every IMU and kinematics sample)
    if cfg[C_MULTI] != 0.0:
        feet = reg.columns[:K]
    elif si[I_HAS_SUPPORT] and si[I_SUP_CUR] >= 0:
        feet = si[I_SUP_CUR:I_SUP_CUR + 1]              # the support foot
    else:
        feet = si[:0]
    work = np.zeros((4, M, K, 3))   # (one allocation: this runs before every IMU and kinematics sample)
    vd, vl = work[0], work[1]
    wl = work[2]                    # where v~d is the surface twist at the estimate: its angular velocity
    t_cur = sf[F_T_CUR]
    state = cfg[C_VD_STATE] != 0.0
    if cfg[C_USE_VD] and len(feet) > 0 and si[I_N_SURF] > 0:
        # the surface twist at each contact point estimate, at the step's midpoint (Gao & Gu's: its start)
        w_s = _point_velocities(surf, si[I_N_SURF], t_cur + 0.5 * dt if state else t_cur, d, u_belt, vl, state)
        vd[:] = vl
        i, valid = foot_velocity_at(fv_t, si[I_N_FV], t_cur, cfg[C_FV_GAP])
        if valid and state:
            # the measured v~d, carried to the step's time with the surface's motion since its sample
            held = work[3]
            w_i = _point_velocities(surf, si[I_N_SURF], fv_t[i], d, u_belt, held, state)     # (state: True)
        for k in range(len(feet)):
            if valid:
                for m in range(M):
                    for c in range(3):
                        if state:
                            vd[m, k, c] = fv_v[i, feet[k], c] + vl[m, k, c] - held[m, k, c]
                            wl[m, k, c] = w_s[c] - w_i[c]
                        else:
                            vd[m, k, c] = fv_v[i, feet[k], c]
            else:
                if state:
                    for m in range(M):
                        for c in range(3):
                            wl[m, k, c] = w_s[c]
                if count:
                    si[I_FALLBACK] += 1
        if cfg[C_LIN_MEASURED]:
            vl[:] = vd
    density = _density(reg, fv_t)
    if x.Rf.shape[1] > 0:
        _flat_foot_step(P, x.Rf, reg, surf, t_cur + 0.5 * dt if state else t_cur, dt, density, vd, vl, wl)
    if bias.shape[1] == 6:
        kernel.propagate_biased(R, v, p, d, bias, P, gyro, accel, vd, vl, wl, dt, reg.g, cfg[C_GYRO], cfg[C_ACCEL],
                                density, cfg[C_GYRO_BIAS], cfg[C_ACCEL_BIAS])
    else:
        kernel.propagate_isotropic(R, v, p, d, P, gyro, accel, vd, vl, wl, dt, reg.g, cfg[C_GYRO], cfg[C_ACCEL],
                                   density)


@njit(cache=True, internal=True)
def _flat_foot_step(P, Rf, reg, surf, t, dt, density, vd, vl, wl):
    """The flat foot's column (the last) in the propagation's inputs: it stays at the origin (vd = vl = 0) and its
    error turns with the surface (wl = w_s at t: the surface's first-order motion, zero without surface samples or
    in the static-contact variant); its process noise the foot's turning density instead of the contact points'
    (added before the kernel adds density^2 dt to every column); the mean Rf <- Exp(w_s dt) Rf (the kernels do not
    read Rf)."""
    si, cfg = reg.si, reg.cfg
    k = vd.shape[1] - 1
    w_s = np.zeros(3)
    if cfg[C_USE_VD] != 0.0 and si[I_N_SURF] > 0:
        w_s = surface_motion_at(surf[0], surf[1], surf[2], surf[3], surf[4], si[I_N_SURF], t)[3]
    o = 9 + 3 * k
    q = (cfg[C_FOOT_TURN] ** 2 - density * density) * dt
    for m in range(P.shape[0]):
        for c in range(3):
            vd[m, k, c], vl[m, k, c], wl[m, k, c] = 0.0, 0.0, w_s[c]
            P[m, o + c, o + c] += q
    E = kernel.so3_exp(w_s * dt)
    for m in range(Rf.shape[0]):
        Rf[m, 0] = kernel.small_matmul(E, Rf[m, 0])


@njit(cache=True)
def predict(d, P, state, registers, streams, gyro, accel, dt):
    """The state predicted by dt with the IMU sample (gyro, accel) and no measurement, in place (counts nothing).
    state, registers: the fields of LoopState and LoopRegisters."""
    fv = streams[foot_velocity.CODE]
    _propagate(d, P, named_state(state), named_registers(registers), streams[surface.CODE], fv[0], fv[1], gyro, accel,
               dt, False)


def _apply_events(n_events, times, kinds, rows, args):
    """Apply the first n_events events (times, kinds: the registry's codes, rows into each kind's arrays)
    in order; stores d and P, whose sizes change with the contact columns, in args and returns whether they are other
    arrays than args' at the start (the caller then reads them: LoopArgs.d_and_P; boxing them at every call costs
    0.5 us). args: a
    loop_args.LoopArgs (d, P, and the fields of LoopState, LoopRegisters, the streams and LoopOutputs). What each
    kind writes to the outputs: its module."""
    d, P = d0, P0 = args.d, args.P
    x, reg = named_state(borrowed_field(args, "state")), named_registers(borrowed_field(args, "registers"))
    out, streams = named_outputs(borrowed_field(args, "outputs")), borrowed_field(args, "streams")
    si, sf = reg.si, reg.sf
    imu_arrays, surf, fv = streams[imu.CODE], streams[surface.CODE], streams[foot_velocity.CODE]
    for e in range(n_events):
        t, kind, r = times[e], kinds[e], rows[e]
        for entry in literal_unroll(DISPATCH):          # the kind's entry: a direct call of its functions
            if entry[0] == kind:
                if entry[1] and t < sf[F_T_IMU0]:
                    entry[3](t, r, reg, streams, out)
                else:
                    if entry[1]:
                        if t > sf[F_T_CUR] and si[I_HELD]:
                            h = si[I_HELD_ROW]
                            _propagate(d, P, x, reg, surf, fv[0], fv[1], imu_arrays[0][h], imu_arrays[1][h],
                                       t - sf[F_T_CUR], True)
                        sf[F_T_CUR] = max(sf[F_T_CUR], t)
                    d, P = entry[2](t, r, d, P, x, reg, streams, out)
        if x.Rf.shape[1] > 0 and _off_origin(d):
            raise ValueError("a measurement kind's update moved the flat foot's column off the origin (its "
                             "update_rows call must pass the state's x.Rf)")
    args.d, args.P = d, P
    return _replaced(d, d0) or _replaced(P, P0)


@njit(cache=True, internal=True, inline="always")
def _replaced(a, a0):
    """Whether a is another array than a0 (a0 kept alive by the caller: its buffer is not reused meanwhile)."""
    return a.ctypes.data != a0.ctypes.data or a.shape != a0.shape


@njit(cache=True, internal=True)
def _off_origin(d):
    """Whether the flat foot's column (the last) left the origin in any trial."""
    for m in range(d.shape[0]):
        for c in range(3):
            if d[m, -1, c] != 0.0:
                return True
    return False


def _apply_events_builtin(n_events, times, kinds, rows, args):
    """_apply_events for the package's own kinds (BUILTIN), each called by name: their code is inlined into
    the loop, which compiles in two thirds of the time and runs 3 % faster than the generic loop."""
    d, P = d0, P0 = args.d, args.P
    x, reg = named_state(borrowed_field(args, "state")), named_registers(borrowed_field(args, "registers"))
    out, streams = named_outputs(borrowed_field(args, "outputs")), borrowed_field(args, "streams")
    si, sf = reg.si, reg.sf
    imu_arrays, surf, fv = streams[imu.CODE], streams[surface.CODE], streams[foot_velocity.CODE]
    for e in range(n_events):
        t, kind, r = times[e], kinds[e], rows[e]
        if kind == contacts.CODE:
            d, P = contacts.apply(t, r, d, P, x, reg, streams, out)
        elif kind == surface.CODE:
            d, P = surface.apply(t, r, d, P, x, reg, streams, out)
        elif kind == foot_velocity.CODE:
            d, P = foot_velocity.apply(t, r, d, P, x, reg, streams, out)
        elif kind == foot_force.CODE:
            d, P = foot_force.apply(t, r, d, P, x, reg, streams, out)
        else:
            if t < sf[F_T_IMU0]:
                if kind == kinematics.CODE:
                    kinematics.skip(t, r, reg, streams, out)
                elif kind == camera_pose.CODE:
                    camera_pose.skip(t, r, reg, streams, out)
                continue
            if t > sf[F_T_CUR] and si[I_HELD]:
                h = si[I_HELD_ROW]
                _propagate(d, P, x, reg, surf, fv[0], fv[1], imu_arrays[0][h], imu_arrays[1][h], t - sf[F_T_CUR], True)
            sf[F_T_CUR] = max(sf[F_T_CUR], t)
            if kind == imu.CODE:
                d, P = imu.apply(t, r, d, P, x, reg, streams, out)
            elif kind == kinematics.CODE:
                d, P = kinematics.apply(t, r, d, P, x, reg, streams, out)
            else:
                d, P = camera_pose.apply(t, r, d, P, x, reg, streams, out)
    args.d, args.P = d, P
    return _replaced(d, d0) or _replaced(P, P0)


def dispatch_table(registry) -> tuple:
    """The loop's entry per kind, in code order: (code, propagated to first, apply, skip)."""
    return tuple((m.CODE, m.PROPAGATES, m.apply, m.skip) for m in registry.modules)


# the kinds _apply_events_builtin calls by name; a registry of other kinds gets the generic loop
BUILTIN = (contacts, surface, foot_velocity, imu, kinematics, camera_pose, foot_force)
DISPATCH = dispatch_table(REGISTRY)
apply_events = njit(cache=True)(_apply_events_builtin if REGISTRY.modules == BUILTIN else _apply_events)


def loop_for(registry):
    """The compiled loop of a registry of kinds: the package's own, or for another registry (a kind added at
    run time: kinds.MeasurementKinds.extended) the generic loop, named after the kinds' labels and sources so
    that numba's cache keeps it apart (and a kind's edited source gets a new one). All are cached on disk."""
    if registry is REGISTRY:
        return apply_events
    key = registry.labels
    if key not in _LOOPS:
        h = hashlib.sha1("\0".join(registry.labels).encode())
        for m in registry.modules:
            h.update(inspect.getsource(m).encode())
        name = f"apply_events_{h.hexdigest()[:12]}"
        fn = renamed(_apply_events, name, name, {**_apply_events.__globals__, "DISPATCH": dispatch_table(registry)})
        _LOOPS[key] = njit(cache=True)(fn)
    return _LOOPS[key]


_LOOPS: dict = {}


def compile_notice() -> str | None:
    """A line for the user when the compiled loop is not in numba's cache yet (a fresh install, or its sources
    changed): the first call then compiles it, for a minute or two; None when it is cached (or numba's cache
    cannot be asked)."""
    from ..numba_cache import interpreted
    if interpreted():
        from ..warmup import STARTED
        return ("the filter core is not compiled yet: this run interprets it (a short log: seconds)" +
                (f", while a background process (pid {STARTED[0]}) compiles it into numba's cache, once (about 2 "
                 "minutes)" if STARTED else ""))
    try:
        cached = bool(apply_events._cache._cache_file._load_index())     # numba's index of cached signatures
    except Exception:           # noqa: BLE001 (a numba without this layout: say nothing)
        return None
    return None if cached else ("compiling the filter core, once (numba; about 1-2 minutes on 2 cores, then "
                                "loaded from its cache in about a second)")
