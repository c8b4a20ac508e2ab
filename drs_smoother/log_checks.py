"""Checks of a walking log's consistency before it is estimated: what would give a silently
wrong answer is refused in one line, what the estimators handle is returned as a note.

- refused: an accelerometer whose mean specific force over the first second is far from |g|
  (swapped gyro/accelerometer columns, or readings in g); a moving surface's stream that cannot
  cover the IMU's span (one row, or more than SPAN_TOLERANCE_S of the IMU's span outside it);
- refused: streams that contradict each other or the model (check_consistency: gravity that does not
  point down or is not in m/s^2, joint angles outside the URDF's limits, the feet in contact above the IMU
  at rest, the foot flagged in contact above the other in single support, a surface pose that jumps
  against its own twist);
- noted: streams whose time spans differ by more than SPAN_TOLERANCE_S (the estimates cover the
  IMU's span only); contact flags that never change while the legs move.
"""
from __future__ import annotations

import numpy as np

from .errors import LogFormatError
from .streams import WalkingLog

SPAN_TOLERANCE_S = 1.0
STANDING_WINDOW_S = 1.0
SPECIFIC_FORCE_TOLERANCE = 0.3          # relative to |g|
LEGS_MOVING_RAD = 0.2                   # a joint's range over the log
LEGS_MOVING_M = 0.05                    # a foot's range in the base frame


def check_log(log: WalkingLog, uses_surface: bool = True, relative_hint: bool = True) -> list[str]:
    """Raise LogFormatError for a log no estimator can use as it stands; return the notes
    (one short sentence each) on what the estimate will not cover.
    uses_surface: the variant reads surface.csv (all but static-contact); relative_hint: a log without
    surface.csv is pointed at --variant relative (for the commands that have it)."""
    if log.surface is None:
        raise LogFormatError("surface.csv: missing: this estimator needs the surface's motion in the world"
                             + (" (with foot_imu.csv and no surface data: --variant relative)" if relative_hint
                                else ""))
    check_consistency(log)
    if uses_surface:
        check_surface_covers(log)
    notes = [log.contact_trigger.describe()] if log.contact_trigger is not None else []
    if log.joints is not None and log.joints.fixed_at_zero:
        fixed = log.joints.fixed_at_zero
        notes.append(f"joints.csv: {len(fixed)} URDF joints not logged, none between the IMU and a sole, taken as "
                     f"fixed at their URDF zero ({', '.join(fixed[:6])}{', ...' if len(fixed) > 6 else ''})")
    spans = stream_spans_note(log)
    if spans:
        notes.append(spans)
    contacts = frozen_contacts_note(log)
    if contacts:
        notes.append(contacts)
    notes += stream_gap_notes(log)
    return notes


def check_specific_force(log: WalkingLog) -> None:
    """The mean specific force over the first second is |g| within 30 % (the robot is
    upright at the start and does not accelerate on average); else name the columns."""
    g = float(np.linalg.norm(log.metadata.gravity))
    accel = _rest_specific_force(log)
    if g < 1.0 or accel is None or abs(accel - g) <= SPECIFIC_FORCE_TOLERANCE * g:
        return
    t = log.imu.t
    first = t <= t[0] + STANDING_WINDOW_S
    gyro = float(np.linalg.norm(log.imu.gyro_base[first], axis=1).mean())
    if abs(gyro - g) <= SPECIFIC_FORCE_TOLERANCE * g:
        hint = f"the gyro columns gx, gy, gz average {gyro:.2f}: are the two column triples swapped?"
    elif abs(accel - 1.0) <= SPECIFIC_FORCE_TOLERANCE:
        hint = "readings in g rather than m/s^2?"
    else:
        hint = "check the accelerometer's units and columns"
    raise LogFormatError(f"imu.csv: columns ax, ay, az: the specific force averages {accel:.2f} m/s^2 over the "
                         f"first {STANDING_WINDOW_S:g} s, not near |g| = {g:.2f} m/s^2 ({hint})")


