"""ROS bags (ROS 1 `.bag`, ROS 2 bag folders or bare `.db3` / `.mcap` files) -> a walking log, with `rosbags`.

No ROS installation is needed: `rosbags` reads and deserialises the messages.
Topics (flags, or keys of a YAML mapping given with `--topics`; flags win):

| key | message type | written |
|---|---|---|
| `imu` (required) | `sensor_msgs/Imu` | `imu.csv`: angular_velocity, linear_acceleration (IMU frame) |
| `joints` (required) | `sensor_msgs/JointState` | `joints.csv`: position of every URDF joint, by name |
| `contacts` (required without `wrenches`) | `std_msgs/{UInt8,Int8,...,Float64}MultiArray` | `contacts.csv`: one 0/1 per foot, in `feet` order |
| `wrenches` (foot name -> topic) | `geometry_msgs/WrenchStamped` | `foot_wrench.csv`: each foot's force and torque (the message's frame: the sole's, z from the ground into the foot, so force z + pressing: the normal force); without `contacts` the flags are made from it (docs/formats.md) |
| `groundtruth` | `geometry_msgs/PoseStamped` or `nav_msgs/Odometry` | `groundtruth.csv` |
| `surface` | `geometry_msgs/PoseStamped` or `nav_msgs/Odometry` | `surface.csv` (else a static floor) |

Also `belt_velocity` (a treadmill belt's velocity in the surface frame, m/s) and `noise`
(metadata.json's sensor noise), which a bag does not carry.

The robot: `urdf`, `imu_frame` and `feet` (foot name -> URDF sole frame), as in
metadata.json. Times are the messages' header stamps (`stamp: header`, the
default) or the bag's receive times (`stamp: bag`); MultiArray messages have no
header and always use the receive time. All times are shifted by the earliest
one (kept in metadata.json as `source.time_offset_ns`). Odometry twists are in the
child frame (ROS convention) and are rotated into the world; for PoseStamped the
velocities are central differences of the poses (one-sided at the ends), which the
report states. The world frame of ground truth and surface is the poses' parent frame.
The feet's wrench topics are merged on the union of their stamps, each foot's latest wrench held until its
next message (from the first time every foot has one; the report says how many rows that is). Any missing
topic, wrong type, empty topic, non-increasing stamp or malformed
array is a one-line error naming the bag, the topic and the message.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DrsError, LogFormatError
from ..lie import quat_wxyz_to_rotation, so3_log
from ..streams import ContactStream, FootWrenchStream, GroundTruth, ImuStream, JointStream, Metadata, RobotSpec, SurfaceStream, WalkingLog
from ..logs import read_log, write_log
from .common import ImportReport, static_floor

TOPIC_KEYS = ("imu", "joints", "contacts", "groundtruth", "surface")
REQUIRED = ("imu", "joints")          # and contacts or wrenches
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry")
ARRAY_TYPES = tuple(f"std_msgs/msg/{k}MultiArray" for k in
                    ("UInt8", "Int8", "UInt16", "Int16", "UInt32", "Int32", "UInt64", "Int64", "Float32", "Float64",
                     "Byte"))
EXPECTED = {"imu": ("sensor_msgs/msg/Imu",), "joints": ("sensor_msgs/msg/JointState",), "contacts": ARRAY_TYPES,
            "groundtruth": POSE_TYPES, "surface": POSE_TYPES, "wrench": ("geometry_msgs/msg/WrenchStamped",)}


@dataclass
class BagMapping:
    """Which topic carries what, and the robot; see the module docstring."""

    topics: dict           # key -> topic name
    urdf: Path
    imu_frame: str
    feet: dict             # foot name -> URDF frame, in contact-array order
    stamp: str = "header"
    noise: dict | None = None
    belt_velocity: list | None = None   # m/s in the surface frame (metadata belt_velocity_surface)
    wrenches: dict | None = None        # foot name -> geometry_msgs/WrenchStamped topic (foot_wrench.csv)


def load_mapping(path: str | Path | None, overrides: dict) -> BagMapping:
    """The YAML mapping (if any) with flag overrides (None values are ignored)."""
    raw: dict = {}
    if path is not None:
        import yaml
        path = Path(path)
        if not path.is_file():
            raise DrsError(f"--topics: {path}: file not found")
        try:
            raw = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            line = getattr(getattr(exc, "problem_mark", None), "line", None)
            raise DrsError(f"{path}: invalid YAML" + (f" at line {line + 1}" if line is not None else "")) from None
        if not isinstance(raw, dict):
            raise DrsError(f"{path}: the mapping must be a YAML dictionary")
        unknown = set(raw) - set(TOPIC_KEYS) - {"urdf", "imu_frame", "feet", "stamp", "noise", "belt_velocity",
                                                "wrenches"}
        if unknown:
            raise DrsError(f"{path}: unknown key '{sorted(unknown)[0]}'")
    raw.update({k: v for k, v in overrides.items() if v is not None})
    base = Path(path).parent if path is not None else Path(".")
    for key in REQUIRED + ("urdf", "imu_frame", "feet"):
        if not raw.get(key):
            raise DrsError(f"rosbag import: no '{key}' given (flag --{key.replace('_', '-')} or the --topics YAML)")
    wrenches = _name_map(raw.get("wrenches"), "--wrenches", "NAME=TOPIC") if raw.get("wrenches") else None
    if not raw.get("contacts") and not wrenches:
        raise DrsError("rosbag import: no 'contacts' given (flag --contacts, --wrenches for foot forces, or the "
                       "--topics YAML)")
    feet = _name_map(raw["feet"], "--feet", "NAME=FRAME")
    if wrenches is not None and set(wrenches) != set(feet):
        raise DrsError(f"--wrenches: one topic per foot expected ({', '.join(feet)}), got {', '.join(wrenches)}")
    stamp = raw.get("stamp", "header")
    if stamp not in ("header", "bag"):
        raise DrsError(f"--stamp: 'header' or 'bag', got '{stamp}'")
    urdf = Path(raw["urdf"])
    if not urdf.is_absolute() and path is not None and "urdf" not in overrides:
        urdf = base / urdf
    belt = raw.get("belt_velocity")
    if isinstance(belt, str):
        try:
            belt = [float(x) for x in belt.split(",")]
        except ValueError:
            raise DrsError(f"--belt-velocity: expected VX,VY,VZ, got '{belt}'") from None
    if belt is not None and (not isinstance(belt, list) or len(belt) != 3):
        raise DrsError("belt_velocity: expected 3 numbers (m/s, surface frame)")
    return BagMapping({k: raw[k] for k in TOPIC_KEYS if raw.get(k)}, urdf, str(raw["imu_frame"]),
                      {str(k): str(v) for k, v in feet.items()}, stamp, raw.get("noise"),
                      None if belt is None else [float(x) for x in belt],
                      None if wrenches is None else {name: wrenches[name] for name in feet})


def _name_map(value, flag: str, form: str) -> dict:
    """NAME=VALUE,... (a flag) or a YAML dictionary as {name: value}, in the given order; a name twice is an error."""
    if isinstance(value, str):
        items = [item.split("=", 1) for item in value.split(",") if "=" in item]
        names = [name for name, _ in items]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise DrsError(f"{flag}: foot {twice[0]} given twice in '{value}' (one {form} per foot"
                           + (", in the contact array's order)" if flag == "--feet" else ")"))
        value = dict(items)
    if not isinstance(value, dict) or not value:
        raise DrsError(f"{flag}: expected {form}[,{form}...]")
    return {str(k): str(v) for k, v in value.items()}


def _open(bag: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    if not bag.exists():
        raise DrsError(f"{bag}: bag not found")
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:        # rosbags raises several types for unreadable files
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DrsError(f"{bag}: not a readable ROS bag ({msg})") from None
    return reader


def _stamp_ns(msg, t_bag: int, mode: str) -> int:
    if mode == "header" and hasattr(msg, "header"):
        return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    return int(t_bag)


def _messages(reader, bag: Path, key: str, topic: str, stamp: str) -> tuple[np.ndarray, list, str]:
    """(stamps ns, messages, msgtype) of one topic, checked: present, expected type, not empty, increasing."""
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        names = sorted({c.topic for c in reader.connections})
        raise DrsError(f"{bag}: topic '{topic}' ({key}) not found (topics: {', '.join(names) or 'none'})")
    types = {c.msgtype for c in conns}
    if len(types) > 1 or next(iter(types)) not in EXPECTED[key]:
        raise DrsError(f"{bag}: topic '{topic}' ({key}) has type {', '.join(sorted(types))}, expected "
                       f"{' or '.join(t.replace('/msg/', '/') for t in EXPECTED[key][:2])}"
                       + (" (or another MultiArray)" if key == "contacts" else ""))
    msgtype = next(iter(types))
    stamps, msgs = [], []
    try:
        for conn, t_bag, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamps.append(_stamp_ns(msg, t_bag, stamp))
            msgs.append(msg)
    except DrsError:
        raise
    except Exception as exc:
        raise DrsError(f"{bag}: topic '{topic}': message {len(msgs) + 1} cannot be read ({exc})") from None
    if not msgs:
        raise DrsError(f"{bag}: topic '{topic}' ({key}) has no messages")
    s = np.asarray(stamps, dtype=np.int64)
    bad = np.flatnonzero(np.diff(s) <= 0)
    if len(bad):
        k = bad[0] + 1
        raise DrsError(f"{bag}: topic '{topic}': message {k + 1} has stamp {_sec(s[k])} s, not after the "
                       f"previous {_sec(s[k - 1])} s (messages are never reordered; try --stamp bag)")
    return s, msgs, msgtype


def _sec(ns: int) -> str:
    """Nanoseconds as exact decimal seconds."""
    return f"{int(ns) // 10 ** 9}.{int(ns) % 10 ** 9:09d}"


def _vec(v) -> list[float]:
    return [float(v.x), float(v.y), float(v.z)]


def _quat(q) -> list[float]:
    return [float(q.w), float(q.x), float(q.y), float(q.z)]


def _pose_stream(t: np.ndarray, msgs: list, msgtype: str, bag: Path, topic: str, report: ImportReport):
    """(p, q_wxyz, v_world, w_world) of PoseStamped / Odometry messages."""
    pose = [m.pose if msgtype.endswith("PoseStamped") else m.pose.pose for m in msgs]
    p = np.array([_vec(x.position) for x in pose])
    q = np.array([_quat(x.orientation) for x in pose])
    n = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(n - 1) > 1e-3)
    if len(bad):
        raise DrsError(f"{bag}: topic '{topic}': message {bad[0] + 1}: orientation quaternion norm "
                       f"{n[bad[0]]:.6f} is not 1")
    q = q / n[:, None]
    R = quat_wxyz_to_rotation(q)
    if msgtype.endswith("Odometry"):
        v = np.einsum("nij,nj->ni", R, np.array([_vec(m.twist.twist.linear) for m in msgs]))
        w = np.einsum("nij,nj->ni", R, np.array([_vec(m.twist.twist.angular) for m in msgs]))
        return p, q, v, w
    if len(t) < 2:
        raise DrsError(f"{bag}: topic '{topic}': one PoseStamped message; velocities need at least two")
    v = np.gradient(p, t, axis=0)
    # angular velocity (world) from the relative rotations of neighbouring samples
    i0 = np.r_[0, np.arange(len(t) - 2), len(t) - 2]
    i1 = np.r_[1, np.arange(2, len(t)), len(t) - 1]
    rel = so3_log(R[i1] @ np.swapaxes(R[i0], -1, -2))
    w = rel / (t[i1] - t[i0])[:, None]
    report.notes.append(f"{topic}: velocities are central differences of the PoseStamped poses")
    return p, q, v, w


def import_rosbag(bag: str | Path, out: str | Path, mapping: BagMapping) -> ImportReport:
    """Convert a ROS bag into the walking log `out` (validated by reading it back)."""
    from ..robot import RobotModel
    bag, out = Path(bag), Path(out)
    if not mapping.urdf.is_file():
        raise DrsError(f"--urdf: {mapping.urdf}: file not found")
    robot = RobotModel(mapping.urdf, mapping.imu_frame, mapping.feet)
    names = list(mapping.feet)
    report = ImportReport(out)
    reader = _open(bag)
    try:
        data = {k: _messages(reader, bag, k, topic, mapping.stamp) for k, topic in mapping.topics.items()}
        wrench = {name: _messages(reader, bag, "wrench", topic, mapping.stamp)
                  for name, topic in (mapping.wrenches or {}).items()}
    finally:
        reader.close()
    t0 = min(int(s[0]) for s, _, _ in [*data.values(), *wrench.values()])
    sec = {k: (s - t0).astype(float) * 1e-9 for k, (s, _, _) in data.items()}

    _, imu_msgs, _ = data["imu"]
    imu = ImuStream(sec["imu"], np.array([_vec(m.angular_velocity) for m in imu_msgs]),
                    np.array([_vec(m.linear_acceleration) for m in imu_msgs]))

    topic = mapping.topics["joints"]
    q = np.empty((len(sec["joints"]), len(robot.joint_names)))
    extra_names: set = set()
    for k, m in enumerate(data["joints"][1]):
        if len(m.name) != len(m.position):
            raise DrsError(f"{bag}: topic '{topic}': message {k + 1}: {len(m.name)} names but "
                           f"{len(m.position)} positions")
        pos = dict(zip(m.name, np.asarray(m.position, float)))
        missing = [j for j in robot.joint_names if j not in pos]
        if missing:
            raise DrsError(f"{bag}: topic '{topic}': message {k + 1}: no position for URDF joint '{missing[0]}'")
        q[k] = [pos[j] for j in robot.joint_names]
        extra_names |= set(pos) - set(robot.joint_names)
    if not np.all(np.isfinite(q)):
        k = int(np.flatnonzero(~np.isfinite(q).all(axis=1))[0])
        raise DrsError(f"{bag}: topic '{topic}': message {k + 1}: a joint position is not finite")
    if extra_names:
        report.notes.append(f"{topic}: {len(extra_names)} joints not in the URDF ignored "
                            f"({', '.join(sorted(extra_names)[:4])}{'...' if len(extra_names) > 4 else ''})")

    contacts = _contacts(data, sec, mapping, bag, names, report) if "contacts" in data else None
    wrenches = _foot_wrenches(wrench, t0, names, report) if wrench else None
    forces = None if wrenches is None else wrenches.normal_force()

    gt = surface = None
    if "groundtruth" in data:
        s, msgs, msgtype = data["groundtruth"]
        p, qq, v, _ = _pose_stream(sec["groundtruth"], msgs, msgtype, bag, mapping.topics["groundtruth"], report)
        gt = GroundTruth(sec["groundtruth"], p, qq, v)
    if "surface" in data:
        s, msgs, msgtype = data["surface"]
        p, qq, v, w = _pose_stream(sec["surface"], msgs, msgtype, bag, mapping.topics["surface"], report)
        surface = SurfaceStream(sec["surface"], p, qq, v, w)
    else:
        t_all = np.concatenate(list(sec.values()))
        surface = static_floor(float(t_all.min()), float(t_all.max()))
        report.notes.append("no surface topic: a static level floor is written")

    meta = Metadata(foot_names=tuple(names), robot=RobotSpec(mapping.urdf.resolve(), mapping.imu_frame,
                                                             dict(mapping.feet)),
                    noise=dict(mapping.noise or {}),
                    extra={"source": {"format": "rosbag", "bag": str(bag.resolve()), "time_offset_ns": t0,
                                      "topics": dict(mapping.topics), "stamp": mapping.stamp,
                                      **({"wrenches": dict(mapping.wrenches)} if mapping.wrenches else {})},
                           **({"belt_velocity_surface": mapping.belt_velocity} if mapping.belt_velocity else {})})
    trigger = None
    if contacts is None:                 # the flags from the forces, as read_log makes them
        from ..contact_forces import flags_from_forces
        contacts, trigger = flags_from_forces(forces)
    log = WalkingLog(meta, imu, contacts, surface, joints=JointStream(sec["joints"], tuple(robot.joint_names), q),
                     groundtruth=gt, foot_force=forces, foot_wrench=wrenches, contact_trigger=trigger)
    write_log(log, out)
    try:
        read_log(out)
    except LogFormatError as exc:
        raise DrsError(f"the converted log does not validate: {exc}") from None
    report.counts = {f"{k} messages": len(v[1]) for k, v in data.items()}
    report.counts.update({f"{name} wrench messages": len(v[1]) for name, v in wrench.items()})
    return report


def _contacts(data, sec, mapping: BagMapping, bag: Path, names: list, report: ImportReport) -> ContactStream:
    """contacts.csv from the contacts topic's arrays (one 0/1 per foot)."""
    topic = mapping.topics["contacts"]
    flags = np.empty((len(sec["contacts"]), len(names)), dtype=bool)
    for k, m in enumerate(data["contacts"][1]):
        vals = np.frombuffer(m.data, dtype=np.uint8) if isinstance(m.data, (bytes, bytearray)) \
            else np.asarray(m.data, dtype=float)
        if vals.shape != (len(names),):
            raise DrsError(f"{bag}: topic '{topic}': message {k + 1} has {vals.size} values, expected one per "
                           f"foot ({', '.join(names)})")
        if not np.all((vals == 0) | (vals == 1)):
            raise DrsError(f"{bag}: topic '{topic}': message {k + 1}: contact values must be 0 or 1, got "
                           f"{vals.tolist()}")
        flags[k] = vals == 1
    if mapping.stamp == "header":
        report.notes.append(f"{topic}: MultiArray messages have no header; their receive times are used")

    return ContactStream(sec["contacts"], flags)


