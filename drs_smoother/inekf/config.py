"""Filter settings, initial states and priors (shared by the online filter, the log runner and the smoother)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DrsError, SettingError
from ..estimators import FILTER_VARIANTS
from ..options import ContactPolicy, Variant
from ..lie import hat
from ..numba_cache import njit
from .inputs import initial_attitude

if TYPE_CHECKING:                       # the estimation core reads a log only through its attributes
    from ..streams import WalkingLog

VARIANTS = FILTER_VARIANTS
POLICIES = ContactPolicy.names()       # contact models: Gao & Gu's single support foot, one column per foot
DEFAULT_NOISE = {"gyro": 0.002, "accel": 0.04, "encoder": 0.0087, "foot_velocity": 0.02,
                 "surface_orientation": 0.0005, "gyro_bias": 1e-4, "accel_bias": 1e-3, "contact": 0.003}


@dataclass(frozen=True)
class FilterConfig:
    """Filter settings; noise values left None come from the log's metadata, then DEFAULT_NOISE."""

    variant: Variant = Variant.PROPOSED        # a Variant or its name
    contacts: ContactPolicy = ContactPolicy.SUPPORT   # Gao & Gu's single support foot, or ALL (a column per foot)
    noise: dict = field(default_factory=dict)  # overrides of metadata.json 'noise' keys
    contact_std_m: float = 0.001               # S_c: sole compliance / contact-point uncertainty (m)
    # m/s/sqrt(Hz) added to the d process noise (slip); None: the noise key 'contact' (metadata, else 0.003)
    contact_velocity_floor: float | None = None
    sole_tilt_std_rad: float = 0.001           # added to the orientation measurement (sole/floor flatness)
    debounce_s: float = 0.02
    foot_velocity_max_gap_s: float = 0.2
    init_window_s: float = 1.0
    linearize_vd: str = "surface"              # v~d in A: "surface" twist at d^ (default) or "measured"
    # v~d: "state" (default): the surface's motion at each step's midpoint, a function of d in A (a
    # foot_velocity.csv sample carried with it); "input": Gao & Gu's, the latest sample (or the surface
    # twist at the step's start) held, a known input
    vd_model: str = "state"
    surface_smoothing_s: float = 0.2           # window of the surface normal that H is linearised about
    # None: on when the metadata's noise has gyro_bias/accel_bias (the command line's default is on: --no-bias)
    estimate_bias: bool | None = None
    cov_every: int = 1                         # keep the full covariance every n-th IMU sample
    std_every: int | None = None               # keep the world-frame std every n-th IMU sample (None: cov_every)
    init_std: dict = field(default_factory=lambda: {"roll_pitch": 0.2, "yaw": 0.6, "v": 0.5, "p": 0.01,
                                                    "bg": 0.01, "ba": 0.1})
    # the position prior of the command line's start (p = 0) when the log observes the position in the
    # world: camera base poses, or v~d from a rotating surface's twist (default_initial_state)
    unknown_position_std_m: float = 30.0
    # an IMU hole (an interval over 5x the nominal one): the robot's angular velocity and acceleration
    # during it, unmeasured, differ from the held sample by about this much (world axes, std), added to the
    # covariance (kernel.inflate_for_hole)
    imu_hole_gyro_std_rad_s: float = 0.5
    imu_hole_accel_std_m_s2: float = 2.0
    # a contact's leg-kinematics position innovation with a NIS above this (3 DOF; 40: p = 1e-8 for a foot that
    # stays) is a slip or a false contact: not applied; after contact_gate_reanchor rejections in a row (a
    # slip persists, an outlier does not) the contact point is re-anchored from the kinematics.
    # None (the default until it is measured on every surface family): every update applied
    contact_gate_nis: float | None = None
    contact_gate_reanchor: int = 1
    # single support: a foot whose flag rises while the support foot is down takes support only once its sole
    # moves slower than this relative to the support sole (m/s; base frame, from the kinematics and the gyro,
    # smoothed over 20 ms): a flag raised in swing is not a touchdown. None: at once (Gao & Gu's)
    touchdown_speed_m_s: float | None = None
    # the measured contacts' probability at each kinematics sample (off by default: it measured no better;
    # contact_models/contact_probability.py): Bayes' rule between a foot that stays (its sole's velocity relative
    # to the surface ~ N(0, s^2 I), s^2 the running mean of the robot's own, at least stance_speed_std_m_s^2) and
    # one that slips (~ N(0, (s^2 + slip_speed_std_m_s^2) I)); the prior contact_prior, times a logistic of the
    # foot's normal force between the contact thresholds with one no older than foot_force_max_gap_s
    # (contact_force_off_n .. contact_force_on_n, N; None: the log's contact trigger's, or metadata.json's
    # "contact_force"). A doubted point gets a slipping point's random walk, (1 - p) slip_density^2 dt per axis.
    contact_probability: bool = False
    stance_speed_std_m_s: float = 0.05
    slip_speed_std_m_s: float = 1.0
    slip_density_m_s_sqrt_hz: float = 1.0
    contact_prior: float = 0.9999
    contact_force_on_n: float | None = None
    contact_force_off_n: float | None = None
    foot_force_max_gap_s: float = 0.2
    # the flat foot (off by default: docs/model.md, "Flat feet"): the support sole's world rotation in the state
    # (state.py), measured at every kinematics sample by the sole's rotation from the kinematics (3 rows, noise:
    # the kinematics' rotation noise plus sole_tilt_std_rad^2), the normal alignment then on it; while the foot
    # stands it turns with the surface plus a random walk of foot_turn_std_rad_sqrt_s (rad/sqrt(s), per axis)
    flat_feet: bool = False
    foot_turn_std_rad_sqrt_s: float = 0.03

    def __post_init__(self):
        if self.linearize_vd not in ("surface", "measured"):
            raise DrsError(f"linearize_vd: 'surface' or 'measured', got '{self.linearize_vd}'")
        if self.vd_model not in ("state", "input"):
            raise DrsError(f"vd_model: 'state' or 'input', got '{self.vd_model}'")
        if self.touchdown_speed_m_s is not None and not self.touchdown_speed_m_s > 0:
            raise SettingError("FilterConfig.touchdown_speed_m_s", f"positive, got {self.touchdown_speed_m_s}")
        if self.contact_gate_reanchor < 1:
            raise SettingError("FilterConfig.contact_gate_reanchor", f"at least 1, got {self.contact_gate_reanchor}")
        for name in ("stance_speed_std_m_s", "slip_speed_std_m_s", "slip_density_m_s_sqrt_hz", "foot_force_max_gap_s",
                     "foot_turn_std_rad_sqrt_s"):
            if not getattr(self, name) > 0:
                raise SettingError(f"FilterConfig.{name}", f"positive, got {getattr(self, name)}")
        if not 0.0 < self.contact_prior < 1.0:
            raise SettingError("FilterConfig.contact_prior", f"between 0 and 1 (exclusive), got {self.contact_prior}")
        on, off = self.contact_force_on_n, self.contact_force_off_n
        if (on is None) != (off is None) or (on is not None and not (math.isfinite(on) and on > off >= 0)):
            raise SettingError("FilterConfig.contact_force_on_n", f"with contact_force_off_n, on > off >= 0 (N), got "
                                                                  f"{on} and {off}")
        object.__setattr__(self, "contacts", ContactPolicy.of(self.contacts, "FilterConfig.contacts"))
        object.__setattr__(self, "variant", Variant.of(self.variant, "FilterConfig.variant"))
        if self.flat_feet and self.contacts != ContactPolicy.SUPPORT:
            raise SettingError("FilterConfig.flat_feet", "with the support policy only (one support foot's rotation)")


