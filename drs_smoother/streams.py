"""The walking log as typed arrays (docs/formats.md, version 1): its metadata (`Metadata`, `RobotSpec`,
`FootImuSpec`), one dataclass per stream file (`ImuStream` ... `FramesStream`, each with its FILE and
columns) and `WalkingLog`, the folder's metadata and streams together. Reading and writing a folder:
logs.py; the CSV primitives: tables.py."""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from .errors import LogFormatError

FORMAT_NAME = "drs-walking-log"
FORMAT_VERSION = 1
QUAT_NORM_TOL = 1e-3
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)
# docs/formats.md's keys, foot_position included (m, per-axis std of feet.csv positions; this project's extension)
NOISE_KEYS = ("gyro", "accel", "gyro_bias", "accel_bias", "encoder", "foot_velocity", "surface_orientation",
              "foot_position", "contact")
XYZ = ("x", "y", "z")
WXYZ = ("w", "x", "y", "z")


# --------------------------------------------------------------------------- metadata

@dataclass(frozen=True)
class FootImuSpec:
    """metadata.json: robot.foot_imus: an IMU rigidly on each foot (its frame a URDF frame on that
    foot's link) and its white-noise densities (per sqrt(Hz), as for `noise`)."""

    frames: dict[str, str]  # foot name -> URDF frame of its IMU
    gyro: float
    accel: float


@dataclass(frozen=True)
class RobotSpec:
    """metadata.json: robot. `urdf` is absolute after reading (relative to the log in the file)."""

    urdf: Path
    imu_frame: str
    feet: dict[str, str]  # foot name -> URDF sole frame
    foot_imus: FootImuSpec | None = None


@dataclass(frozen=True)
class Metadata:
    """metadata.json, typed; keys the format does not name are kept in `extra`."""

    foot_names: tuple[str, ...]
    robot: RobotSpec | None = None
    gravity: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_GRAVITY))
    noise: dict[str, float] = field(default_factory=dict)
    camera: dict | None = None
    markers: dict | None = None
    extra: dict = field(default_factory=dict)

    def setup(self):
        """The streaming estimators' inekf.setup.SensorSetup of this log (feet, gravity, noise, belt velocity, the
        contact force thresholds metadata.json gives, checked where they are used)."""
        from .inekf.setup import SensorSetup
        u = self.extra.get("belt_velocity_surface", [0.0, 0.0, 0.0])
        if not (isinstance(u, list) and len(u) == 3):
            raise LogFormatError("metadata.json: key 'belt_velocity_surface' must be a list of 3 numbers")
        return SensorSetup(tuple(self.foot_names), np.asarray(self.gravity, float), dict(self.noise),
                           np.asarray(u, dtype=float), self.extra.get("contact_force"))


# --------------------------------------------------------------------------- streams

def _foot_cols(feet, suffixes):
    return [f"{f}_{s}" for f in feet for s in suffixes]


@dataclass(frozen=True)
class ImuStream:
    """imu.csv: gyro (rad/s) and specific force (m/s^2), both in the base (IMU) frame."""

    FILE: ClassVar[str] = "imu.csv"
    t: np.ndarray
    gyro_base: np.ndarray   # (N, 3)
    accel_base: np.ndarray  # (N, 3)

    @staticmethod
    def columns(meta):
        return ["gx", "gy", "gz", "ax", "ay", "az"]

    @classmethod
    def from_array(cls, t, a, meta, src):
        return cls(t, a[:, :3], a[:, 3:6])

    def to_array(self, meta):
        return np.hstack([self.gyro_base, self.accel_base])


@dataclass(frozen=True)
class JointStream:
    """joints.csv: one column per URDF joint (rad or m), in `names` order (the URDF's); joints the file
    leaves out, none of them between the IMU and a sole, are at their URDF zero (`fixed_at_zero`)."""

    FILE: ClassVar[str] = "joints.csv"
    t: np.ndarray
    names: tuple[str, ...]
    q: np.ndarray  # (N, nq)
    fixed_at_zero: tuple[str, ...] = ()

    @staticmethod
    def columns(meta):
        return list(meta["joint_names"])

    @classmethod
    def from_array(cls, t, a, meta, src):
        return cls(t, tuple(meta["joint_names"]), a)

    def to_array(self, meta):
        if self.fixed_at_zero:          # written as read: the logged joints only
            keep = [i for i, n in enumerate(self.names) if n not in self.fixed_at_zero]
            return self.q[:, keep]
        return self.q