def check_surface_covers(log: WalkingLog) -> None:
    """A moving surface's stream covers the IMU's span to within SPAN_TOLERANCE_S (or two of its own
    sample intervals); a stationary one (zero twist at its ends) may be a single row, extrapolated
    exactly."""
    surf, t = log.surface, log.imu.t
    s = surf.t
    if len(t) == 0:
        return
    moving = [bool(np.any(surf.v_world_surface[i] != 0) or np.any(surf.w_world_surface[i] != 0)) for i in (0, -1)]
    if len(s) < 2:
        if moving[0]:
            raise LogFormatError(f"surface.csv: 1 row with a non-zero twist: the surface's motion cannot be "
                                 f"interpolated over the IMU's {_span(t)} (two rows or more covering it are needed)")
        return
    tolerance = max(SPAN_TOLERANCE_S, 2.0 * float(np.median(np.diff(s))))
    before, after = max(s[0] - t[0], 0.0) * moving[0], max(t[-1] - s[-1], 0.0) * moving[1]
    if before + after > tolerance:
        raise LogFormatError(f"surface.csv: covers {_span(s)}, {before + after:.2f} s of the IMU's {_span(t)} "
                             "outside it while the surface moves (its motion would be extrapolated)")


def stream_spans_note(log: WalkingLog) -> str | None:
    """One line on the streams' time spans when their starts or ends differ by more than
    SPAN_TOLERANCE_S, or None."""
    spans = {name: (float(t[0]), float(t[-1])) for name, t in _stream_times(log) if len(t)}
    if len(spans) < 2:
        return None
    starts = [a for a, _ in spans.values()]
    ends = [b for _, b in spans.values()]
    if max(starts) - min(starts) <= SPAN_TOLERANCE_S and max(ends) - min(ends) <= SPAN_TOLERANCE_S:
        return None
    listed = ", ".join(f"{name} {a:.2f}-{b:.2f} s" for name, (a, b) in spans.items())
    return f"the streams cover different spans ({listed}): estimates cover imu.csv's only"


GAP_FACTOR = 20.0                       # an interval this many times a stream's median one ...
GAP_MIN_S = 0.25                        # ... and at least this long is a hole in the stream
IMU_GAP_LIMIT_S = 1.0                   # a hole in imu.csv longer than this is refused: dead reckoning with the
                                        # last sample held cannot bridge it (the estimate after it is not the robot's)


def check_imu_holes(log: WalkingLog) -> None:
    """imu.csv without a sample for more than IMU_GAP_LIMIT_S inside the log: refused, naming the interval."""
    t = log.imu.t
    if len(t) < 2:
        return
    dt = np.diff(t)
    k = int(np.argmax(dt))
    if dt[k] > IMU_GAP_LIMIT_S:
        raise LogFormatError(f"imu.csv: no sample for {dt[k]:.2f} s ({t[k]:.2f}-{t[k + 1]:.2f} s): the filter "
                             f"propagates with the last sample held, which cannot bridge more than "
                             f"{IMU_GAP_LIMIT_S:g} s; split the log at the hole")


def stream_gap_notes(log: WalkingLog) -> list[str]:
    """One line per sampled stream with holes in the middle of the log (intervals over GAP_FACTOR times its
    median and GAP_MIN_S): the estimates across a hole rest on the other streams (the smoothers have no
    keyframe in a hole of joints.csv or feet.csv). contacts.csv's flags hold between rows (a log may write
    its changes only) and aruco.csv has rows only where a marker was seen: neither is checked."""
    notes = []
    for name, t in _stream_times(log):
        if name in ("contacts.csv", "aruco.csv") or len(t) < 3:
            continue
        dt = np.diff(t)
        median = float(np.median(dt))
        holes = np.flatnonzero(dt > max(GAP_FACTOR * median, GAP_MIN_S))
        if not len(holes):
            continue
        k = holes[np.argmax(dt[holes])]
        more = f" (and {len(holes) - 1} more)" if len(holes) > 1 else ""
        notes.append(f"{name}: a hole in the middle of the stream, {dt[k]:.2f} s at {t[k]:.2f}-{t[k + 1]:.2f} s{more} "
                     f"({dt[k] / median:.0f}x its {median:.3g} s interval): the estimates across it rest on the other "
                     "streams")
    return notes


