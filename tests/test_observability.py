"""Observability rank of the linearised filter along true trajectories (docs/model.md).

O = [H_0; H_1 Phi_1; H_2 Phi_2 Phi_1; ...] over 2 s of walking, built with the
filter's own A (DRS process model), H (position, orientation) and the identity
jump. Unobservable directions = 12 - rank(O)."""
import numpy as np
import pytest

from numpy_process import error_dynamics, transition
from drs_smoother.inekf.state import SL_P, SL_R, FilterState
from drs_smoother.inekf.contact_models.support_foot import support_schedule
from drs_smoother.lie import hat
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.sim.sensors import SensorConfig
from drs_smoother.sim.simulate import contact_point_velocity, evaluate_truth, world_soles
from drs_smoother.sim.surface import make_surface

NOISE_FREE = SensorConfig(gyro=0, accel=0, encoder=0, foot_velocity=0, surface_orientation=0, jitter_s=0)
G = np.array([0.0, 0.0, -9.81])


def _unobservable_dims(scenario: str, orientation: bool, drs_process: bool = True, belt=None, camera: bool = False,
                       vd_of_d: bool = False):
    """(unobservable dimensions, smallest kept / largest singular value). camera: the base pose measured
    every 15th sample (33 Hz); vd_of_d: v~d the surface twist at the contact point estimate (its
    dependence on d in A), else a known input."""
    cfg = SimConfig(scenario=scenario, duration_s=2.0, seed=0, sensors=NOISE_FREE, belt_speed_m_s=belt)
    log = simulate(cfg)[0]
    t = log.joints.t
    surface = make_surface(scenario, belt)
    truth = evaluate_truth(surface, cfg.gait, t)
    vd_all = contact_point_velocity(surface, truth)
    feet = world_soles(truth)
    sched = support_schedule(t, log.contacts.t, log.contacts.in_contact, 0.02)
    rows, Phi_acc = [], np.eye(12)
    for j in range(len(t)):
        if j > 0:
            # Phi from j-1 to j along the truth (v~d of the support foot at j-1)
            fp = max(sched.support[j - 1], 0)
            st = FilterState(truth.base.R[j - 1][None], truth.base.v[j - 1][None], truth.base.p[j - 1][None],
                             feet[j - 1, fp][None, None], None, np.zeros((1, 12, 12)))
            vd = vd_all[j - 1, fp][None, None] if drs_process else np.zeros((1, 1, 3))
            w_s = truth.surface.w[j - 1] if vd_of_d else None
            Phi_acc = transition(error_dynamics(st, vd, G, w_s), t[j] - t[j - 1], False)[0] @ Phi_acc
        H = np.zeros((3, 12))
        H[:, SL_P], H[:, 9:12] = -np.eye(3), np.eye(3)
        rows.append(H @ Phi_acc)
        if orientation:
            Ho = np.zeros((3, 12))
            Ho[:, SL_R] = hat(truth.surface.R[j, :, 2])
            rows.append(Ho @ Phi_acc)
        if camera and j % 15 == 0:
            Hc = np.zeros((6, 12))
            Hc[0:3, SL_R], Hc[3:6, SL_R], Hc[3:6, SL_P] = np.eye(3), -hat(truth.base.p[j]), np.eye(3)
            rows.append(Hc @ Phi_acc)
    s = np.linalg.svd(np.vstack(rows), compute_uv=False)
    rank = int(np.sum(s > 1e-8 * s[0]))
    gap = s[rank - 1] / s[0]
    return 12 - rank, gap


def test_static_level_floor_has_four_unobservable_directions():
    dims, gap = _unobservable_dims("flat", orientation=True)
    assert dims == 4 and gap > 1e-6   # position (3) and yaw
    assert _unobservable_dims("flat", orientation=False)[0] == 4


def test_rocking_surface_with_orientation_measurement_has_three():
    dims, gap = _unobservable_dims("rocking-treadmill", orientation=True)
    assert dims == 3 and gap > 1e-6   # position only: yaw became observable


@pytest.mark.parametrize("belt", [0.0, 0.4])
def test_without_the_orientation_measurement_yaw_is_only_weakly_observable(belt):
    """Static-contact model: yaw is unobservable (a constant belt velocity is a Galilean frame).
    DRS process model alone: the rocking varies v~d a little, so yaw is observable only in
    principle, with a singular value far below the orientation measurement's."""
    assert _unobservable_dims("rocking-treadmill", orientation=False, drs_process=False, belt=belt)[0] == 4
    dims_po, weak = _unobservable_dims("rocking-treadmill", orientation=False, belt=belt)
    dims_prop, strong = _unobservable_dims("rocking-treadmill", orientation=True, belt=belt)
    assert dims_prop == 3 and strong > 100 * weak


@pytest.mark.parametrize("scenario", ["rocking-treadmill", "deck"])
def test_the_camera_base_pose_makes_every_direction_observable(scenario):
    """With the camera's base pose (position and yaw relative to the known surface) nothing is left
    unobservable; without it the position stays unobservable while v~d is a known input."""
    assert _unobservable_dims(scenario, orientation=True, camera=True)[0] == 0
    assert _unobservable_dims(scenario, orientation=True)[0] == 3


def test_position_on_a_rotating_surface_is_observable_through_the_surface_twist():
    """v~d = v_s + w_s x (d - p_s) with its dependence on d in A: on the deck (roll and pitch, the
    walk about 19 m from the rotation centre) and the platform the position becomes observable
    without a camera, weakly (over 2 s: smallest singular value 3e-5 and 2e-4 of the largest,
    against 9e-4 and 4e-3 with the camera); on the rocking treadmill, which rotates about one axis,
    the position along that axis stays unobservable (w x d is blind to it); a still floor shows nothing."""
    for scenario in ("deck", "platform"):
        dims, weak = _unobservable_dims(scenario, orientation=True, vd_of_d=True)
        dims_cam, strong = _unobservable_dims(scenario, orientation=True, camera=True)
        assert dims == 0 and dims_cam == 0
        assert weak < 0.1 * strong
    assert _unobservable_dims("rocking-treadmill", orientation=True, vd_of_d=True)[0] == 1
    assert _unobservable_dims("flat", orientation=True, vd_of_d=True)[0] == 4
