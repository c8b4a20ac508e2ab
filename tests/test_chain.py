"""The compiled kinematics (chain.py, through RobotModel) against Pinocchio's own frame Jacobians, on
random trees: unaligned revolute axes, prismatic joints, an IMU mounted behind a joint, three feet."""
import numpy as np
import pinocchio as pin
import pytest

from drs_smoother.robot import RobotModel

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _random_urdf(rng, path):
    """A base with three legs of 3-4 joints each (random origins, axes and types), the IMU on the first
    leg's first link (so it moves with q), a sole frame at each leg's end."""
    def origin():
        xyz = " ".join(f"{v:.6f}" for v in rng.uniform(-0.3, 0.3, 3))
        rpy = " ".join(f"{v:.6f}" for v in rng.uniform(-1.0, 1.0, 3))
        return f'<origin xyz="{xyz}" rpy="{rpy}"/>'

    links, joints = ['<link name="base"/>'], []
    for leg in range(3):
        parent = "base"
        for k in range(3 + leg % 2):
            name = f"l{leg}j{k}"
            kind = "prismatic" if (leg, k) == (1, 2) else "revolute"
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            links.append(f'<link name="{name}_link"/>')
            joints.append(f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{name}_link"/>'
                          f'{origin()}<axis xyz="{axis[0]:.6f} {axis[1]:.6f} {axis[2]:.6f}"/>'
                          f'<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>')
            parent = f"{name}_link"
        links.append(f'<link name="sole{leg}"/>')
        joints.append(f'<joint name="sole{leg}_fixed" type="fixed"><parent link="{parent}"/><child link="sole{leg}"/>'
                      f'{origin()}</joint>')
    links.append('<link name="imu"/>')
    joints.append(f'<joint name="imu_fixed" type="fixed"><parent link="l0j0_link"/><child link="imu"/>{origin()}</joint>')
    path.write_text('<robot name="random">' + "".join(links + joints) + "</robot>")
    return path


def _pinocchio_reference(robot, q):
    """The sole kinematics computed with Pinocchio's frame placements and LOCAL_WORLD_ALIGNED Jacobians."""
    m, d = robot.model, robot.data
    pin.computeJointJacobians(m, d, q)
    pin.updateFramePlacements(m, d)
    i = m.getFrameId(robot.imu_frame)
    Ri, pi = d.oMf[i].rotation, d.oMf[i].translation
    Ji = pin.getFrameJacobian(m, d, i, LWA)
    out = []
    for frame in robot.sole_frames:
        s = m.getFrameId(frame)
        Rs, ps = d.oMf[s].rotation, d.oMf[s].translation
        Js = pin.getFrameJacobian(m, d, s, LWA)
        Jp = Ri.T @ (Js[:3] - Ji[:3] + pin.skew(ps - pi) @ Ji[3:])
        out.append((Ri.T @ (ps - pi), Ri.T @ Rs, Jp, Ri.T @ (Js[3:] - Ji[3:])))
    return out


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_compiled_kinematics_equal_pinocchio(tmp_path, seed):
    rng = np.random.default_rng(seed)
    robot = RobotModel(_random_urdf(rng, tmp_path / "random.urdf"), "imu", {f"f{k}": f"sole{k}" for k in range(3)})
    Q = rng.uniform(-2.0, 2.0, (6, robot.nq))
    p, R, Jp, Jr = robot.sole_kinematics_batch(Q)
    for n, q in enumerate(Q):
        for f, (p_ref, R_ref, Jp_ref, Jr_ref) in enumerate(_pinocchio_reference(robot, q)):
            np.testing.assert_allclose(p[n, f], p_ref, atol=1e-12)
            np.testing.assert_allclose(R[n, f], R_ref, atol=1e-12)
            np.testing.assert_allclose(Jp[n, f], Jp_ref, atol=1e-12)
            np.testing.assert_allclose(Jr[n, f], Jr_ref, atol=1e-12)
    # the IMU moves with the first leg's first joint: its column is not zero for that leg's sole
    assert np.abs(Jp[:, 1, :, 0]).max() > 1e-3


def test_wrong_joint_count_is_named(tmp_path):
    robot = RobotModel(_random_urdf(np.random.default_rng(4), tmp_path / "r.urdf"), "imu", {"a": "sole0"})
    with pytest.raises(Exception, match="expected joint vectors of"):
        robot.sole_kinematics_batch(np.zeros((2, robot.nq + 1)))


def test_measurements_are_the_kinematics_with_encoder_covariances(tmp_path):
    rng = np.random.default_rng(7)
    robot = RobotModel(_random_urdf(rng, tmp_path / "r.urdf"), "imu", {f"f{k}": f"sole{k}" for k in range(3)})
    Q = rng.uniform(-2.0, 2.0, (5, robot.nq))
    p, R, Jp, Jr = robot.sole_kinematics_batch(Q)
    p2, n2, cov_p, cov_r, Jp2, R2 = robot.sole_measurements_batch(Q, 0.01)
    np.testing.assert_array_equal(R2, R)
    np.testing.assert_array_equal(p2, p)
    np.testing.assert_array_equal(n2, R[..., 2])
    np.testing.assert_array_equal(Jp2, Jp)
    np.testing.assert_allclose(cov_p, 1e-4 * Jp @ np.swapaxes(Jp, -1, -2), rtol=1e-13, atol=1e-18)
    np.testing.assert_allclose(cov_r, 1e-4 * Jr @ np.swapaxes(Jr, -1, -2), rtol=1e-13, atol=1e-18)


def test_measurements_into_given_rows_are_the_batchs(tmp_path):
    """chain.sole_measurements_into (the streaming filter's: a batch of readings into its buffers' rows) writes
    rows row0 .. row0 + N exactly as sole_measurements_batch returns them, and nothing else."""
    from drs_smoother.chain import sole_measurements_into
    rng = np.random.default_rng(8)
    robot = RobotModel(_random_urdf(rng, tmp_path / "r.urdf"), "imu", {f"f{k}": f"sole{k}" for k in range(2)})
    Q = rng.uniform(-2.0, 2.0, (3, robot.nq))
    ref = robot.sole_measurements_batch(Q, 0.02)
    out = tuple(np.full((7,) + a.shape[1:], -7.0) for a in ref)
    sole_measurements_into(Q, *robot.chain_arrays(), 0.02 ** 2, 2, *out)
    for a, b in zip(out, ref):
        np.testing.assert_array_equal(a[2:5], b)
        assert (a[:2] == -7.0).all() and (a[5:] == -7.0).all()