def frozen_contacts_note(log: WalkingLog) -> str | None:
    """One line when some foot is in contact, no contact flag ever changes and the legs move
    (a joint ranges over LEGS_MOVING_RAD, or a foot over LEGS_MOVING_M in the base frame), or None.
    A log with no contact at all is the estimators' to report (a note or an error)."""
    c = log.contacts.in_contact
    if len(c) < 2 or not c.any() or (c != c[0]).any():
        return None
    moving = _legs_moving(log)
    if moving is None:
        return None
    held = ", ".join(f for f, on in zip(log.metadata.foot_names, c[0]) if on)
    return (f"contacts.csv: the contact flags never change ({held} in contact throughout) while {moving}: "
            "a walking log's contacts are probably not recorded (the estimate assumes those feet never slip)")


def _legs_moving(log: WalkingLog) -> str | None:
    if log.joints is not None and len(log.joints.t) > 1:
        rng = np.nanmax(log.joints.q, axis=0) - np.nanmin(log.joints.q, axis=0)
        k = int(np.argmax(rng))
        if rng[k] > LEGS_MOVING_RAD:
            return f"joint {log.joints.names[k]} ranges over {rng[k]:.2f} rad"
    if log.feet is not None and len(log.feet.t) > 1:
        p = log.feet.p_base_sole
        rng = np.linalg.norm(np.nanmax(p, axis=0) - np.nanmin(p, axis=0), axis=-1)
        k = int(np.nanargmax(rng)) if np.isfinite(rng).any() else 0
        if np.isfinite(rng[k]) and rng[k] > LEGS_MOVING_M:
            return f"foot {log.metadata.foot_names[k]} moves {rng[k]:.2f} m in the base frame"
    return None


def _stream_times(log: WalkingLog):
    yield "imu.csv", log.imu.t
    for name, stream in (("joints.csv", log.joints), ("feet.csv", log.feet), ("contacts.csv", log.contacts),
                         ("surface.csv", log.surface), ("foot_velocity.csv", log.foot_velocity),
                         ("aruco.csv", log.aruco), ("foot_imu.csv", log.foot_imu)):
        if stream is not None:
            yield name, stream.t


def _span(t: np.ndarray) -> str:
    return f"{t[0]:.2f}-{t[-1]:.2f} s"


# the streams against each other and the model (docs/formats.md, "Checks before estimating")
GRAVITY_DOWN_COS = 0.5                  # gravity . (-z) / |g| at least this (world z is up)
EARTH_G = 9.81
GRAVITY_TOLERANCE = 0.1                 # |g| within 10 % of EARTH_G when the accelerometer says Earth's
JOINT_LIMIT_MARGIN_RAD = 0.1            # beyond the URDF's limits by more than this ...
JOINT_LIMIT_ROWS = 0.05                 # ... in more than this fraction of the rows: refused
FEET_ABOVE_IMU_M = 0.05                 # the feet in contact at the start above the IMU by more than this
SURFACE_JUMP_M = 0.05                   # a surface.csv step its own velocity does not explain by more than this
SURFACE_JUMP_RAD = 0.1                  # ... or its angular velocity, in rotation
KINEMATICS_OVERLAP = 0.5                # joints.csv / feet.csv over at least this share of imu.csv's span
SWAP_MARGIN_M = 0.01                    # in single support the flagged foot higher than the other by this ...
SWAP_ROWS = 0.2                         # ... in at least this fraction of the rows, and twice as often as lower:
SWAP_MIN_ROWS = 100                     # refused (given this many single-support rows)