@dataclass
class InitialState:
    """Initial estimate for M trials (world frame) and the prior covariance of [xi_R, xi_v, xi_p] (+ biases)."""

    R: np.ndarray            # (M, 3, 3)
    v: np.ndarray            # (M, 3)
    p: np.ndarray            # (M, 3)
    P0: np.ndarray           # (M, 9, 9) or (M, 15, 15) with biases
    bias: np.ndarray | None = None  # (M, 6)


def resolve_noise(source, config: FilterConfig) -> dict:
    """Noise values: DEFAULT_NOISE, then the metadata's (source: a WalkingLog or its Metadata), then
    config.noise, then config.contact_velocity_floor as 'contact' (the contact point's slip density) if set."""
    meta = getattr(source, "metadata", source)
    noise = dict(DEFAULT_NOISE)
    noise.update(meta.noise)
    noise.update(config.noise)
    if config.contact_velocity_floor is not None:          # set in code: it wins
        noise["contact"] = config.contact_velocity_floor
    return noise


@njit(cache=True)
def density_of(floor, foot_velocity_std, rate_hz, static):
    """Process-noise density (m/s/sqrt(Hz)) of a contact point: the measured v~d's noise held over a
    sample period (s^2 / rate; 30 Hz without a rate, rate_hz 0) plus the slip floor (static: floor only)."""
    rate = rate_hz if rate_hz > 0 else 30.0
    measured = 0.0 if static else foot_velocity_std ** 2 / rate
    return math.sqrt(floor ** 2 + measured)


def contact_velocity_density(config: FilterConfig, noise: dict, foot_velocity_rate_hz: float | None) -> float:
    """density_of with the filter's settings (foot_velocity_rate_hz None: no rate yet)."""
    return float(density_of(noise["contact"], noise["foot_velocity"], foot_velocity_rate_hz or 0.0,
                            config.variant == "static-contact"))


def estimates_bias(metadata, config: FilterConfig) -> bool:
    """Whether the filter estimates IMU biases: config.estimate_bias, else when the metadata's noise has
    gyro_bias or accel_bias (their random walks; DEFAULT_NOISE's when only one is given)."""
    if config.estimate_bias is not None:
        return config.estimate_bias
    return "gyro_bias" in metadata.noise or "accel_bias" in metadata.noise


