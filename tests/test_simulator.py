"""Tests that would catch a wrong simulator: IMU integration, FK, soles on the surface, contact velocity."""
from dataclasses import replace

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from drs_smoother.lie import quat_wxyz_to_rotation, so3_exp
from drs_smoother.sim import SimConfig, simulate
from drs_smoother.sim.sensors import SensorConfig
from drs_smoother.sim.simulate import evaluate_truth
from drs_smoother.sim.surface import make_surface

NOISE_FREE = SensorConfig(gyro=0, accel=0, encoder=0, foot_velocity=0, surface_orientation=0, jitter_s=0)


@pytest.fixture(scope="module", params=["rocking-treadmill", "ship", "platform"])
def clean_log(request):
    log, _ = simulate(SimConfig(scenario=request.param, duration_s=30.0, seed=3, sensors=NOISE_FREE))
    return log


def _integrate_imu(log):
    """RK4 strapdown integration of the noise-free IMU, cubic-spline interpolated between samples."""
    gt = log.groundtruth
    return _strapdown(log.imu.t, log.imu.gyro_base, log.imu.accel_base, log.metadata.gravity,
                      quat_wxyz_to_rotation(gt.quat_world_base_wxyz[0]), gt.v_world_base[0], gt.p_world_base[0])


def _strapdown(t, gyro_s, accel_s, g, R, v, p):
    """Positions (N, 3) and the final rotation of an IMU integrated from (R, v, p) at t[0]."""
    gyro, accel = CubicSpline(t, gyro_s), CubicSpline(t, accel_s)
    v, p = np.array(v, float), np.array(p, float)
    P = np.empty((len(t), 3))
    P[0] = p

    def f(tau, R, v):
        return R @ accel(tau) + g

    for k in range(len(t) - 1):
        h = t[k + 1] - t[k]
        # rotation: 4th-order Magnus-like RK on SO(3) using the gyro at the ends and middle
        w0, wm, w1 = gyro(t[k]), gyro(t[k] + h / 2), gyro(t[k + 1])
        Rm = R @ so3_exp((5 * w0 + 8 * wm - w1) * h / 24)   # R(t + h/2) to O(h^4)
        R1 = R @ so3_exp((w0 + 4 * wm + w1) * h / 6 + np.cross(w0, w1) * h * h / 12)
        a0, am, a1 = f(t[k], R, v), f(t[k] + h / 2, Rm, v), f(t[k + 1], R1, v)
        p = p + h * v + h * h / 6 * (a0 + 2 * am)
        v = v + h / 6 * (a0 + 4 * am + a1)
        R = R1
        P[k + 1] = p
    return P, R


def test_integrated_imu_reproduces_groundtruth(clean_log):
    P, R_end = _integrate_imu(clean_log)
    err = np.linalg.norm(P - clean_log.groundtruth.p_world_base, axis=1)
    # noise-free analytic IMU and a 4th-order integrator: 5e-8 m and 1.6e-11 measured over 30 s
    assert err.max() < 1e-6, f"strapdown position error {err.max():.2e} m over 30 s"
    R_true = quat_wxyz_to_rotation(clean_log.groundtruth.quat_world_base_wxyz[-1])
    assert np.linalg.norm(R_true.T @ R_end - np.eye(3)) < 1e-9


def test_forward_kinematics_of_joints_equals_groundtruth_soles(clean_log):
    robot = clean_log.robot_model()
    gt = clean_log.groundtruth
    # joints are on their own clock: compare at the exact truth of the joint stamps
    sim = clean_log.metadata.extra["simulation"]
    truth = evaluate_truth(make_surface(sim["scenario"]), SimConfig().gait, clean_log.joints.t)
    p_fk, R_fk = robot.sole_poses_batch(clean_log.joints.q)
    soles_w = truth.surface.p[:, None] + np.einsum("nij,nfj->nfi", truth.surface.R, truth.soles_surface)
    p_true = np.einsum("nji,nfj->nfi", truth.base.R, soles_w - truth.base.p[:, None])
    assert np.abs(p_fk - p_true).max() < 1e-6
    # and at the ground-truth clock, the log's groundtruth_feet agree with the same truth
    tr_gt = evaluate_truth(make_surface(sim["scenario"]), SimConfig().gait, gt.t)
    np.testing.assert_allclose(clean_log.groundtruth_feet.p_world_sole,
                               tr_gt.surface.p[:, None] + np.einsum("nij,nfj->nfi", tr_gt.surface.R, tr_gt.soles_surface),
                               atol=1e-12)
    # sole z axes are parallel to the surface normal
    n_sole_world = np.einsum("nij,nfj->nfi", truth.base.R, R_fk[..., 2])
    n_surface = truth.surface.R[:, :, 2]
    assert np.abs(n_sole_world - n_surface[:, None]).max() < 1e-6