@dataclass(frozen=True)
class FeetStream:
    """feet.csv: sole positions (m) and optional orientations in the base frame, per foot."""

    FILE: ClassVar[str] = "feet.csv"
    t: np.ndarray
    p_base_sole: np.ndarray                    # (N, F, 3)
    quat_base_sole_wxyz: np.ndarray | None     # (N, F, 4) or None

    @staticmethod
    def columns(meta):
        cols = _foot_cols(meta["feet"], ["px", "py", "pz"])
        if meta.get("feet_quat", True):
            cols += _foot_cols(meta["feet"], ["qw", "qx", "qy", "qz"])
        return cols

    @classmethod
    def from_array(cls, t, a, meta, src):
        F = len(meta["feet"])
        p = a[:, :3 * F].reshape(len(t), F, 3)
        q = a[:, 3 * F:].reshape(len(t), F, 4) if meta.get("feet_quat", True) else None
        return cls(t, p, q)

    def to_array(self, meta):
        parts = [self.p_base_sole.reshape(len(self.t), -1)]
        if self.quat_base_sole_wxyz is not None:
            parts.append(self.quat_base_sole_wxyz.reshape(len(self.t), -1))
        return np.hstack(parts)


@dataclass(frozen=True)
class FootForceStream:
    """foot_force.csv: each foot's normal force (N, + pressing on the ground), feet in metadata order; without
    contacts.csv the flags come from it (contact_forces.py)."""

    FILE: ClassVar[str] = "foot_force.csv"
    t: np.ndarray
    force_n: np.ndarray     # (N, F)

    @staticmethod
    def columns(meta):
        return list(meta["feet"])

    @classmethod
    def from_array(cls, t, a, meta, src):
        return cls(t, a)

    def to_array(self, meta):
        return self.force_n


@dataclass(frozen=True)
class FootWrenchStream:
    """foot_wrench.csv: each foot's contact wrench in its sole frame (z from the ground into the foot): force
    (N) and torque (N m) per foot, feet in metadata order. Without foot_force.csv its force z is the feet's
    normal force (FootForceStream), and so the flags without contacts.csv."""

    FILE: ClassVar[str] = "foot_wrench.csv"
    AXES: ClassVar[tuple] = ("fx", "fy", "fz", "tx", "ty", "tz")
    t: np.ndarray
    wrench: np.ndarray      # (N, F, 6): fx, fy, fz, tx, ty, tz

    @classmethod
    def columns(cls, meta):
        return [f"{f}_{a}" for f in meta["feet"] for a in cls.AXES]

    @classmethod
    def from_array(cls, t, a, meta, src):
        return cls(t, a.reshape(len(t), len(meta["feet"]), 6))

    def to_array(self, meta):
        return self.wrench.reshape(len(self.t), -1)

    def normal_force(self) -> FootForceStream:
        return FootForceStream(self.t, self.wrench[:, :, 2].copy())


@dataclass(frozen=True)
class ContactStream:
    """contacts.csv: 1 where the foot is in contact."""

    FILE: ClassVar[str] = "contacts.csv"
    t: np.ndarray
    in_contact: np.ndarray  # (N, F) bool, feet in metadata order

    @staticmethod
    def columns(meta):
        return list(meta["feet"])

    @classmethod
    def from_array(cls, t, a, meta, src):
        bad = np.argwhere((a != 0) & (a != 1))
        if len(bad):
            r, c = bad[0]
            raise LogFormatError(f"{src}: row {r + 1} (line {r + 2}), column '{meta['feet'][c]}': "
                                 f"contact flag must be 0 or 1, got {a[r, c]:g}")
        return cls(t, a.astype(bool))

    def to_array(self, meta):
        return self.in_contact.astype(int)


@dataclass(frozen=True)
class SurfaceStream:
    """surface.csv: surface frame pose in world, origin velocity and angular velocity (world frame)."""

    FILE: ClassVar[str] = "surface.csv"
    t: np.ndarray
    p_world_surface: np.ndarray        # (N, 3)
    quat_world_surface_wxyz: np.ndarray  # (N, 4)
    v_world_surface: np.ndarray        # (N, 3)
    w_world_surface: np.ndarray        # (N, 3)

    @staticmethod
    def columns(meta):
        return ["px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz"]

    @classmethod
    def from_array(cls, t, a, meta, src):
        return cls(t, a[:, 0:3], a[:, 3:7], a[:, 7:10], a[:, 10:13])

    def to_array(self, meta):
        return np.hstack([self.p_world_surface, self.quat_world_surface_wxyz,
                          self.v_world_surface, self.w_world_surface])