def check_consistency(log: WalkingLog) -> None:
    """The streams against each other and the model; refuse in one line naming the file and what disagrees."""
    check_gravity(log)
    check_specific_force(log)
    check_imu_holes(log)
    check_clocks(log)
    check_joint_limits(log)
    check_feet_below_imu(log)
    check_contact_feet(log)
    check_surface_motion(log)


def check_gravity(log: WalkingLog) -> None:
    """metadata.json's gravity points down the world's z axis (z is up) and, when the accelerometer at rest
    reads Earth's gravity, has its size."""
    problem = gravity_problem(log.metadata.gravity, _rest_specific_force(log))
    if problem:
        raise LogFormatError(f"metadata.json: {problem}")


def gravity_problem(gravity, rest_specific_force: float | None, imu: str = "imu.csv") -> str | None:
    """What is wrong with gravity (world, m/s^2) against the mean |specific force| over the first
    STANDING_WINDOW_S (None: unknown), or None."""
    g = np.asarray(gravity, float)
    n = float(np.linalg.norm(g))
    if n == 0.0:
        return None
    if -g[2] / n < GRAVITY_DOWN_COS:
        return f"gravity {_vec(g)} does not point down: the world's z axis is up, so gravity is about [0, 0, -{EARTH_G}]"
    accel = rest_specific_force
    if accel is not None and abs(accel - EARTH_G) <= SPECIFIC_FORCE_TOLERANCE * EARTH_G \
            and abs(n - EARTH_G) > GRAVITY_TOLERANCE * EARTH_G:
        return (f"gravity {_vec(g)}: |g| = {n:.2f} m/s^2 while {imu}'s specific force averages {accel:.2f} m/s^2 "
                f"over the first {STANDING_WINDOW_S:g} s: gravity is in m/s^2 ([0, 0, -{EARTH_G}])")
    return None


def check_clocks(log: WalkingLog) -> None:
    """The kinematics (joints.csv or feet.csv) cover KINEMATICS_OVERLAP of imu.csv's span and contacts.csv
    starts before it ends: streams on different clocks (an offset) ran with the legs never measured."""
    t = log.imu.t
    if len(t) < 2:
        return
    span = float(t[-1] - t[0])
    for name, stream in (("joints.csv", log.joints), ("feet.csv", log.feet)):
        if stream is None or len(stream.t) == 0:
            continue
        overlap = max(0.0, min(float(stream.t[-1]), float(t[-1])) - max(float(stream.t[0]), float(t[0])))
        if span > 0 and overlap < KINEMATICS_OVERLAP * span:
            raise LogFormatError(f"{name} covers {_span(stream.t)} and imu.csv {_span(t)}: they overlap "
                                 f"{100 * overlap / span:.0f} % of the IMU's span (under {100 * KINEMATICS_OVERLAP:.0f} "
                                 f"%; an offset of {float(stream.t[0] - t[0]):+.2f} s between their clocks? every "
                                 "stream's t must be on one clock)")
    c = log.contacts
    if len(c.t) and c.t[0] > t[-1]:
        raise LogFormatError(f"contacts.csv starts at {c.t[0]:.2f} s, after imu.csv ends ({_span(t)}): an offset "
                             "between their clocks? every stream's t must be on one clock")


def check_joint_limits(log: WalkingLog) -> None:
    """joints.csv's angles inside the URDF's limits (by JOINT_LIMIT_MARGIN_RAD, in all but
    JOINT_LIMIT_ROWS of the rows): angles in degrees, or columns that are not those joints, are refused."""
    if log.joints is None or len(log.joints.t) == 0:
        return
    model = log.robot_model().model
    lo, hi = np.asarray(model.lowerPositionLimit, float), np.asarray(model.upperPositionLimit, float)
    q = log.joints.q
    for j, name in enumerate(log.joints.names):
        if j >= len(lo) or name in log.joints.fixed_at_zero or not (0.0 < hi[j] - lo[j] < 4 * np.pi):
            continue
        outside = (q[:, j] < lo[j] - JOINT_LIMIT_MARGIN_RAD) | (q[:, j] > hi[j] + JOINT_LIMIT_MARGIN_RAD)
        if outside.mean() > JOINT_LIMIT_ROWS:
            r = int(np.flatnonzero(outside)[0])
            raise LogFormatError(f"joints.csv: column {name}: {outside.mean():.0%} of the rows outside the URDF's limits "
                                 f"[{lo[j]:.2f}, {hi[j]:.2f}] rad (row {r + 1}: {q[r, j]:.2f}): angles in radians "
                                 "expected (degrees?)")