def _surface_at(log, t):
    """Surface pose at times t from surface.csv (linear in position, nearest-sample-free slerp-like)."""
    s = log.surface
    R = quat_wxyz_to_rotation(np.stack([np.interp(t, s.t, s.quat_world_surface_wxyz[:, i]) for i in range(4)], 1))
    p = np.stack([np.interp(t, s.t, s.p_world_surface[:, i]) for i in range(3)], 1)
    return R, p


def test_stance_soles_stay_on_the_surface_and_move_with_it(clean_log):
    sim = clean_log.metadata.extra["simulation"]
    gt_feet = clean_log.groundtruth_feet
    t = gt_feet.t
    truth = evaluate_truth(make_surface(sim["scenario"]), SimConfig().gait, t)
    stance = truth.in_contact
    r_surf = np.einsum("nji,nfj->nfi", truth.surface.R, gt_feet.p_world_sole - truth.surface.p[:, None])
    assert np.abs(r_surf[..., 2][stance]).max() < 1e-6
    # in belt coordinates (surface coords minus belt drift) a stance sole does not move
    u = np.asarray(sim["belt_velocity_surface"])
    belt = r_surf - u[None, None, :] * t[:, None, None]
    for f in range(2):
        st = stance[:, f]
        edges = np.flatnonzero(np.diff(st.astype(int)) != 0)
        segments = np.split(np.arange(len(t)), edges + 1)
        moved = [np.ptp(belt[seg, f, :2], axis=0).max() for seg in segments if st[seg[0]] and len(seg) > 1]
        assert len(moved) > 20 and max(moved) < 1e-9
    # the log's surface.csv agrees with the analytic surface (noise-free log)
    R_csv, p_csv = _surface_at(clean_log, t[10:-10])
    assert np.abs(R_csv - truth.surface.R[10:-10]).max() < 1e-4
    # swing soles leave the surface
    assert r_surf[..., 2][~stance].max() > 0.04


def test_contact_point_velocity_is_the_surface_point_velocity(clean_log):
    """foot_velocity.csv (noise free) equals the finite-difference velocity of a stance sole in world."""
    sim = clean_log.metadata.extra["simulation"]
    surface, gait = make_surface(sim["scenario"]), SimConfig().gait
    fv = clean_log.foot_velocity
    h = 1e-5
    tp, tm = evaluate_truth(surface, gait, fv.t + h), evaluate_truth(surface, gait, fv.t - h)

    def world(tr):
        return tr.surface.p[:, None] + np.einsum("nij,nfj->nfi", tr.surface.R, tr.soles_surface)

    v_fd = (world(tp) - world(tm)) / (2 * h)
    stance = tp.in_contact & tm.in_contact
    assert stance.sum() > 500
    np.testing.assert_allclose(fv.v_world[stance], v_fd[stance], atol=1e-6)
    # the surface moves: the contact point is not stationary
    assert np.linalg.norm(fv.v_world[stance], axis=1).max() > 0.1


def test_surface_twist_matches_finite_differences():
    for name in ("rocking-treadmill", "ship", "flat"):
        motion = make_surface(name).motion
        t = np.linspace(0.1, 29.9, 200)
        h = 1e-5
        s, sp, sm = motion.state(t), motion.state(t + h), motion.state(t - h)
        np.testing.assert_allclose(s.v, (sp.p - sm.p) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(s.a, (sp.v - sm.v) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(s.alpha, (sp.w - sm.w) / (2 * h), atol=1e-7)
        Rdot = (sp.R - sm.R) / (2 * h)
        W = Rdot @ np.swapaxes(s.R, 1, 2)   # = w^
        np.testing.assert_allclose(np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], 1), s.w, atol=1e-8)


def test_rocking_treadmill_pitch_is_the_seeds():
    t = np.linspace(0, 4, 101)
    R = make_surface("rocking-treadmill").motion.state(t).R
    pitch = np.arctan2(R[:, 0, 2], R[:, 0, 0])
    np.testing.assert_allclose(pitch, np.deg2rad(3.0) * np.sin(1.5 * np.pi * t), atol=1e-12)