class _PerFootVector:
    """Mixin of streams holding one 3-vector per foot, columns F_<suffix>."""

    SUFFIXES: ClassVar[tuple[str, str, str]]
    FIELD: ClassVar[str]

    @classmethod
    def columns(cls, meta):
        return _foot_cols(meta["feet"], list(cls.SUFFIXES))

    @classmethod
    def from_array(cls, t, a, meta, src):
        return cls(t, a.reshape(len(t), len(meta["feet"]), 3))

    def to_array(self, meta):
        return getattr(self, self.FIELD).reshape(len(self.t), -1)


@dataclass(frozen=True)
class FootVelocityStream(_PerFootVector):
    """foot_velocity.csv: world velocity (m/s) of the surface point under each sole's contact point."""

    FILE: ClassVar[str] = "foot_velocity.csv"
    SUFFIXES: ClassVar[tuple] = ("vx", "vy", "vz")
    FIELD: ClassVar[str] = "v_world"
    t: np.ndarray
    v_world: np.ndarray  # (N, F, 3)


@dataclass(frozen=True)
class FootImuStream:
    """foot_imu.csv: each foot IMU's gyro (rad/s) and specific force (m/s^2) in its own frame."""

    FILE: ClassVar[str] = "foot_imu.csv"
    t: np.ndarray
    gyro: np.ndarray    # (N, F, 3)
    accel: np.ndarray   # (N, F, 3)

    @staticmethod
    def columns(meta):
        return _foot_cols(meta["feet"], ["gx", "gy", "gz", "ax", "ay", "az"])

    @classmethod
    def from_array(cls, t, a, meta, src):
        b = a.reshape(len(t), len(meta["feet"]), 6)
        return cls(t, b[..., :3].copy(), b[..., 3:].copy())

    def to_array(self, meta):
        return np.concatenate([self.gyro, self.accel], axis=2).reshape(len(self.t), -1)


@dataclass(frozen=True)
class BasePoseStream:
    """The base's pose in the world measured by the camera (not a file: derived from aruco.csv, the
    camera extrinsics and surface.csv by vision.base_pose), with its covariance over
    [rotation error n_R (world, R_meas = Exp(n_R) R), position (m)]."""

    t: np.ndarray               # (N,) frame times
    R_world_base: np.ndarray    # (N, 3, 3)
    p_world_base: np.ndarray    # (N, 3)
    cov: np.ndarray             # (N, 6, 6)


@dataclass(frozen=True)
class ArucoStream:
    """aruco.csv: detected marker corners (px, OpenCV order), one row per marker per frame."""

    FILE: ClassVar[str] = "aruco.csv"
    t: np.ndarray
    ids: np.ndarray         # (N,) int
    corners_px: np.ndarray  # (N, 4, 2)

    @staticmethod
    def columns(meta):
        return ["id"] + [f"{a}{i}" for i in range(4) for a in ("u", "v")]

    @classmethod
    def from_array(cls, t, a, meta, src):
        bad = np.flatnonzero(a[:, 0] != np.round(a[:, 0]))
        if len(bad):
            raise LogFormatError(f"{src}: row {bad[0] + 1} (line {bad[0] + 2}), column 'id': "
                                 f"marker id must be an integer, got {a[bad[0], 0]:g}")
        ids = a[:, 0].astype(int)
        order = np.lexsort((ids, t))                     # (t non-decreasing: a marker twice in a frame is adjacent)
        twice = np.flatnonzero((np.diff(t[order]) == 0) & (np.diff(ids[order]) == 0))
        if len(twice):
            r0, r1 = sorted(order[twice[0]:twice[0] + 2])
            raise LogFormatError(f"{src}: rows {r0 + 1} and {r1 + 1} (lines {r0 + 2}, {r1 + 2}): marker {ids[r0]} twice "
                                 f"at t = {t[r0]!r} (one row per marker per frame; {len(twice)} such rows)")
        return cls(t, ids, a[:, 1:9].reshape(len(t), 4, 2))

    def to_array(self, meta):
        return np.hstack([self.ids[:, None], self.corners_px.reshape(len(self.t), 8)])


