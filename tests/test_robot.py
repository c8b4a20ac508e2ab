"""Kinematics: Pinocchio-based sole poses against an independent URDF chain, Jacobians against finite differences."""
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from drs_smoother.errors import DrsError
from drs_smoother.lie import so3_exp, so3_log
from drs_smoother.robot import RobotModel
from helpers import numerical_jacobian

DATA = Path(__file__).resolve().parents[1] / "data"
FEET = {"left": "left_sole", "right": "right_sole"}
RNG = np.random.default_rng(11)


def _rpy(r, p, y):
    return so3_exp(np.array([0, 0, y])) @ so3_exp(np.array([0, p, 0])) @ so3_exp(np.array([r, 0, 0]))


def _chain_pose(urdf: Path, frame: str, q_by_name: dict):
    """World (root) pose of a link by walking the URDF's joints with plain numpy."""
    root = ET.parse(urdf).getroot()
    by_child = {j.find("child").get("link"): j for j in root.findall("joint")}
    R, p = np.eye(3), np.zeros(3)
    link = frame
    chain = []
    while link in by_child:
        chain.append(by_child[link])
        link = by_child[link].find("parent").get("link")
    for j in reversed(chain):
        o = j.find("origin")
        xyz = np.array([float(v) for v in o.get("xyz").split()])
        rpy = [float(v) for v in o.get("rpy").split()]
        p = p + R @ xyz
        R = R @ _rpy(*rpy)
        if j.get("type") == "revolute":
            axis = np.array([float(v) for v in j.find("axis").get("xyz").split()])
            R = R @ so3_exp(axis * q_by_name[j.get("name")])
    return R, p


@pytest.mark.parametrize("urdf", ["digit_like.urdf", "small_biped.urdf"])
def test_sole_poses_match_an_independent_urdf_chain(urdf):
    robot = RobotModel(DATA / urdf, "imu", FEET)
    for _ in range(5):
        q = RNG.uniform(-0.8, 0.8, robot.nq)
        qn = dict(zip(robot.joint_names, q))
        Ri, pi = _chain_pose(DATA / urdf, "imu", qn)
        p, R = robot.sole_poses(q)
        for k, frame in enumerate(FEET.values()):
            Rs, ps = _chain_pose(DATA / urdf, frame, qn)
            np.testing.assert_allclose(p[k], Ri.T @ (ps - pi), atol=1e-12)
            np.testing.assert_allclose(R[k], Ri.T @ Rs, atol=1e-12)


def test_small_model_has_offset_and_rotated_imu():
    robot = RobotModel(DATA / "small_biped.urdf", "imu", FEET)
    R, p = robot.frame_pose_in_imu("base_link", np.zeros(robot.nq))
    assert np.linalg.norm(p) > 0.05 and np.linalg.norm(so3_log(R)) > 0.3
    # differently sized: the legs are shorter than the Digit-like model's
    big = RobotModel(DATA / "digit_like.urdf", "imu", FEET)
    assert np.linalg.norm(robot.sole_poses(np.zeros(12))[0][0]) < 0.8 * np.linalg.norm(big.sole_poses(np.zeros(12))[0][0])


@pytest.mark.parametrize("urdf", ["digit_like.urdf", "small_biped.urdf"])
def test_sole_jacobians_against_finite_differences(urdf):
    robot = RobotModel(DATA / urdf, "imu", FEET)
    q0 = RNG.uniform(-0.7, 0.7, robot.nq)
    kin = robot.sole_kinematics(q0)
    for k in range(2):
        Jp = numerical_jacobian(lambda q: robot.sole_poses(q)[0][k], q0)
        np.testing.assert_allclose(kin.J_pos[k], Jp, atol=1e-8)
        R0 = kin.R_imu_sole[k]
        # left (IMU-frame) rotation Jacobian: R(q + dq) ~ Exp(J_rot dq) R(q)
        Jr = numerical_jacobian(lambda q: so3_log(robot.sole_poses(q)[1][k] @ R0.T), q0)
        np.testing.assert_allclose(kin.J_rot[k], Jr, atol=1e-8)


def test_inverse_kinematics_reaches_targets_and_reports_unreachable():
    robot = RobotModel(DATA / "digit_like.urdf", "imu", FEET)
    q_true = np.array([0.05, 0.02, -0.5, 0.9, -0.4, -0.02, -0.03, -0.04, -0.3, 0.6, -0.3, 0.04])
    p, R = robot.sole_poses(q_true)
    guess = np.zeros(12)
    guess[[3, 9]] = 0.8
    q = robot.inverse_kinematics(p, R, guess)
    p2, R2 = robot.sole_poses(q)
    assert np.abs(p2 - p).max() < 1e-10 and np.abs(R2 - R).max() < 1e-10
    with pytest.raises(DrsError, match="did not converge"):
        robot.inverse_kinematics(p + np.array([0, 0, -1.0]), R, guess)


def test_missing_frames_and_files_are_named():
    with pytest.raises(DrsError, match="frame 'lfoot' not found"):
        RobotModel(DATA / "digit_like.urdf", "imu", {"left": "lfoot"})
    with pytest.raises(DrsError, match="frame 'imu_link' not found"):
        RobotModel(DATA / "digit_like.urdf", "imu_link", FEET)
    with pytest.raises(DrsError, match="URDF file not found"):
        RobotModel(DATA / "nope.urdf", "imu", FEET)


def test_encoder_covariance_from_jacobian():
    """J S_q J^T predicts the spread of FK under encoder noise (Monte Carlo, seeded)."""
    robot = RobotModel(DATA / "digit_like.urdf", "imu", FEET)
    q0 = np.array([0, 0, -0.4, 0.8, -0.4, 0, 0, 0, -0.4, 0.8, -0.4, 0.0])
    s = 0.0087
    kin = robot.sole_kinematics(q0)
    cov = kin.J_pos[0] @ kin.J_pos[0].T * s * s
    samples = np.array([robot.sole_poses(q0 + RNG.normal(0, s, 12))[0][0] for _ in range(3000)])
    np.testing.assert_allclose(np.cov(samples.T), cov, atol=0.08 * np.abs(cov).max())