def _foot_wrenches(wrench: dict, t0: int, names: list, report: ImportReport) -> FootWrenchStream:
    """foot_wrench.csv from each foot's WrenchStamped topic: on the union of the stamps, each foot's latest
    wrench held, from the first stamp at which every foot has one."""
    stamps = {name: s for name, (s, _, _) in wrench.items()}
    w6 = {name: np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z,
                           m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z] for m in msgs], dtype=float)
          for name, (_, msgs, _) in wrench.items()}
    start = max(int(s[0]) for s in stamps.values())
    union = np.unique(np.concatenate(list(stamps.values())))
    t = union[union >= start]
    values = np.stack([w6[name][np.searchsorted(stamps[name], t, side="right") - 1] for name in names], axis=1)
    bad = ~np.isfinite(values).all(axis=(1, 2))
    if bad.any():
        raise DrsError(f"wrench topics: a value is not finite at stamp {_sec(int(t[np.flatnonzero(bad)[0]]))} s")
    report.notes.append(f"foot_wrench.csv: the {len(names)} wrench topics merged on the union of their stamps "
                        f"({len(t)} rows), each foot's latest wrench held until its next message"
                        + (f"; {len(union) - len(t)} stamps before every foot had one not written"
                           if len(union) > len(t) else ""))
    return FootWrenchStream((t - t0).astype(float) * 1e-9, values)