@dataclass(frozen=True)
class GroundTruth:
    """groundtruth.csv: true base pose in world and world velocity."""

    FILE: ClassVar[str] = "groundtruth.csv"
    t: np.ndarray
    p_world_base: np.ndarray         # (N, 3)
    quat_world_base_wxyz: np.ndarray  # (N, 4)
    v_world_base: np.ndarray         # (N, 3)

    @staticmethod
    def columns(meta):
        return ["px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz"]

    @classmethod
    def from_array(cls, t, a, meta, src):
        return cls(t, a[:, 0:3], a[:, 3:7], a[:, 7:10])

    def to_array(self, meta):
        return np.hstack([self.p_world_base, self.quat_world_base_wxyz, self.v_world_base])


@dataclass(frozen=True)
class GroundTruthFeet(_PerFootVector):
    """groundtruth_feet.csv: true world sole positions per foot."""

    FILE: ClassVar[str] = "groundtruth_feet.csv"
    SUFFIXES: ClassVar[tuple] = ("px", "py", "pz")
    FIELD: ClassVar[str] = "p_world_sole"
    t: np.ndarray
    p_world_sole: np.ndarray  # (N, F, 3)


@dataclass(frozen=True)
class FramesStream:
    """frames.csv: camera frame times and image files relative to the log folder."""

    FILE: ClassVar[str] = "frames.csv"
    t: np.ndarray
    files: tuple[str, ...]


@dataclass
class WalkingLog:
    """One walking-log folder: metadata plus streams (None where a file is absent)."""

    metadata: Metadata
    imu: ImuStream
    contacts: ContactStream
    surface: SurfaceStream | None      # None only when the log has foot_imu.csv
    joints: JointStream | None = None
    feet: FeetStream | None = None
    foot_velocity: FootVelocityStream | None = None
    frames: FramesStream | None = None
    aruco: ArucoStream | None = None
    foot_imu: FootImuStream | None = None
    camera_pose: BasePoseStream | None = None     # camera base poses (sources.resolve_camera)
    foot_force: FootForceStream | None = None
    foot_wrench: FootWrenchStream | None = None
    contact_trigger: object = None      # contact_forces.ForceTrigger when contacts.csv was made from foot_force.csv
    groundtruth: GroundTruth | None = None
    groundtruth_feet: GroundTruthFeet | None = None
    folder: Path | None = None
    _robot: object = field(default=None, repr=False, compare=False)

    @property
    def foot_names(self) -> tuple[str, ...]:
        return self.metadata.foot_names

    def robot_model(self):
        """The Pinocchio model of metadata.robot (loaded once)."""
        if self._robot is None:
            from .robot import RobotModel
            spec = self.metadata.robot
            if spec is None:
                raise LogFormatError("metadata.json: this log has no 'robot' section (it uses feet.csv)")
            self._robot = RobotModel(spec.urdf, spec.imu_frame, spec.feet)
        return self._robot

    def shippable(self) -> "WalkingLog":
        """A copy without the loaded Pinocchio model, to hand to another process (it loads its own there)."""
        return replace(self, _robot=None)

    def without_groundtruth(self) -> "WalkingLog":
        """A copy with the ground-truth streams removed (what an estimator may see)."""
        return replace(self, groundtruth=None, groundtruth_feet=None)



def stream_rows(stream, first: int, last: int):
    """A stream's rows first .. last - 1 (every per-row array or tuple cut, the rest kept); None stays None."""
    if stream is None:
        return None
    from dataclasses import fields
    n = len(stream.t)
    values = {}
    for f in fields(stream):
        x = getattr(stream, f.name)
        values[f.name] = x[first:last] if isinstance(x, np.ndarray) and len(x) == n else (
            tuple(x[first:last]) if isinstance(x, tuple) and len(x) == n else x)
    return type(stream)(**values)


STREAM_NAMES = ("imu", "contacts", "surface", "joints", "feet", "foot_velocity", "frames", "aruco", "foot_imu",
                "camera_pose", "foot_force", "foot_wrench")      # a WalkingLog's time-stamped streams (the ground truth apart)


# the files of a log folder (an output must never become one of them)
LOG_FILES = ("metadata.json", ImuStream.FILE, JointStream.FILE, FeetStream.FILE, ContactStream.FILE, SurfaceStream.FILE,
             FootVelocityStream.FILE, ArucoStream.FILE, FootImuStream.FILE, GroundTruth.FILE, GroundTruthFeet.FILE,
             FramesStream.FILE, FootForceStream.FILE, FootWrenchStream.FILE, "groundtruth_bias.csv", "groundtruth_slips.csv",
             "groundtruth_false_contacts.csv")