def test_seeded_and_reproducible_and_noisy():
    cfg = SimConfig(duration_s=2.0, seed=5)
    a, _ = simulate(cfg)
    b, _ = simulate(cfg)
    c, _ = simulate(replace(cfg, seed=6))
    np.testing.assert_array_equal(a.imu.gyro_base, b.imu.gyro_base)
    np.testing.assert_array_equal(a.joints.q, b.joints.q)
    assert np.abs(a.imu.gyro_base - c.imu.gyro_base).max() > 1e-3
    # gyro noise has the stated per-sample std: density * sqrt(rate)
    clean, _ = simulate(replace(cfg, sensors=NOISE_FREE))
    std = np.std(a.imu.gyro_base - clean.imu.gyro_base)
    assert abs(std / (0.002 * np.sqrt(500)) - 1) < 0.05


def test_contact_delay_and_bias_options():
    sens = replace(SensorConfig(), contact_delay_s=0.02, gyro_bias=1e-4, accel_bias=1e-3,
                   initial_gyro_bias=0.01, initial_accel_bias=0.1)
    log, extra = simulate(SimConfig(duration_s=3.0, seed=2, sensors=sens))
    truth = SimConfig().gait.in_contact(log.contacts.t)
    delayed = SimConfig().gait.in_contact(np.maximum(log.contacts.t - 0.02, 0))
    np.testing.assert_array_equal(log.contacts.in_contact, delayed)
    assert (log.contacts.in_contact != truth).any()
    assert "groundtruth_bias.csv" in extra and log.metadata.noise["gyro_bias"] == 1e-4


