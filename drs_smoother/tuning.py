"""`drs-smoother tune`: the noise values of a log, for its metadata.json.

Two sources, each used where it can tell:
- the sensors' white noise from each stream's noise floor: the third difference of a smooth
  signal sampled fast is its noise (variance 20 sigma^2 per sample; the motion's share, h^3
  times the third derivative, is orders smaller), taken robustly (1.4826 MAD: impacts and
  contact switches do not move it): gyro and accel densities (imu.csv), encoder (joints.csv,
  the chain joints) or foot_position (feet.csv), foot_velocity (foot_velocity.csv),
  surface_orientation (surface.csv's rotation increments);
- the filter's slip density `contact` (no stream shows it) by maximising the filter's innovation
  log-likelihood over the log, the sensors at their floors.

The innovation likelihood also checks each sensor value: its change when the value is scaled by
0.8 and 1.25. On simulated logs it confirms the encoder and accelerometer floors; it is flat in
surface_orientation (the sole tilt and the encoder noise dominate the orientation rows) and it
prefers a larger gyro density than the IMU's (the filter's discretisation and model terms), which
is why the floors, not the likelihood, give the sensors' values.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import DrsError
from .inekf.config import DEFAULT_NOISE
from .streams import WalkingLog

MAD_TO_STD = 1.4826
THIRD_DIFFERENCE_GAIN = math.sqrt(20.0)      # std of the third difference of white noise / its std
CONTACT_BOUNDS = (1e-4, 0.05)                # m/s/sqrt(Hz), the slip density's search interval
CHECK_FACTORS = (0.8, 1.25)
MIN_SAMPLES = 200                            # a stream's samples below which its noise floor is not told
FEET_POSITION_STD_M = 0.005                  # kinematics_from_log's default for feet.csv
# the smallest value tune proposes per key: below it a noise floor says more about the stream (filtered,
# quantised, made noise-free by a simulator) than about the sensor. gyro 5e-5 rad/s/sqrt(Hz) (0.17 deg/sqrt(h),
# the best MEMS gyroscopes), accel 2e-4 m/s^2/sqrt(Hz) (20 ug/sqrt(Hz)), a motion reference unit's 1e-4 rad,
# 1 mm/s of foot velocity, 0.1 mm of sole position; encoder: its resolution's quantisation std, at least 1e-5 rad
PHYSICAL_FLOORS = {"gyro": 5e-5, "accel": 2e-4, "surface_orientation": 1e-4, "foot_velocity": 1e-3,
                   "foot_position": 1e-4, "encoder": 1e-5}
MOVE_TOLERANCE = math.log(20.0)              # a check change above this: the likelihood would move the value


@dataclass
class TuneResult:
    """Noise values before (the log's metadata, else the defaults) and after, with the evidence."""

    own: dict                                     # the log's metadata.json noise entries
    before: dict                                  # the values the filter used (own, else the defaults)
    tuned: dict                                   # every key the log can tell
    how: dict                                     # key -> how it was found
    nis_before: dict                              # measurement kind -> NIS per innovation row
    nis_after: dict
    loglik_before: float
    loglik_after: float
    checks: dict = field(default_factory=dict)    # key -> (log-likelihood change at x0.8, at x1.25)
    evaluations: int = 0
    contact_likelihood: float = float("nan")      # the slip density where the likelihood peaked
    kept: dict = field(default_factory=dict)      # key -> why its stream's value is not in the block

    def noise_block(self) -> dict:
        """metadata.json's 'noise': the log's own entries with the tuned values over them (4 digits)."""
        return {**self.own, **{k: float(f"{v:.4g}") for k, v in self.tuned.items()}}


def noise_floor(x: np.ndarray, axis: int = 0) -> float:
    """The white noise std per sample of smooth signals x (samples along axis; every other axis pooled)."""
    d3 = np.diff(np.asarray(x, float), n=3, axis=axis)
    d3 = d3[np.isfinite(d3)]
    if d3.size < 20:
        return float("nan")
    return float(MAD_TO_STD * np.median(np.abs(d3 - np.median(d3))) / THIRD_DIFFERENCE_GAIN)


def rate_hz(t: np.ndarray) -> float:
    return 1.0 / float(np.median(np.diff(t)))


def stream_floors(log: WalkingLog) -> tuple[dict, dict]:
    """(key -> value, key -> how) for every sensor noise the log's streams show; a stream with too few
    samples is named in `how` (kept) and has no value."""
    from .lie import quat_wxyz_to_rotation, so3_log
    if len(log.imu.t) < MIN_SAMPLES:
        raise DrsError(f"imu.csv has {len(log.imu.t)} samples, too few to tell its noise (at least {MIN_SAMPLES})")
    values, how = {}, {}
    r = rate_hz(log.imu.t)
    values["gyro"] = noise_floor(log.imu.gyro_base) / math.sqrt(r)
    values["accel"] = noise_floor(log.imu.accel_base) / math.sqrt(r)
    how["gyro"] = how["accel"] = f"imu.csv noise floor ({len(log.imu.t)} samples at {r:.0f} Hz)"
    if log.joints is not None:
        chain = [k for k, name in enumerate(log.joints.names) if name not in log.joints.fixed_at_zero]
        values["encoder"] = noise_floor(log.joints.q[:, chain])
        how["encoder"] = f"joints.csv noise floor ({len(chain)} joints)"
    elif log.feet is not None:
        values["foot_position"] = noise_floor(log.feet.p_base_sole)
        how["foot_position"] = "feet.csv noise floor (sole positions)"
    if log.foot_velocity is not None:
        values["foot_velocity"] = noise_floor(log.foot_velocity.v_world)
        how["foot_velocity"] = f"foot_velocity.csv noise floor ({len(log.foot_velocity.t)} samples)"
    if log.surface is not None and len(log.surface.t) > 30:
        R = quat_wxyz_to_rotation(log.surface.quat_world_surface_wxyz)
        steps = so3_log(np.swapaxes(R[:-1], -1, -2) @ R[1:])       # the rotation increments (surface frame)
        # a world-frame orientation noise n_k shows in the increments as n_k - n_{k-1}: its second difference
        # is the third difference of n
        values["surface_orientation"] = noise_floor(np.cumsum(steps, axis=0))
        how["surface_orientation"] = "surface.csv noise floor (rotation increments)"
    counts = {"encoder": None if log.joints is None else len(log.joints.t),
              "foot_position": None if log.feet is None else len(log.feet.t),
              "foot_velocity": None if log.foot_velocity is None else len(log.foot_velocity.t),
              "surface_orientation": None if log.surface is None else len(log.surface.t)}
    for k, n in counts.items():
        if n is not None and n < MIN_SAMPLES:
            values.pop(k, None)
            how[k] = f"{n} samples, too few to tell its noise (at least {MIN_SAMPLES}): kept"
    for k in [k for k, v in values.items() if not np.isfinite(v)]:
        del values[k]
        how[k] = "no noise floor (the stream's samples are not finite where it would be read): kept"
    floors = dict(PHYSICAL_FLOORS)
    if log.joints is not None:
        floors["encoder"] = max(floors["encoder"], encoder_resolution(log.joints.q[:, chain]) / math.sqrt(12.0))
    for k in list(values):
        if values[k] < floors[k]:
            how[k] += f", {values[k]:.2g} raised to its floor {floors[k]:.2g}" + (
                " (the encoders' resolution / sqrt(12))" if k == "encoder" and floors[k] > PHYSICAL_FLOORS[k] else "")
            values[k] = floors[k]
    return values, how


def encoder_resolution(q: np.ndarray) -> float:
    """The encoders' resolution (rad): the median over joints of each joint's smallest nonzero step."""
    steps = np.abs(np.diff(q, axis=0))
    smallest = [float(np.min(c[c > 1e-12])) for c in steps.T if np.any(c > 1e-12)]
    return float(np.median(smallest)) if smallest else 0.0


class _Likelihood:
    """The filter's innovation log-likelihood over the log for given noise values (kinematics computed once)."""

    def __init__(self, log: WalkingLog, config, progress=None):
        from .inekf.config import resolve_noise
        from .inekf.inputs import kinematics_from_log
        self.log, self.progress = log, progress
        self.config = replace(config, cov_every=10 ** 9, std_every=10 ** 9)
        self.base = resolve_noise(log, config)
        # covariances for unit encoder noise (joints.csv: position and orientation scale with it) or unit
        # sole-position noise (feet.csv: the position only)
        self.kin_unit = kinematics_from_log(log, 1.0, 1.0)
        self.evaluations = 0

    def __call__(self, noise: dict):
        from .inekf import run_filter
        k = self.kin_unit
        if self.log.joints is not None:
            s2 = noise["encoder"] ** 2
            kin = replace(k, cov_pos=k.cov_pos * s2, cov_rot=None if k.cov_rot is None else k.cov_rot * s2)
        else:
            kin = replace(k, cov_pos=k.cov_pos * noise.get("foot_position", FEET_POSITION_STD_M) ** 2)
        result = run_filter(self.log, replace(self.config, noise=noise), kinematics=kin)
        self.evaluations += 1
        return result.stats.innovation_log_likelihood(), result.stats.nis_by_kind()


def tune(log: WalkingLog, config, check: bool = True, progress=None, own_noise: dict | None = None) -> TuneResult:
    """The noise values of a log: the sensors from their floors, the slip density by maximising the
    innovation likelihood (config: the filter settings the values are for; own_noise: the noise entries of
    the log's metadata.json the block keeps, by default the log's)."""
    from scipy.optimize import minimize_scalar
    if log.groundtruth is not None:
        log = log.without_groundtruth()
    like = _Likelihood(log, config)
    before = {k: float(v) for k, v in like.base.items()}
    if log.joints is None and log.feet is not None:
        before.setdefault("foot_position", FEET_POSITION_STD_M)
    ll0, nis0 = like(before)
    floors, how = stream_floors(log)
    noise = {**before, **floors}

    def at_contact(x):
        return -like({**noise, "contact": math.exp(x)})[0]

    if progress:
        progress("tune", 0.3)
    lo, hi = (math.log(b) for b in CONTACT_BOUNDS)
    best = minimize_scalar(at_contact, bounds=(lo, hi), method="bounded", options={"xatol": 0.05})
    at_bound = min(abs(best.x - lo), abs(best.x - hi)) < 0.1
    found = float(math.exp(best.x))
    if at_bound:        # not a value to write: the default stays, the bound is said
        how["contact"] = (f"innovation likelihood at its search bound {found:.2g} (the log shows "
                          f"{'no slip' if best.x - lo < 0.1 else 'more slip than the bound'}): not in the block "
                          f"(the log's own value stays, else the default {DEFAULT_NOISE['contact']:g})")
    else:
        noise["contact"] = found
        how["contact"] = "innovation likelihood"
    if not floors:
        raise DrsError("no stream of the log shows its noise")
    # the likelihood decides: each value joins only if it does not lower the innovation likelihood (in the
    # order of floors, then the slip density), and with check, leaves again if scaling it back toward the value
    # before (x1.25 for a smaller value, x0.8 for a larger) raises the likelihood by more than MOVE_TOLERANCE
    candidates = {k: noise[k] for k in list(floors) + ([] if at_bound else ["contact"])}
    accepted, kept = dict(before), {}
    ll_acc, nis_acc = ll0, nis0
    for i, (key, value) in enumerate(candidates.items()):
        if progress:
            progress("tune", 0.4 + 0.2 * i / len(candidates))
        ll, nis = like({**accepted, key: value})
        if ll >= ll_acc:
            accepted[key], ll_acc, nis_acc = value, ll, nis
        else:
            kept[key] = f"lowers the innovation likelihood by {ll_acc - ll:.1f}: kept at {before.get(key, value):.4g}"
    checks = {}
    if check:
        for i, key in enumerate(k for k in candidates if k not in kept):
            if progress:
                progress("tune", 0.6 + 0.4 * i / len(candidates))
            checks[key] = tuple(like({**accepted, key: accepted[key] * f})[0] - ll_acc for f in CHECK_FACTORS)
        back = {k: (c[1] if accepted[k] < before[k] else c[0]) for k, c in checks.items()}   # toward `before`
        moved = {k: b for k, b in back.items() if b > MOVE_TOLERANCE}
        for key, rise in moved.items():
            f = CHECK_FACTORS[1] if accepted[key] < before[key] else CHECK_FACTORS[0]
            kept[key] = (f"the likelihood would move it back (+{rise:.1f} at x{f:g}): kept at "
                         f"{before.get(key, 0):.4g}")
            accepted[key] = before[key]
        if moved:
            ll_acc, nis_acc = like(accepted)
    tuned = {k: v for k, v in candidates.items() if k not in kept}
    ll1, nis1 = ll_acc, nis_acc
    own = dict(log.metadata.noise if own_noise is None else own_noise)
    return TuneResult(own, before, tuned, how, nis0, nis1, ll0, ll1, checks, like.evaluations,
                      found, kept)


def format_result(res: TuneResult) -> str:
    """The table `tune` prints: each value before and after, how it was found, the likelihood check; the NIS."""
    lines = [f"{'key':<20} {'before':>10} {'tuned':>10}  how (likelihood change at x0.8 / x1.25)"]
    for k, how in res.how.items():
        chk = res.checks.get(k)
        extra = f"  ({chk[0]:+.1f} / {chk[1]:+.1f})" if chk else ""
        v = res.tuned.get(k, res.before.get(k, float("nan")))
        why = f"; not written: {res.kept[k]}" if k in res.kept else ""
        lines.append(f"{k:<20} {res.before.get(k, float('nan')):>10.4g} {v:>10.4g}  {how}{extra}{why}")
    lines.append("")
    lines.append(f"{'NIS per innovation row (1 if consistent)':<42} {'before':>8} {'after':>8}")
    for kind in sorted(set(res.nis_before) | set(res.nis_after)):
        lines.append(f"{kind:<42} {res.nis_before.get(kind, float('nan')):>8.3f} "
                     f"{res.nis_after.get(kind, float('nan')):>8.3f}")
    lines.append(f"{'innovation log-likelihood':<42} {res.loglik_before:>8.5g} {res.loglik_after:>8.5g}")
    lines.append(f"({res.evaluations} filter runs)")
    return "\n".join(lines)
