"""`drs-smoother import rosbag`: bags the tests write themselves with rosbags (ROS 1 .bag, ROS 2 sqlite3 and mcap)."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from drs_smoother.cli import main
from drs_smoother.inekf import run_filter
from drs_smoother.lie import quat_wxyz_to_rotation
from drs_smoother.logs import read_log
from drs_smoother.sim import SimConfig, simulate

T0_NS = 1_700_000_000 * 10 ** 9 + 123_456_789      # an epoch-like start, as on a real robot
TOPICS = {"imu": "/imu/data", "joints": "/joint_states", "contacts": "/contacts", "groundtruth": "/mocap/pose",
          "surface": "/treadmill/odom"}


@pytest.fixture(scope="module")
def sim():
    return simulate(SimConfig(duration_s=2.0, seed=3))[0]


def _ns(t):
    return T0_NS + int(round(float(t) * 1e9))


def _messages(ts, log, ros1: bool, skip=(), imu_stamps=None, contact_len=None, drop_joint=None):
    """(topic, msgtype, [(stamp_ns, msg)]) of a simulated walking log."""
    ty = ts.types
    Time, Vector3, Quaternion = ty["builtin_interfaces/msg/Time"], ty["geometry_msgs/msg/Vector3"], ty["geometry_msgs/msg/Quaternion"]
    Point, Pose = ty["geometry_msgs/msg/Point"], ty["geometry_msgs/msg/Pose"]

    def header(ns, frame="world"):
        stamp = Time(sec=ns // 10 ** 9, nanosec=ns % 10 ** 9)
        return ty["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame) if ros1 else \
            ty["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def v3(x):
        return Vector3(x=float(x[0]), y=float(x[1]), z=float(x[2]))

    def pose(p, q):
        return Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                    orientation=Quaternion(w=float(q[0]), x=float(q[1]), y=float(q[2]), z=float(q[3])))

    out = []
    z9 = np.zeros(9)
    stamps = imu_stamps if imu_stamps is not None else [_ns(t) for t in log.imu.t]
    # received in time order; the header stamps may say otherwise (imu_stamps)
    imu = [(_ns(t), ty["sensor_msgs/msg/Imu"](header=header(s, "imu"), orientation=Quaternion(x=0, y=0, z=0, w=1),
                                               orientation_covariance=z9, angular_velocity=v3(g),
                                               angular_velocity_covariance=z9, linear_acceleration=v3(a),
                                               linear_acceleration_covariance=z9))
           for t, s, g, a in zip(log.imu.t, stamps, log.imu.gyro_base, log.imu.accel_base)]
    out.append(("imu", "sensor_msgs/msg/Imu", imu))
    names = list(log.joints.names)[::-1] + ["head_pan"]           # another order, and a joint not in the URDF
    if drop_joint:
        names.remove(drop_joint)
    q_of = dict(zip(log.joints.names, log.joints.q.T))
    js = []
    for k, t in enumerate(log.joints.t):
        pos = np.array([q_of[n][k] if n in q_of else 0.3 for n in names])
        js.append((_ns(t), ty["sensor_msgs/msg/JointState"](header=header(_ns(t)), name=names, position=pos,
                                                            velocity=np.zeros(0), effort=np.zeros(0))))
    out.append(("joints", "sensor_msgs/msg/JointState", js))
    layout = ty["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    flags = log.contacts.in_contact.astype(np.uint8)
    if contact_len is not None:
        flags = np.zeros((len(flags), contact_len), np.uint8)
    out.append(("contacts", "std_msgs/msg/UInt8MultiArray",
                [(_ns(t), ty["std_msgs/msg/UInt8MultiArray"](layout=layout, data=f)) for t, f in zip(log.contacts.t, flags)]))
    gt = log.groundtruth
    out.append(("groundtruth", "geometry_msgs/msg/PoseStamped",
                [(_ns(t), ty["geometry_msgs/msg/PoseStamped"](header=header(_ns(t)), pose=pose(p, q)))
                 for t, p, q in zip(gt.t, gt.p_world_base, gt.quat_world_base_wxyz)]))
    sf = log.surface
    odo = []
    for t, p, q, v, w in zip(sf.t, sf.p_world_surface, sf.quat_world_surface_wxyz, sf.v_world_surface, sf.w_world_surface):
        R = quat_wxyz_to_rotation(q)       # nav_msgs/Odometry: twist in the child frame
        twist = ty["geometry_msgs/msg/TwistWithCovariance"](
            twist=ty["geometry_msgs/msg/Twist"](linear=v3(R.T @ v), angular=v3(R.T @ w)), covariance=np.zeros(36))
        odo.append((_ns(t), ty["nav_msgs/msg/Odometry"](
            header=header(_ns(t)), child_frame_id="treadmill",
            pose=ty["geometry_msgs/msg/PoseWithCovariance"](pose=pose(p, q), covariance=np.zeros(36)), twist=twist)))
    out.append(("surface", "nav_msgs/msg/Odometry", odo))
    return [(TOPICS[k], typ, msgs) for k, typ, msgs in out if k not in skip]


def write_bag(path: Path, log, kind: str, **kw) -> Path:
    """A bag of the simulated log: kind 'ros1' (.bag), 'sqlite3' or 'mcap' (ROS 2 folders)."""
    from rosbags.typesys import Stores, get_typestore
    if kind == "ros1":
        from rosbags.rosbag1 import Writer
        ts = get_typestore(Stores.ROS1_NOETIC)
        writer, ser = Writer(path), ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        ts = get_typestore(Stores.ROS2_HUMBLE)
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer, ser = Writer(path, version=9, storage_plugin=plugin), ts.serialize_cdr
    empty = kw.pop("empty_topic", None)
    with writer:
        for topic, typ, msgs in _messages(ts, log, kind == "ros1", **kw):
            conn = writer.add_connection(topic, typ, typestore=ts)
            for stamp, msg in msgs:
                writer.write(conn, stamp, ser(msg, typ))
        if empty:
            writer.add_connection(empty, "geometry_msgs/msg/PoseStamped", typestore=ts)
    return path


def _flags(urdf):
    return ["--imu", TOPICS["imu"], "--joints", TOPICS["joints"], "--contacts", TOPICS["contacts"],
            "--groundtruth", TOPICS["groundtruth"], "--surface", TOPICS["surface"], "--urdf", str(urdf),
            "--imu-frame", "imu", "--feet", "left=left_sole,right=right_sole"]


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_bag_round_trip_gives_the_same_log_and_the_same_estimates(tmp_path, sim, kind, capsys):
    bag = write_bag(tmp_path / ("b.bag" if kind == "ros1" else "b"), sim, kind)
    noise = ",".join(f"{k}={v!r}" for k, v in sim.metadata.noise.items())
    belt = ",".join(repr(float(u)) for u in sim.metadata.extra["belt_velocity_surface"])
    assert main(["import", "rosbag", str(bag), str(tmp_path / "log"), *_flags(sim.metadata.robot.urdf),
                 "--noise", noise, f"--belt-velocity={belt}"]) == 0
    err = capsys.readouterr().err
    assert "1 joints not in the URDF ignored (head_pan)" in err and "central differences" in err
    log = read_log(tmp_path / "log")
    shift = min(_ns(t[0]) for t in (sim.imu.t, sim.joints.t, sim.contacts.t, sim.groundtruth.t, sim.surface.t)) - T0_NS
    np.testing.assert_allclose(log.imu.t + shift * 1e-9, sim.imu.t, atol=2e-9)
    np.testing.assert_array_equal(log.imu.gyro_base, sim.imu.gyro_base)
    np.testing.assert_array_equal(log.joints.q, sim.joints.q)                 # by name, URDF order
    np.testing.assert_array_equal(log.contacts.in_contact, sim.contacts.in_contact)
    np.testing.assert_allclose(log.surface.v_world_surface, sim.surface.v_world_surface, atol=1e-12)
    np.testing.assert_allclose(log.surface.w_world_surface, sim.surface.w_world_surface, atol=1e-12)
    np.testing.assert_allclose(log.groundtruth.p_world_base, sim.groundtruth.p_world_base)
    # PoseStamped velocities are central differences of 500 Hz poses
    assert np.max(np.abs(log.groundtruth.v_world_base[1:-1] - sim.groundtruth.v_world_base[1:-1])) < 2e-3
    # the estimators see the same data (the bag has no foot_velocity.csv: v~d from the surface twist)
    a = run_filter(log.without_groundtruth())
    b = run_filter(replace(sim.without_groundtruth(), foot_velocity=None))
    np.testing.assert_allclose(a.p, b.p, atol=1e-6)
    np.testing.assert_allclose(a.t + shift * 1e-9, b.t, atol=2e-9)


def test_yaml_mapping_and_flag_override(tmp_path, sim):
    bag = write_bag(tmp_path / "b.bag", sim, "ros1")
    (tmp_path / "map.yaml").write_text(
        "imu: /wrong\njoints: /joint_states\ncontacts: /contacts\nurdf: {}\nimu_frame: imu\n"
        "feet: {{left: left_sole, right: right_sole}}\nnoise: {{gyro: 0.003}}\n".format(sim.metadata.robot.urdf))
    assert main(["import", "rosbag", str(bag), str(tmp_path / "log"), "--topics", str(tmp_path / "map.yaml"),
                 "--imu", "/imu/data"]) == 0
    log = read_log(tmp_path / "log")
    assert log.groundtruth is None and log.metadata.noise == {"gyro": 0.003}
    assert len(log.surface.t) == 2                                           # static floor


def _err(capsys):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


@pytest.mark.parametrize("case, message", [
    ("missing topic", "topic '/treadmill/odom' (surface) not found"),
    ("wrong type", "topic '/joint_states' (imu) has type sensor_msgs/msg/JointState, expected sensor_msgs/Imu"),
    ("empty topic", "topic '/empty' (groundtruth) has no messages"),
    ("stamps", "topic '/imu/data': message 3 has stamp 1700000000.123456789 s, not after the previous "
               "1700000000.125456789 s"),
    ("contact length", "topic '/contacts': message 1 has 3 values, expected one per foot (left, right)"),
    ("joint missing", "no position for URDF joint 'left_knee'"),
])
def test_malformed_bags_give_one_line_errors(tmp_path, sim, capsys, case, message):
    flags = _flags(sim.metadata.robot.urdf)
    kw = {}
    if case == "missing topic":
        kw["skip"] = ("surface",)
    elif case == "wrong type":
        flags[flags.index("--imu") + 1] = TOPICS["joints"]
    elif case == "empty topic":
        kw["empty_topic"] = "/empty"
        flags[flags.index("--groundtruth") + 1] = "/empty"
    elif case == "stamps":
        stamps = [_ns(t) for t in sim.imu.t]
        stamps[2] = stamps[0]
        kw["imu_stamps"] = stamps
    elif case == "contact length":
        kw["contact_len"] = 3
    elif case == "joint missing":
        kw["drop_joint"] = "left_knee"
    bag = write_bag(tmp_path / "b.bag", sim, "ros1", **kw)
    assert main(["import", "rosbag", str(bag), str(tmp_path / "log"), *flags]) == 1
    assert message in _err(capsys)


@pytest.mark.parametrize("content", [b"", b"#ROSBAG V2.0\n garbage"])
def test_unreadable_bag_files(tmp_path, sim, capsys, content):
    (tmp_path / "x.bag").write_bytes(content)
    assert main(["import", "rosbag", str(tmp_path / "x.bag"), str(tmp_path / "log"), *_flags(sim.metadata.robot.urdf)]) == 1
    assert "x.bag: not a readable ROS bag" in _err(capsys)


def test_missing_required_mapping(tmp_path, capsys):
    assert main(["import", "rosbag", str(tmp_path / "x.bag"), str(tmp_path / "log"), "--imu", "/imu"]) == 1
    assert "no 'joints' given" in _err(capsys)


def _wrench_messages(ts, log, ros1: bool):
    """Each foot's WrenchStamped at its own rate (left every contact sample, right every other): the standing
    weight of 300 N shared by the feet in contact, force.z in the sole frame."""
    ty = ts.types
    Time, Vector3 = ty["builtin_interfaces/msg/Time"], ty["geometry_msgs/msg/Vector3"]
    down = log.contacts.in_contact
    share = np.where(down, 300.0 / np.maximum(down.sum(axis=1, keepdims=True), 1), 0.0)
    out = []
    for f, (name, step) in enumerate((("left", 1), ("right", 2))):
        msgs = []
        for t, fz in zip(log.contacts.t[::step], share[::step, f]):
            ns = _ns(t) + 1000 * f                      # the feet's stamps differ
            stamp = Time(sec=ns // 10 ** 9, nanosec=ns % 10 ** 9)
            header = ty["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=f"{name}_sole") if ros1 else \
                ty["std_msgs/msg/Header"](stamp=stamp, frame_id=f"{name}_sole")
            wrench = ty["geometry_msgs/msg/Wrench"](force=Vector3(x=0.1 * f, y=-2.0, z=float(fz)),
                                                    torque=Vector3(x=0.5, y=float(f), z=-0.25))
            msgs.append((ns, ty["geometry_msgs/msg/WrenchStamped"](header=header, wrench=wrench)))
        out.append((f"/{name}_foot/wrench", msgs))
    return out


def test_wrench_topics_give_foot_forces_and_the_flags_without_a_contacts_topic(tmp_path, sim, capsys):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_HUMBLE)
    bag = tmp_path / "b"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic, typ, msgs in _messages(ts, sim, False, skip=("contacts",)):
            conn = writer.add_connection(topic, typ, typestore=ts)
            for stamp, msg in msgs:
                writer.write(conn, stamp, ts.serialize_cdr(msg, typ))
        for topic, msgs in _wrench_messages(ts, sim, False):
            conn = writer.add_connection(topic, "geometry_msgs/msg/WrenchStamped", typestore=ts)
            for stamp, msg in msgs:
                writer.write(conn, stamp, ts.serialize_cdr(msg, "geometry_msgs/msg/WrenchStamped"))
    flags = _flags(sim.metadata.robot.urdf)
    i = flags.index("--contacts")
    del flags[i:i + 2]
    assert main(["import", "rosbag", str(bag), str(tmp_path / "log"), *flags,
                 "--wrenches", "right=/right_foot/wrench,left=/left_foot/wrench"]) == 0
    assert "foot_wrench.csv: the 2 wrench topics merged on the union of their stamps" in capsys.readouterr().err
    for name, present in (("foot_wrench.csv", True), ("foot_force.csv", False), ("contacts.csv", False)):
        assert (tmp_path / "log" / name).exists() == present, name
    log = read_log(tmp_path / "log")
    np.testing.assert_array_equal(log.foot_force.force_n, log.foot_wrench.wrench[:, :, 2])   # force z
    np.testing.assert_array_equal(log.foot_wrench.wrench[5, 1, [1, 3, 4, 5]], [-2.0, 0.5, 1.0, -0.25])
    assert log.metadata.foot_names == ("left", "right") and log.contact_trigger.on_n == 135.0   # 0.45 x 300 N
    # the union of the stamps, but the first (left's, before right has any)
    assert len(log.foot_force.t) == len(sim.contacts.t) + len(sim.contacts.t[::2]) - 1
    # the flags from the forces: every transition of the simulator's within the dwell and one sample
    shift = min(_ns(t[0]) for t in (sim.imu.t, sim.joints.t, sim.contacts.t, sim.groundtruth.t, sim.surface.t)) - T0_NS
    for f in range(2):
        ours = log.contacts.t[np.flatnonzero(np.diff(log.contacts.in_contact[:, f].astype(int))) + 1] + shift * 1e-9
        truth = sim.contacts.t[np.flatnonzero(np.diff(sim.contacts.in_contact[:, f].astype(int))) + 1]
        assert len(ours) == len(truth) and np.all(np.abs(ours - truth) <= 0.02), (ours, truth)


def test_wrench_topics_must_name_every_foot(tmp_path, sim, capsys):
    bag = write_bag(tmp_path / "b.bag", sim, "ros1")
    assert main(["import", "rosbag", str(bag), str(tmp_path / "log"), *_flags(sim.metadata.robot.urdf),
                 "--wrenches", "left=/left_foot/wrench"]) == 1
    assert "--wrenches: one topic per foot expected (left, right), got left" in _err(capsys)