@pytest.mark.parametrize("name", ["platform", "deck", "ship", "rocking-treadmill"])
def test_surface_twist_and_acceleration_are_the_poses_derivatives(name):
    """Every scenario's surface motion: world velocity and acceleration of the origin and the angular
    velocity and acceleration against central differences of its pose (the platform and the deck
    rotate about a point away from the walk)."""
    from drs_smoother.lie import so3_log
    motion = make_surface(name).motion
    t = np.linspace(0.3, 29.7, 41)
    h = 1e-4
    s, sp, sm = motion.state(t), motion.state(t + h), motion.state(t - h)
    np.testing.assert_allclose(s.v, (sp.p - sm.p) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(s.a, (sp.p - 2 * s.p + sm.p) / h ** 2, atol=2e-4)
    w_num = np.stack([so3_log(a @ b.T) for a, b in zip(sp.R, sm.R)]) / (2 * h)
    np.testing.assert_allclose(s.w, w_num, atol=1e-7)
    np.testing.assert_allclose(s.alpha, (sp.w - sm.w) / (2 * h), atol=1e-6)


def test_platform_and_deck_walks_are_far_from_the_rotation_centre():
    """Where the walk is: the platform's origin 4.1 m from its pivot, the deck's 18.4 m; the deck's
    surface origin accelerates by the roll about a far centre (about |omega'| r)."""
    for name, dist in (("platform", 4.12), ("deck", 18.44)):
        motion = make_surface(name).motion
        assert abs(np.linalg.norm(motion.offset) - dist) < 0.01
        s = motion.state(np.linspace(0, 30, 3001))
        pivot = s.p - np.einsum("nij,j->ni", s.R, np.asarray(motion.offset))
        assert np.allclose(pivot[:, :2], 0.0, atol=1e-12)              # the pivot only heaves
    deck = make_surface("deck").motion.state(np.linspace(0, 30, 3001))
    assert 0.5 < np.abs(deck.a).max() < 3.0


def test_foot_imus_integrate_to_the_feet_of_the_joints():
    """foot_imu.csv (noise-free, on the joints' clock here): each foot IMU strapdown-integrated from its
    true initial state follows that IMU frame's pose from Pinocchio's kinematics of the simulated joints
    and the base's truth (the URDF mount, rotated and offset from the sole), through swing and stance,
    on a tilting platform; in stance its gyro is the surface's angular velocity."""
    from drs_smoother.sim.sensors import FootImuConfig
    from drs_smoother.sim.simulate import FEET, foot_imu_motion
    cfg = SimConfig(scenario="platform", duration_s=6.0, seed=2, sensors=NOISE_FREE,
                    foot_imu=FootImuConfig(rate_hz=500.0, offset_s=SensorConfig().offsets_s[1], gyro=0.0, accel=0.0))
    log, _ = simulate(cfg)
    fi, robot = log.foot_imu, log.robot_model()
    np.testing.assert_allclose(fi.t, log.joints.t, atol=1e-12)
    truth = evaluate_truth(make_surface("platform"), cfg.gait, fi.t)
    motion = foot_imu_motion(make_surface("platform"), cfg.gait, robot, cfg.feet,
                             log.metadata.robot.foot_imus.frames, fi.t)
    for f, foot in enumerate(FEET):
        frame = log.metadata.robot.foot_imus.frames[foot]
        poses = [robot.frame_pose_in_imu(frame, q) for q in log.joints.q]
        R_fk = truth.base.R @ np.stack([R for R, _ in poses])
        p_fk = truth.base.p + np.einsum("nij,nj->ni", truth.base.R, np.stack([p for _, p in poses]))
        P, R_end = _strapdown(fi.t, fi.gyro[:, f], fi.accel[:, f], log.metadata.gravity, R_fk[0], motion[f].v[0],
                              p_fk[0])
        # the strapdown integrator's own error at the swings' jerk discontinuities: about 1.7 mm over
        # 6 s (a wrong mount, frame or gravity sign is centimetres within a second)
        assert np.abs(P - p_fk).max() < 0.005
        early = fi.t < fi.t[0] + 0.3
        assert np.abs(P[early] - p_fk[early]).max() < 1e-4
        assert np.linalg.norm(R_fk[-1].T @ R_end - np.eye(3)) < 1e-6
        stance = truth.in_contact[:, f]
        w_surface_in_imu = np.einsum("nji,nj->ni", R_fk, truth.surface.w)
        assert np.abs(fi.gyro[stance, f] - w_surface_in_imu[stance]).max() < 1e-6


def test_a_slip_slides_the_stance_foot_with_its_flag_up(tmp_path):
    """--slip: the stance foot slides its drawn distance on the surface within the stance (the truth's
    world sole against the same log without slips), the flags and the IMU are the same, the joints absorb
    it, and groundtruth_slips.csv lists every slip."""
    from drs_smoother.sim import SlipConfig, write_simulation
    from drs_smoother.cli import main
    plain = simulate(SimConfig(duration_s=6.0, seed=4))[0]
    log, extra = simulate(SimConfig(duration_s=6.0, seed=4, slips=SlipConfig(count=3, distance_m=(0.04, 0.08))))
    header, t0, rows = extra["groundtruth_slips.csv"]
    assert len(t0) == 3 and header[0] == "foot"
    assert np.array_equal(plain.contacts.in_contact, log.contacts.in_contact)
    assert np.array_equal(plain.imu.accel_base, log.imu.accel_base)
    gt, gp = log.groundtruth_feet, plain.groundtruth_feet
    s = plain.surface
    for start, (foot, end, dist, ux, uy) in zip(t0, rows):
        i = np.searchsorted(gt.t, end + 0.01)
        moved = gt.p_world_sole[i, int(foot)] - gp.p_world_sole[i, int(foot)]
        R_s = quat_wxyz_to_rotation(s.quat_world_surface_wxyz[np.searchsorted(s.t, gt.t[i])])
        np.testing.assert_allclose(moved, R_s @ (dist * np.array([ux, uy, 0.0])), atol=2e-3)
        j = np.searchsorted(log.contacts.t, 0.5 * (start + end))
        assert log.contacts.in_contact[j, int(foot)]                     # the flag says: still
    assert not np.allclose(plain.joints.q, log.joints.q)
    assert main(["simulate", str(tmp_path / "s"), "--duration", "6", "--slip", "2", "--slip-distance", "2,15"]) == 0
    assert (tmp_path / "s" / "groundtruth_slips.csv").read_text().startswith("t,foot,t_end,distance_m")


def test_false_contacts_lie_only_where_their_truth_says():
    """--false-contacts SHARE: the flags differ from the gait's contact state exactly inside the listed
    bursts (raised in a swing, dropped in a stance), about SHARE of the swing time raised."""
    from drs_smoother.sim import FalseContactConfig
    log, extra = simulate(SimConfig(duration_s=10.0, seed=2, false_contacts=FalseContactConfig(share=0.05)))
    header, t0, rows = extra["groundtruth_false_contacts.csv"]
    events = np.column_stack([t0, rows])
    c = log.contacts
    truth = SimConfig().gait.in_contact(c.t)
    inside = np.zeros_like(truth)
    for start, end, foot, raised in events:
        w = (c.t >= start) & (c.t < end)
        inside[w, int(foot)] = True
        assert (c.in_contact[w, int(foot)] == bool(raised)).all() and (truth[w, int(foot)] != bool(raised)).all()
    assert np.array_equal(c.in_contact[~inside], truth[~inside])
    swing = ~truth
    raised_share = (c.in_contact & swing).sum() / swing.sum()
    assert 0.03 < raised_share < 0.07, raised_share