def with_bias_prior(init: InitialState, config: FilterConfig) -> InitialState:
    """An initial state without biases (9 x 9 prior) given to a filter that estimates them: zero biases,
    independent of the rest, with config.init_std's bg and ba; an initial state with biases unchanged."""
    if init.P0.shape[-1] != 9:
        return init
    M = init.P0.shape[0]
    P0 = np.zeros((M, 15, 15))
    P0[:, :9, :9] = init.P0
    P0[:, 9:12, 9:12] = np.eye(3) * config.init_std["bg"] ** 2
    P0[:, 12:15, 12:15] = np.eye(3) * config.init_std["ba"] ** 2
    return replace(init, P0=P0, bias=np.zeros((M, 6)))


def attitude_initial_state(R0: np.ndarray, config: FilterConfig, with_bias: bool,
                           position_std_m: float | None = None) -> InitialState:
    """The initial state without ground truth: R0 (roll/pitch from the accelerometer), v = 0, p = 0,
    zero biases, the prior of config.init_std (its position std replaced by position_std_m if given)."""
    if position_std_m is not None:
        config = replace(config, init_std={**config.init_std, "p": position_std_m})
    return InitialState(R0[None], np.zeros((1, 3)), np.zeros((1, 3)), prior_covariance(config, R0, with_bias)[None],
                        np.zeros((1, 6)) if with_bias else None)


def position_is_observed(log: WalkingLog, config: FilterConfig) -> bool:
    """Whether the log observes the base's position in the world: camera base poses, or v~d from the twist
    of a surface that rotates (w_s x (d - p_s) depends on where the foot stands: vd_model "state", no
    foot_velocity.csv, the surface's RMS angular rate over 1 mrad/s; the smoothers' foot motion is then
    factors.foot_motion.surface_foot_motion_factor, a function of D)."""
    if log.camera_pose is not None and len(log.camera_pose.t):
        return True
    if config.vd_model != "state" or log.foot_velocity is not None:
        return False
    return surface_rotates(log)


def surface_rotates(log: WalkingLog) -> bool:
    """Whether surface.csv's surface rotates: its RMS angular rate over 1 mrad/s."""
    s = log.surface
    return bool(s is not None and len(s.t) and np.sqrt(np.mean(np.sum(s.w_world_surface ** 2, axis=1))) > 1e-3)


def default_initial_state(log: WalkingLog, config: FilterConfig, with_bias: bool) -> InitialState:
    """The initialisation of the command line: roll/pitch from the accelerometer over the first
    init_window_s, yaw 0, v = 0, p = 0 (std config.init_std['p'], or unknown_position_std_m when
    the log observes the position: position_is_observed)."""
    return attitude_initial_state(initial_attitude(log, config.init_window_s), config, with_bias,
                                  config.unknown_position_std_m if position_is_observed(log, config) else None)


def prior_covariance(config: FilterConfig, R0: np.ndarray, with_bias: bool,
                     v0: np.ndarray | None = None, p0: np.ndarray | None = None) -> np.ndarray:
    """P0 of [xi_R, xi_v, xi_p (, bg, ba)] for independent world-frame initial errors.

    config.init_std gives the std of the world-frame errors (rotation about the world axes,
    velocity, position); the right-invariant error is xi_v = dv + v^ x dtheta,
    xi_p = dp + p^ x dtheta, so P0 carries the matching correlations (an error in R alone
    does not move p)."""
    s = config.init_std
    n = 15 if with_bias else 9
    P = np.zeros((n, n))
    P[0:3, 0:3] = np.diag([s["roll_pitch"] ** 2, s["roll_pitch"] ** 2, s["yaw"] ** 2])
    P[3:6, 3:6] = np.eye(3) * s["v"] ** 2
    P[6:9, 6:9] = np.eye(3) * s["p"] ** 2
    if with_bias:
        P[9:12, 9:12] = np.eye(3) * s["bg"] ** 2
        P[12:15, 12:15] = np.eye(3) * s["ba"] ** 2
    T_inv = np.eye(n)
    T_inv[3:6, 0:3] = hat(np.zeros(3) if v0 is None else np.asarray(v0, float))
    T_inv[6:9, 0:3] = hat(np.zeros(3) if p0 is None else np.asarray(p0, float))
    return T_inv @ P @ T_inv.T


def expand_prior(P0: np.ndarray, with_bias: bool) -> np.ndarray:
    """(M, 9(+6)) prior -> (M, 12(+6)) with an empty d block (filled at the first support)."""
    M = P0.shape[0]
    n = 12 + (6 if with_bias else 0)
    P = np.zeros((M, n, n))
    P[:, :9, :9] = P0[:, :9, :9]
    if with_bias:
        P[:, 12:, 12:] = P0[:, 9:, 9:]
        P[:, 12:, :9] = P0[:, 9:, :9]
        P[:, :9, 12:] = P0[:, :9, 9:]
    return P