def check_feet_below_imu(log: WalkingLog) -> None:
    """At the start (STANDING_WINDOW_S) the feet in contact are below the IMU along the specific force at rest
    (it points up): feet above it mean an IMU mounted otherwise than imu_frame says (upside down), or sign-flipped
    accelerometer axes."""
    t = log.imu.t
    if len(t) == 0 or len(log.contacts.t) == 0:
        return
    first = t <= t[0] + STANDING_WINDOW_S
    a = log.imu.accel_base[first].mean(axis=0)
    _, p, flags = _soles_and_flags(log, lambda kt: np.flatnonzero(kt <= t[0] + STANDING_WINDOW_S)[:50])
    if p is None:
        return
    problem = feet_above_imu_problem(a, p, flags)
    if problem:
        raise LogFormatError(f"imu.csv against the leg kinematics: {problem}")


def feet_above_imu_problem(mean_specific_force, p_imu_sole, in_contact) -> str | None:
    """The feet in contact (in_contact (J, F)) over the first STANDING_WINDOW_S, their sole positions in the
    IMU frame p_imu_sole (J, F, 3), more than FEET_ABOVE_IMU_M above the IMU along the mean specific force
    (which points up at rest): what that says, or None."""
    a = np.asarray(mean_specific_force, float)
    if np.linalg.norm(a) < 1.0:
        return None
    up = a / np.linalg.norm(a)
    down = np.asarray(in_contact, bool) & np.isfinite(p_imu_sole).all(axis=-1)
    if not down.any():
        return None
    height = float((p_imu_sole[down] @ up).mean())
    if height <= FEET_ABOVE_IMU_M:
        return None
    return (f"the feet in contact over the first {STANDING_WINDOW_S:g} s are {height:.2f} m above the IMU along its "
            "specific force at rest (which points up): is the IMU mounted otherwise than imu_frame says (upside "
            "down?), or are accelerometer axes negated?")


def check_contact_feet(log: WalkingLog) -> None:
    """With two feet, in single support (one flag up) the foot flagged in contact is the lower one along
    the up direction (the specific force averaged over 1 s): flagged feet above the other foot by
    SWAP_MARGIN_M in SWAP_ROWS of the rows, and twice as often as below, mean feet swapped between
    metadata.json's feet and the URDF's soles or contacts.csv's columns. Measured (rows higher / lower by
    1 cm): a simulated walk 0.02 / 0.76, the real iCub walk 0.07 / 0.30; with their flags swapped the
    reverse."""
    c = log.contacts
    if len(log.foot_names) != 2 or len(c.t) == 0 or len(log.imu.t) == 0:
        return
    kin_t, p, flags = _soles_and_flags(log, lambda kt: np.unique(np.linspace(0, len(kt) - 1, min(2000, len(kt)))
                                                                  .astype(int)))
    if kin_t is None:
        return
    t, a = log.imu.t, log.imu.accel_base
    sums = np.vstack([np.zeros(3), np.cumsum(a, axis=0)])
    lo = np.minimum(np.searchsorted(t, kin_t - 0.5), len(t) - 1)
    hi = np.clip(np.searchsorted(t, kin_t + 0.5), lo + 1, len(t))
    up = (sums[hi] - sums[lo]) / (hi - lo)[:, None]
    up /= np.maximum(np.linalg.norm(up, axis=1, keepdims=True), 1e-9)
    height = np.einsum("nfk,nk->nf", p, up)
    single = (flags.sum(axis=1) == 1) & np.isfinite(height).all(axis=1)
    if single.sum() < SWAP_MIN_ROWS:
        return
    foot = np.argmax(flags[single], axis=1)
    h = height[single]
    rows = np.arange(len(foot))
    above = h[rows, foot] - h[rows, 1 - foot]
    higher, lower = float((above > SWAP_MARGIN_M).mean()), float((above < -SWAP_MARGIN_M).mean())
    if higher >= SWAP_ROWS and higher > 2.0 * lower:
        names = " and ".join(log.foot_names)
        raise LogFormatError(f"contacts.csv against the leg kinematics: in {100 * higher:.0f} % of the single-support "
                             f"rows the foot flagged in contact is more than {100 * SWAP_MARGIN_M:g} cm above the other "
                             f"one (below it in {100 * lower:.0f} %): are the feet {names} swapped (metadata.json's "
                             "feet against the URDF's soles, or contacts.csv's columns), or are contacts.csv and the "
                             "kinematics on clocks offset by a step?")


