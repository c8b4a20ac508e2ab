"""scripts/flat_foot_points.py: the sole points' kinematics against Pinocchio (a frame added at each point)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pinocchio as pin

from drs_smoother.sim import SimConfig, simulate

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("flat_foot_points", ROOT / "scripts" / "flat_foot_points.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_sole_point_positions_and_jacobians_are_pinocchios():
    """p_q = p_f + bR_f o_q and J_q = J_pos - [bR_f o_q]x J_rot, in the IMU frame, equal Pinocchio's placement and
    LOCAL_WORLD_ALIGNED Jacobian of a frame added at o_q in the sole frame (expressed in the IMU frame as
    robot.py's docstring says); the point log repeats each foot's flags per point."""
    log = simulate(SimConfig(duration_s=0.5, seed=2))[0]
    robot = log.robot_model()
    offsets = np.array([[0.06, 0.03, 0.0], [-0.05, -0.02, 0.01]])
    Q = log.joints.q[::40]
    p, R, Jp, Jr = robot.sole_kinematics_batch(Q)
    pts, n, cov, cov_rot, Jq = _script().sole_point_kinematics(p, R, Jp, Jr, offsets, 0.01)
    spec = log.metadata.robot
    model = pin.buildModelFromUrdf(str(spec.urdf))
    ids = []
    for foot in log.foot_names:
        sole = model.frames[model.getFrameId(spec.feet[foot])]
        for k, o in enumerate(offsets):
            placement = sole.placement * pin.SE3(np.eye(3), o)
            ids.append(model.addFrame(pin.Frame(f"{foot}_pt{k}", sole.parentJoint, sole.parentFrame, placement,
                                                pin.FrameType.OP_FRAME)))
    data = model.createData()
    imu = model.getFrameId(spec.imu_frame)
    for s, q in enumerate(Q):
        pin.computeJointJacobians(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        Mi = data.oMf[imu]
        Ji = pin.getFrameJacobian(model, data, imu, pin.LOCAL_WORLD_ALIGNED)
        for c, fid in enumerate(ids):
            Mf = data.oMf[fid]
            Jf = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            r = Mf.translation - Mi.translation
            p_ref = Mi.rotation.T @ r
            J_ref = Mi.rotation.T @ (Jf[:3] - Ji[:3] + pin.skew(r) @ Ji[3:])
            np.testing.assert_allclose(pts[s, c], p_ref, atol=1e-9)
            np.testing.assert_allclose(Jq[s, c], J_ref, atol=1e-9)
            np.testing.assert_allclose(cov[s, c], 1e-4 * J_ref @ J_ref.T, atol=1e-12)
    plog, kin = _script().point_log(log, offsets, 0.01)
    assert plog.foot_names == tuple(f"{f}{k}" for f in log.foot_names for k in range(2))
    np.testing.assert_array_equal(plog.contacts.in_contact[:, 1], log.contacts.in_contact[:, 0])
    np.testing.assert_array_equal(plog.contacts.in_contact[:, 2], log.contacts.in_contact[:, 1])
    assert kin.p_base_sole.shape == (len(log.joints.t), 4, 3) and plog.foot_velocity is None
