"""Checks of a walking log's consistency before it is estimated: what would give a silently
wrong answer is refused in one line, what the estimators handle is returned as a note.

- refused: an accelerometer whose mean specific force over the first second is far from |g|
  (swapped gyro/accelerometer columns, or readings in g); a moving surface's stream that cannot
  cover the IMU's span (one row, or more than SPAN_TOLERANCE_S of the IMU's span outside it);
- noted: streams whose time spans differ by more than SPAN_TOLERANCE_S (the estimates cover the
  IMU's span only); contact flags that never change while the legs move.
"""
from __future__ import annotations

import numpy as np

from .errors import LogFormatError
from .logs import WalkingLog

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
    check_specific_force(log)
    if uses_surface:
        check_surface_covers(log)
    notes = []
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
    t = log.imu.t
    if g < 1.0 or len(t) == 0:
        return
    first = t <= t[0] + STANDING_WINDOW_S
    accel = float(np.linalg.norm(log.imu.accel_base[first], axis=1).mean())
    if abs(accel - g) <= SPECIFIC_FORCE_TOLERANCE * g:
        return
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