def _soles_and_flags(log: WalkingLog, pick):
    """(times, sole positions in the IMU frame (J, F, 3), contacts.csv's flags then (J, F)) at the kinematics
    rows pick(times) chooses (joints.csv through the URDF, else feet.csv); (None, None, None) without any."""
    stream = log.joints if log.joints is not None else log.feet
    if stream is None or len(log.contacts.t) == 0:
        return None, None, None
    rows = pick(stream.t)
    if len(rows) == 0:
        return None, None, None
    p = log.robot_model().sole_poses_batch(stream.q[rows])[0] if stream is log.joints else stream.p_base_sole[rows]
    c = log.contacts
    flags = c.in_contact[np.clip(np.searchsorted(c.t, stream.t[rows], side="right") - 1, 0, len(c.t) - 1)]
    return stream.t[rows], p, flags


def check_surface_motion(log: WalkingLog) -> None:
    """Each step of surface.csv's pose is what its own twist predicts (trapezoid) to SURFACE_JUMP_M and
    SURFACE_JUMP_RAD: a jump in the pose is refused, naming the rows."""
    from .lie import quat_wxyz_to_rotation, so3_log
    s = log.surface
    if s is None or len(s.t) < 2:
        return
    dt = np.diff(s.t)[:, None]
    moved = np.diff(s.p_world_surface, axis=0) - 0.5 * (s.v_world_surface[:-1] + s.v_world_surface[1:]) * dt
    off_m = np.linalg.norm(moved, axis=1)
    R = quat_wxyz_to_rotation(s.quat_world_surface_wxyz)
    turned = so3_log(R[1:] @ np.swapaxes(R[:-1], -1, -2)) - 0.5 * (s.w_world_surface[:-1] + s.w_world_surface[1:]) * dt
    off_rad = np.linalg.norm(turned, axis=1)
    bad = np.flatnonzero((off_m > SURFACE_JUMP_M) | (off_rad > SURFACE_JUMP_RAD))
    if len(bad):
        i = int(bad[0])
        raise LogFormatError(f"surface.csv: rows {i + 1}-{i + 2} (t = {s.t[i]:.3f}-{s.t[i + 1]:.3f} s): the pose "
                             f"moves {off_m[i]:.3f} m and turns {off_rad[i]:.3f} rad more than its own velocities say "
                             f"({len(bad)} such steps; over {SURFACE_JUMP_M:g} m or {SURFACE_JUMP_RAD:g} rad): a jump "
                             "in the stream")


def _rest_specific_force(log: WalkingLog) -> float | None:
    t = log.imu.t
    if len(t) == 0:
        return None
    first = t <= t[0] + STANDING_WINDOW_S
    return float(np.linalg.norm(log.imu.accel_base[first], axis=1).mean())


def _vec(x) -> str:
    return "[" + ", ".join(f"{float(c):g}" for c in x) + "]"
