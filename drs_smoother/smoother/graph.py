"""Build the DRS factor graph of a walking log (docs/model.md, the factor table), keyframe by keyframe.

One builder serves the batch smoother (all keyframes, then Levenberg-Marquardt) and the online
fixed-lag smoother (each keyframe as soon as its data are in): it only reads data up to
the keyframe's time (and the IMU sample after it, for the midpoint rule), through causal
histories. Keyframes sit on kinematics samples: a regular time grid (the keyframe rate,
default 50 Hz) and every sample where the support foot changes, so each switching factor
uses the kinematics of its own instant (KeyframeSelector). Variables: X_k (gtsam.NavState, base in world), one
support point D per keyframe (two at a switch: the old foot's and the new foot's), one
constant IMU bias B. Factors: ImuFactor2 between keyframes (GTSAM preintegration),
BetweenFactorPoint3 of the integrated contact velocity between a foot's D variables,
leg kinematics on (X_k, D), support switching on (X_k, D_old, D_new), normal alignment
on X_k, the camera's base poses on X_k (each frame on the first keyframe after it), and priors on
X_0 (from the InEKF) and B. The leg-kinematics and normal-alignment
factors carry every reading since the previous keyframe, referred to t_k and averaged
(kinematics_window.py), so the graph uses the same kinematics as the 500 Hz filter.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import gtsam
import numpy as np

from ..factors.camera_pose import camera_pose_factor
from ..factors.foot_motion import foot_motion_factor, surface_foot_motion_factor
from ..factors.imu import imu_factor, preintegrate, preintegration_params
from ..factors.leg_kinematics import leg_kinematics_factor
from ..factors.normal_alignment import normal_alignment_factor
from ..factors.sole_orientation import sole_orientation_factor, sole_orientation_in_surface
from ..factors.support_switch import support_switch_factor

from ..errors import SettingError
from ..inekf.config import FilterConfig, contact_velocity_density
from ..inekf.histories import CameraPoseHistory, FootVelocityHistory, Growing, SurfaceHistory, surface_motion_at
from ..inekf.contact_models.columns import ColumnsStep
from ..inekf.contact_models.support_foot import REINIT, SWITCH, SupportStep
from ..lie import hat
from .kinematics_window import imu_track, keyframe_window
from .stats import GraphCounts

X = lambda k: gtsam.symbol("x", k)  # noqa: E731
D = lambda k: gtsam.symbol("d", k)  # noqa: E731
B = gtsam.symbol("b", 0)
O = lambda k: gtsam.symbol("o", k)  # noqa: E731  (a support phase's sole orientation in the surface frame)
FIXED_BIAS_STD = 1e-6    # the bias prior when it is not estimated
DEFAULT_BIAS_PRIOR_STD = (0.01, 0.1)   # gyro rad/s, accel m/s^2: estimated, an initial covariance without biases


@dataclass(frozen=True)
class SmootherConfig:
    """Smoother settings (the filter's noise settings are shared through `filter`)."""

    keyframe_hz: float = 50.0      # batch and fixed-lag (iSAM2 update mean 3.6 ms, p99 7.6 ms at 50 Hz: within the period)
    filter: FilterConfig = field(default_factory=FilterConfig)
    max_iterations: int = 30                              # batch Levenberg-Marquardt (converged runs stop earlier)
    fixed_lag_iterations: int = 2                         # at most, per fixed-lag update (bounds its latency)
    fixed_lag_relinearize_rad: float = 0.005              # iterate again while the newest attitude moves more
    isam2_relinearize_threshold: float = 0.05             # fixed-lag (iSAM2): relinearise variables that moved more
    isam2_relinearize_skip: int = 1                       # ... checked every n-th update
    fixed_lag_restart_every_s: float = 0.5                # fixed-lag: a new window starts once one spans lag_s + this
    fixed_lag_restart_chunk: int = 10                     # ... built over several updates, this many keyframes each
    # fixed-lag: a window's heading at its first keyframe held to the front end's within this std (rad) where the
    # front end's is less certain (an unknown heading on a level floor: a window's own data carry none; 0: off)
    fixed_lag_heading_std_rad: float = 0.05
    relative_tolerance: float = 1e-6                      # batch: stop when a step lowers the error less
    # leg-kinematics and foot-motion factors under a Huber loss of this threshold (whitened std; a slip or a
    # false contact weighs linearly): None, plain Gaussians (the default until measured on every family)
    contact_huber_k: float | None = None
    # the flat foot (both smoothers, support policy): the support sole's full orientation relative to the
    # surface held constant through each support phase (factors/sole_orientation.py); off by default
    flat_feet: bool = False

    def __post_init__(self):
        if self.filter.flat_feet:
            raise SettingError("FilterConfig.flat_feet", "not in a smoother's front end (the smoothers' flat foot: "
                                                         "SmootherConfig.flat_feet)")


@dataclass
class KeyframeGraph:
    """The graph, its initial values and what each key means."""

    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    t: np.ndarray            # (K,) keyframe times
    kin_index: np.ndarray    # (K,) kinematics sample of each keyframe
    d_key_of: np.ndarray     # (K,) the D key in force after each keyframe (-1: no support)
    with_bias: bool
    counts: GraphCounts


class KeyframeSelector:
    """Chooses keyframes among kinematics samples as they come (the same rule for batch and online).

    Events (support changes) are always keyframes; a grid keyframe is the first sample at least
    one keyframe period after the previous keyframe, dropped if an event follows within half a
    period (very short IMU factors are nearly singular: the marginals and the fixed-lag solves
    fail on them; its readings join the event's window). So a grid keyframe is decided half a
    period after its time (the online delay)."""

    def __init__(self, rate_hz: float):
        self.period = 1.0 / rate_hz
        self.min_gap = 0.5 * self.period - 1e-9
        self.last = -np.inf
        self.pending: tuple[int, float] | None = None

    def push(self, j: int, t: float, event: bool) -> list[int]:
        """Feed sample j (time t); returns the keyframes decided now, in order."""
        out = []
        if self.pending is not None and (t - self.pending[1] >= self.min_gap or event):
            if not (event and t - self.pending[1] < self.min_gap):
                out.append(self.pending[0])
                self.last = self.pending[1]
            self.pending = None
        if event:
            out.append(j)
            self.last = t
        elif self.last == -np.inf:
            out.append(j)                  # the first sample
            self.last = t
        elif self.pending is None and t - self.last >= self.period - 1e-9:
            self.pending = (j, t)
        return out

    def push_rows(self, kin_t, t_imu0: float, skipped, event, j0: int, j1: int) -> list[tuple[int, int]]:
        """push each kinematics row j0 .. j1 - 1 (time kin_t[j]; skipped[j - j0]: the front end's step is None,
        event[j - j0]: is_event), those before the first IMU sample left out: (keyframe, the row that decided
        it) for the keyframes decided, in order."""
        out = []
        for j in range(j0, j1):
            if kin_t[j] < t_imu0 or skipped[j - j0]:
                continue
            out += [(jk, j) for jk in self.push(j, float(kin_t[j]), bool(event[j - j0]))]
        return out

    def flush(self, j_last: int, t_last: float) -> list[int]:
        """At the end of the stream: the pending keyframe, and the last sample unless it is within half a
        period of the last keyframe (an IMU factor of 1.7 ms at the end of a 30 s log made GTSAM's
        marginals indeterminate: the estimates then end at that keyframe)."""
        out = []
        if self.pending is not None:
            out.append(self.pending[0])
            self.last = self.pending[1]
            self.pending = None
        if t_last - self.last >= self.min_gap:
            out.append(j_last)
            self.last = t_last
        return out


class GraphData:
    """What the builder reads, per kinematics sample j and as histories (batch: filled at once;
    online: appended as the front end applies the measurements)."""

    def __init__(self, n_feet: int, gravity: np.ndarray, fv_max_gap_s: float):
        self.imu_t, self.gyro, self.accel = Growing(), Growing((3,)), Growing((3,))
        self.kin_t = Growing()
        self.p_base_sole, self.cov_pos = Growing((n_feet, 3)), Growing((n_feet, 3, 3))
        self.n_base_sole, self.cov_rot, self.J_pos = None, None, None
        self.support, self.action, self.previous, self.measure1 = Growing(), Growing(), Growing(), Growing()
        self.has_column, self.measure = Growing((n_feet,)), Growing((n_feet,))
        self.p_contact = Growing((n_feet,))      # the front end's contact probability (1: not computed)
        self.front_R, self.front_v, self.front_p = Growing((3, 3)), Growing((3,)), Growing((3,))
        self.surface = SurfaceHistory(gravity)
        self.fv = FootVelocityHistory(n_feet, fv_max_gap_s)
        self.camera = CameraPoseHistory()
        self.has_fv = False

    def add_kinematics(self, t: float, p_base_sole, cov_pos, n_base_sole, cov_rot, J_pos) -> None:
        self.kin_t.append(t)
        self.p_base_sole.append(p_base_sole)
        self.cov_pos.append(cov_pos)
        for name, x in (("n_base_sole", n_base_sole), ("cov_rot", cov_rot), ("J_pos", J_pos)):
            if x is not None:
                if getattr(self, name) is None:
                    setattr(self, name, Growing(np.shape(x)))
                getattr(self, name).append(x)

    def add_schedule(self, step: SupportStep | ColumnsStep, p_contact) -> None:
        """The contact model's step at this sample (the support policy's or the multi-contact one's) and the
        measured contacts' probability (F,)."""
        self.p_contact.append(p_contact)
        if isinstance(step, SupportStep):
            self.support.append(step.foot)
            self.action.append(step.action)
            self.previous.append(step.previous)
            self.measure1.append(step.measure)
        else:
            self.has_column.append(step.has_column)
            self.measure.append(step.measure)

    def add_front(self, R, v, p) -> None:
        self.front_R.append(R)
        self.front_v.append(v)
        self.front_p.append(p)

    def extend(self, kin, steps: list, front_R: np.ndarray, front_v: np.ndarray, front_p: np.ndarray,
               p_contact: np.ndarray) -> None:
        """A whole log at once (the batch smoother): its inputs.Kinematics, the contact model's step at
        every sample (all of one type), the contacts' probability (J, F) and the front end's states there, as
        add_* one by one would."""
        self.kin_t.extend(kin.t)
        self.p_contact.extend(p_contact)
        self.p_base_sole.extend(kin.p_base_sole)
        self.cov_pos.extend(kin.cov_pos)
        for name in ("n_base_sole", "cov_rot", "J_pos"):
            x = getattr(kin, name)
            if x is not None:
                setattr(self, name, Growing(x.shape[1:]))
                getattr(self, name).extend(x)
        if steps and isinstance(steps[0], SupportStep):
            for field_name, g in (("foot", self.support), ("action", self.action), ("previous", self.previous),
                                  ("measure", self.measure1)):
                g.extend(np.array([getattr(s, field_name) for s in steps], float))
        elif steps:
            self.has_column.extend(np.array([s.has_column for s in steps], float))
            self.measure.extend(np.array([s.measure for s in steps], float))
        self.front_R.extend(front_R)
        self.front_v.extend(front_v)
        self.front_p.extend(front_p)


class GraphBuilder:
    """Adds one keyframe at a time to the DRS graph (see the module docstring).

    prior: (R0, v0, p0, P0) of the first keyframe's state (P0: the filter's initial covariance, right-invariant
    9x9, or 15x15 with the biases' prior [bg, ba] after it: the bias key's prior);
    b0: the initial bias [bg, ba] (or None without bias estimation)."""

    def __init__(self, data: GraphData, config: SmootherConfig, noise: dict, gravity: np.ndarray,
                 u_belt: np.ndarray, multi: bool, with_bias: bool, P0: np.ndarray, b0: np.ndarray | None):
        self.data, self.config, self.noise, self.multi, self.with_bias = data, config, noise, multi, with_bias
        fcfg = config.filter
        self.use_orientation = fcfg.variant == "proposed"
        self.use_vd = fcfg.variant != "static-contact"
        self.g = np.asarray(gravity, float)
        self.u_belt = u_belt
        P0 = np.asarray(P0, float)
        self.P0 = P0[:9, :9]
        self.params = preintegration_params(gravity, noise["gyro"], noise["accel"])
        self.b_init = np.zeros(6) if b0 is None else np.asarray(b0, float)
        self.b0 = gtsam.imuBias.ConstantBias(self.b_init[3:], self.b_init[:3])
        self.graph = gtsam.NonlinearFactorGraph()         # every keyframe's factors, in order
        self.values = gtsam.Values()                      # every keyframe's variables
        # the latest keyframe's own factors and new variables (B and its prior with the first keyframe's), added to
        # graph and values as a whole when the keyframe is complete: an online smoother takes them as they are
        self.new_factors = gtsam.NonlinearFactorGraph()
        self.new_values = gtsam.Values()
        self.new_values.insert(B, constant_bias=self.b0)   # (the keyword: pybind11 skips the other overloads)
        if with_bias and P0.shape[0] == 15:
            order = np.r_[12:15, 9:12]                  # gtsam's ConstantBias vector: [accelerometer, gyroscope]
            bias_model = gtsam.noiseModel.Gaussian.Covariance(P0[np.ix_(order, order)])
        else:
            s = DEFAULT_BIAS_PRIOR_STD if with_bias else (FIXED_BIAS_STD, FIXED_BIAS_STD)
            bias_model = gtsam.noiseModel.Diagonal.Sigmas(np.r_[[s[1]] * 3, [s[0]] * 3])
        self.new_factors.add(gtsam.PriorFactorConstantBias(B, self.b0, bias_model))
        self.s2c = fcfg.contact_std_m ** 2 * np.eye(3)
        self.tilt2 = fcfg.sole_tilt_std_rad ** 2
        self.counts = GraphCounts()
        self.kf: list[int] = []
        self.t_kf: list[float] = []
        self.d_key_of: list[int] = []
        self.n_d = 0
        self.cur_key, self.cur_foot = -1, -1          # support policy: the support point chain
        self.cur_o, self.n_o = -1, 0                  # flat feet: the support phase's sole orientation key
        # flat feet: (kinematics sample j, foot) -> the sole's rotation in the base frame (the caller sets it)
        self.sole_rotation: Callable[[int, int], np.ndarray] | None = None
        self.chains: dict[int, int] = {}              # multi-contact: foot -> its current D key

    # -------------------------------------------------------------- helpers
    def _new_d(self, value: np.ndarray) -> int:
        key = D(self.n_d)
        self.n_d += 1
        self.new_values.insert(key, value)
        return key

    def _moved_d(self, k: int, key: int, foot: int) -> tuple[int, np.ndarray]:
        """The next D of a foot in contact since keyframe k-1, moved with the surface (foot-motion
        factor); returns it and the contact-point velocity over the window."""
        t0, t1 = self.t_kf[k - 1], self.t_kf[k]
        data = self.data
        state = self.config.filter.vd_model == "state"
        x = self.values.atPoint3(key)
        rate = None                   # set where the displacement depends on D (surface_foot_motion_factor)
        if not self.use_vd:
            disp = np.zeros(3)
        elif data.has_fv and (not state or not len(data.surface)):
            disp = data.fv.integral(t0, t1, foot)
        elif data.has_fv:
            disp = data.fv.carried_integral(t0, t1, foot, data.surface, x, self.u_belt)
        else:                         # the surface's twist at D, trapezoid over the interval
            (a0, W0), (a1, W1) = data.surface.velocity_field(t0, self.u_belt), data.surface.velocity_field(t1, self.u_belt)
            offset, W = 0.5 * (a0 + a1) * (t1 - t0), 0.5 * (W0 + W1) * (t1 - t0)
            disp, rate = offset + W @ x, W if state else None
        new = self._new_d(x + disp)
        density = contact_velocity_density(self.config.filter, self.noise, data.fv.rate_hz() if data.has_fv else None)
        fc = self.config.filter
        if fc.contact_probability:
            slip = slip_variance(data.kin_t.a, data.p_contact.a, t0, t1, foot, fc.slip_density_m_s_sqrt_hz)
            density = np.sqrt(density ** 2 + slip / (t1 - t0))
        k_h = self.config.contact_huber_k
        self.new_factors.add(foot_motion_factor(key, new, disp, t1 - t0, density, k_h) if rate is None else
                       surface_foot_motion_factor(key, new, offset, rate, t1 - t0, density, k_h))
        self.counts.foot_motion += 1
        return new, disp / (t1 - t0)

    def _kinematics_factors(self, k: int, j: int, idx: np.ndarray, foot: int, key: int, R_k: np.ndarray,
                            v_contact: np.ndarray) -> None:
        """Leg kinematics (and normal alignment) of the readings idx of one foot, referred to keyframe k."""
        if not len(idx):
            return
        data = self.data
        use_n = self.use_orientation and data.n_base_sole is not None
        w = keyframe_window(data.imu_t.a, data.gyro.a, data.accel.a, self.b_init, data.kin_t.a, idx, j, foot,
                            data.p_base_sole.a, data.cov_pos.a, self.s2c, R_k, self.g, v_contact,
                            data.n_base_sole.a if use_n else None,
                            data.cov_rot.a if use_n and data.cov_rot is not None else None, self.tilt2, data.surface)
        self.new_factors.add(leg_kinematics_factor(X(k), key, w.p_base_sole, w.cov, w.tau_s, self.config.contact_huber_k))
        self.counts.kinematics += 1
        self.counts.kinematics_readings += w.n
        if w.n_base_sole is not None:
            sigma = np.sqrt(w.rot_var + self.noise["surface_orientation"] ** 2)
            self.new_factors.add(normal_alignment_factor(X(k), w.n_world_surface, w.n_base_sole, sigma))
            self.counts.orientation += 1

    def _track(self, t_query: np.ndarray):
        """The bias-corrected IMU dead-reckoned over the IMU samples around t_query (relative motion only)."""
        d = self.data
        ti = d.imu_t.a
        lo = max(int(np.searchsorted(ti, t_query.min(), side="right")) - 1, 0)
        hi = min(int(np.searchsorted(ti, t_query.max(), side="right")) + 1, len(ti))
        return imu_track(ti[lo:hi], d.gyro.a[lo:hi] - self.b_init[:3], d.accel.a[lo:hi] - self.b_init[3:], t_query)

    # -------------------------------------------------------------- one keyframe
    def add_keyframe(self, j: int) -> int:
        """Add kinematics sample j as the next keyframe; returns its index k."""
        data = self.data
        k = len(self.kf)
        if k:
            self.new_factors, self.new_values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        self.kf.append(j)
        self.t_kf.append(float(data.kin_t.a[j]))
        self.counts.keyframes += 1
        R_k, v_k, p_k = data.front_R.a[j], data.front_v.a[j], data.front_p.a[j]
        nav_k = _nav(R_k, p_k, v_k)
        self.new_values.insert(X(k), nav_state=nav_k)
        if k == 0:
            cov = navstate_covariance(R_k, v_k, p_k, self.P0)
            self.new_factors.add(gtsam.PriorFactorNavState(X(0), nav_k, gtsam.noiseModel.Gaussian.Covariance(
                cov + 1e-12 * np.eye(9))))
        else:
            pim = preintegrate(self.params, self.b0, data.imu_t.a, data.gyro.a, data.accel.a, self.t_kf[k - 1],
                               self.t_kf[k])
            self.new_factors.add(imu_factor(X(k - 1), X(k), B, pim))
            self.counts.imu += 1
        if self.multi:
            window = np.arange(self.kf[k - 1] + 1, j + 1) if k > 0 else np.array([j])
            self.d_key_of.append(self._multi(k, j, window, R_k, p_k))
        else:
            self.d_key_of.append(self._support(k, j, R_k, p_k))
        if len(data.camera):
            self._camera_factors(k, R_k)
        self.graph.push_back(self.new_factors)
        self.values.insert(self.new_values)
        return k

    def _camera_factors(self, k: int, R_k: np.ndarray) -> None:
        """The camera's base poses of the window [t_{k-1}, t_k) (the first keyframe: within one keyframe
        period before it), referred to t_k with the IMU's motion between the two times. (A frame stamped
        t_k itself goes to the next keyframe: on equal stamps it comes after the kinematics, so the front
        end's state at keyframe k, a fixed-lag window's prior, does not hold it.)"""
        cam = self.data.camera
        t_k = self.t_kf[k]
        t0 = self.t_kf[k - 1] if k > 0 else t_k - 1.0 / self.config.keyframe_hz
        ts = cam.t.a
        idx = np.arange(int(np.searchsorted(ts, t0, side="left")), int(np.searchsorted(ts, t_k, side="left")))
        if not len(idx):
            return
        track = self._track(np.append(ts[idx], t_k))
        Rk_t, vk_t, pk_t = track.R[-1], track.v[-1], track.p[-1]
        for n, i in enumerate(idx):
            tau = float(ts[i] - t_k)
            dR = Rk_t.T @ track.R[n]                                  # R_k^T R(t_f)
            beyond = Rk_t.T @ (track.p[n] - pk_t - vk_t * tau)         # base frame at t_k, without gravity
            self.new_factors.add(camera_pose_factor(X(k), cam.R.a[i], cam.p.a[i], cam.cov.a[i], dR, beyond, self.g, tau,
                                              R_k))
            self.counts.camera += 1

    def _multi(self, k, j, window, R_k, p_k) -> int:
        data = self.data
        has, measure = data.has_column.a, data.measure.a            # float registers: read where needed
        for foot in list(self.chains):
            self.chains[foot], v_contact = self._moved_d(k, self.chains[foot], foot)
            self._kinematics_factors(k, j, window[measure[window, foot] != 0], foot, self.chains[foot], R_k,
                                     v_contact)
            if not has[j, foot]:                                   # lifted off in the window
                del self.chains[foot]
        for foot in np.flatnonzero(has[j]):                       # touched down in the window
            foot = int(foot)
            if foot not in self.chains:
                idx = window[measure[window, foot] != 0]
                # the world point under the foot, from its reading nearest the keyframe
                self.chains[foot] = self._new_d(p_k + R_k @ data.p_base_sole.a[idx[-1], foot])
                self._kinematics_factors(k, j, idx, foot, self.chains[foot], R_k, np.zeros(3))
        return next(iter(self.chains.values()), -1)

    def _support(self, k, j, R_k, p_k) -> int:
        data = self.data
        support, measure = data.support.a, data.measure1.a          # float registers: read where needed
        act, foot = int(data.action.a[j]), int(support[j])
        fresh = False
        before = int(data.previous.a[j]) if act == SWITCH else foot      # the foot on the ground before the action
        v_contact = np.zeros(3)        # contact-point velocity over the window (world)
        if self.cur_key >= 0 and before == self.cur_foot and act != REINIT:
            # the support point moves with the surface since the previous keyframe
            self.cur_key, v_contact = self._moved_d(k, self.cur_key, self.cur_foot)
        elif before >= 0:
            # (re)initialised support point: tied to the base by the kinematics only
            self.cur_key = self._new_d(p_k + R_k @ data.p_base_sole.a[j, before])
            fresh = True
        else:
            self.cur_key, self.cur_foot, self.cur_o = -1, -1, -1
            return -1
        # the kinematics of the window (t_{k-1}, t_k], referred to t_k and averaged
        lo = self.kf[k - 1] + 1 if k > 0 else j
        at_j = bool(measure[j]) or act == SWITCH or fresh          # sample j's own reading
        if k > 0 and not fresh:     # the window's readings of the foot on the ground before the action, and j's
            sel = (measure[lo:j + 1] != 0) & (support[lo:j + 1] == before)
            sel[-1] = at_j
            idx = np.flatnonzero(sel) + lo
        else:
            idx = np.array([j] if at_j else [], dtype=np.int64)
            if fresh and k > 0:
                self.counts.kinematics_unused += int(np.count_nonzero(measure[lo:j]))
        self._kinematics_factors(k, j, idx, before, self.cur_key, R_k, v_contact)
        if self.config.flat_feet:
            self._flat_foot(k, j, before, R_k, fresh or self.cur_o < 0)
        if act == SWITCH:
            h = data.p_base_sole.a[j, foot] - data.p_base_sole.a[j, before]
            if data.J_pos is not None:
                Jh = data.J_pos.a[j, foot] - data.J_pos.a[j, before]
                cov_h = self.noise["encoder"] ** 2 * Jh @ Jh.T + self.s2c
            else:
                cov_h = data.cov_pos.a[j, foot] + data.cov_pos.a[j, before] + self.s2c
            new = self._new_d(self.new_values.atPoint3(self.cur_key) + R_k @ h)   # (created at this keyframe)
            self.new_factors.add(support_switch_factor(X(k), self.cur_key, new, h, cov_h))
            self.counts.switch += 1
            self.cur_key = new
            if self.config.flat_feet:
                self._flat_foot(k, j, foot, R_k, True)
        self.cur_foot = foot
        return self.cur_key

    def _flat_foot(self, k: int, j: int, foot: int, R_k: np.ndarray, new_phase: bool) -> None:
        """The flat-foot factor of keyframe k for the support foot (a new orientation key when its support
        phase starts here), with the sole's rotation at sample j and the surface's at t_k."""
        s = self.data.surface
        R_s = surface_motion_at(s.t.a, s.R.a, s.p.a, s.v.a, s.w.a, s.t.n, self.t_kf[k])[0]
        R_bf = self.sole_rotation(j, foot)
        if not np.isfinite(R_bf).all():         # feet.csv without this foot's sole here: no factor
            if new_phase:
                self.cur_o = -1                 # the phase's orientation starts at its next reading
            return
        if new_phase:
            self.cur_o = O(self.n_o)
            self.n_o += 1
            self.new_values.insert(self.cur_o, rot3=sole_orientation_in_surface(R_s, R_k, R_bf))
        rot_var = 0.0 if self.data.cov_rot is None else float(np.trace(self.data.cov_rot.a[j, foot])) / 3
        self.new_factors.add(sole_orientation_factor(X(k), self.cur_o, R_s, R_bf, float(np.sqrt(rot_var + self.tilt2))))
        self.counts.flat_foot += 1

    def keyframe_graph(self) -> KeyframeGraph:
        return KeyframeGraph(self.graph, self.values, np.asarray(self.t_kf), np.asarray(self.kf, dtype=int),
                             np.asarray(self.d_key_of, dtype=int), self.with_bias, replace(self.counts))


def slip_variance(kin_t: np.ndarray, p_contact: np.ndarray, t0: float, t1: float, foot: int,
                  slip_density_m_s_sqrt_hz: float) -> float:
    """The slip's variance per axis (m^2) a foot's point gets over (t0, t1] from the front end's contact
    probability p_contact (J, F) at the kinematics samples kin_t (FilterConfig.contact_probability):
    (1 - p_j) slip_density^2 (t_j - t_{j-1}) summed over t0 < t_j <= t1, as the filter adds it at each sample."""
    j0, j1 = np.searchsorted(kin_t, [t0, t1], side="right")
    j0 = max(j0, 1)
    if j1 <= j0:
        return 0.0
    dt = kin_t[j0:j1] - kin_t[j0 - 1:j1 - 1]
    return float(np.sum((1.0 - p_contact[j0:j1, foot]) * dt)) * slip_density_m_s_sqrt_hz ** 2


def is_event(step: SupportStep | ColumnsStep) -> bool:
    """Whether a contact-model step must be a keyframe (the support policy's jumps and re-initialisations)."""
    return step.is_event


def _nav(R, p, v) -> gtsam.NavState:
    return gtsam.NavState(gtsam.Rot3(R), np.asarray(p, float), np.asarray(v, float))


def navstate_jacobian(R: np.ndarray, v: np.ndarray, p: np.ndarray) -> np.ndarray:
    """T with xi_nav = T xi: a right-invariant error xi = [R, v, p] (X^ = Exp(xi) X) in GTSAM's NavState
    tangent [dR, dp, dv] (body) at the estimate: X^ = X Exp(Ad_{X^-1} xi), body = Ad_{X^-1} xi, reordered."""
    Rt = R.T
    Ad_inv = np.zeros((9, 9))
    Ad_inv[0:3, 0:3] = Rt
    Ad_inv[3:6, 3:6] = Rt
    Ad_inv[6:9, 6:9] = Rt
    Ad_inv[3:6, 0:3] = -Rt @ hat(v)
    Ad_inv[6:9, 0:3] = -Rt @ hat(p)
    return Ad_inv[np.r_[0:3, 6:9, 3:6]]


def navstate_covariance(R: np.ndarray, v: np.ndarray, p: np.ndarray, P_xi: np.ndarray) -> np.ndarray:
    """Covariance in GTSAM's NavState tangent [dR, dp, dv] (body) of a right-invariant (R, v, p) covariance."""
    T = navstate_jacobian(R, v, p)
    return T @ P_xi @ T.T
