"""The walking-log folder of docs/formats.md (version 1): read, validate, write.

One `WalkingLog` holds a folder's metadata and its streams as typed arrays;
`read_log` validates everything the format promises and raises a one-line
`LogFormatError` naming the file, the row (1-based data row and the file's
line number) and the column; `write_log` writes the same folder back.
Quaternions within QUAT_NORM_TOL of unit norm are normalised on read; any
further off is an error. Unknown files and unknown extra columns are ignored.
"""
from __future__ import annotations

import csv
import io
import json
import re
import shutil
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from .atomic import atomic_open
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
        """The streaming estimators' inekf.setup.SensorSetup of this log (feet, gravity, noise, belt velocity)."""
        from .inekf.setup import SensorSetup
        u = self.extra.get("belt_velocity_surface", [0.0, 0.0, 0.0])
        if not (isinstance(u, list) and len(u) == 3):
            raise LogFormatError("metadata.json: key 'belt_velocity_surface' must be a list of 3 numbers")
        return SensorSetup(tuple(self.foot_names), np.asarray(self.gravity, float), dict(self.noise),
                           np.asarray(u, dtype=float))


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
        return cls(t, a[:, 0].astype(int), a[:, 1:9].reshape(len(t), 4, 2))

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


# quaternion column groups to check and normalise, per numeric stream
_QUAT_GROUPS = {
    SurfaceStream: lambda meta: [["qw", "qx", "qy", "qz"]],
    GroundTruth: lambda meta: [["qw", "qx", "qy", "qz"]],
    FeetStream: lambda meta: ([[f"{f}_q{c}" for c in WXYZ] for f in meta["feet"]]
                              if meta.get("feet_quat", True) else []),
}
# streams where several rows may share a time stamp (one row per marker per frame)
_NON_DECREASING = {ArucoStream}
# streams whose column names carry foot names: regex for 'FOOT_suffix' columns
_FOOT_COLUMN_RE = {
    FeetStream: re.compile(r"^(.+)_(px|py|pz|qw|qx|qy|qz)$"),
    FootVelocityStream: re.compile(r"^(.+)_(vx|vy|vz)$"),
    GroundTruthFeet: re.compile(r"^(.+)_(px|py|pz)$"),
}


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

    def without_groundtruth(self) -> "WalkingLog":
        """A copy with the ground-truth streams removed (what an estimator may see)."""
        return replace(self, groundtruth=None, groundtruth_feet=None)


# --------------------------------------------------------------------------- reading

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
                "camera_pose")      # a WalkingLog's time-stamped streams (the ground truth apart)


def _fail(src: str, msg: str, row: int | None = None, col: str | None = None):
    where = "".join([f": row {row + 1} (line {row + 2})" if row is not None else "",
                     f", column '{col}'" if col is not None and row is not None else
                     (f": column '{col}'" if col is not None else "")])
    raise LogFormatError(f"{src}{where}: {msg}")


def read_csv_text(path: Path):
    """Header list and data rows (list of lists of str) of a CSV file."""
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        _fail(path.name, "not a text CSV file")
    rows = list(csv.reader(io.StringIO(text.removeprefix("\ufeff"))))     # a UTF-8 byte-order mark: not data
    header = _checked_header(path, rows[0] if rows else [])
    data = [r for r in rows[1:] if r and any(c.strip() for c in r)]
    if len(data) != len([r for r in rows[1:] if r]):
        blank = next(i for i, r in enumerate(rows[1:]) if r and not any(c.strip() for c in r))
        _fail(path.name, "blank row", row=blank)
    return header, data


def read_csv_header(path: Path) -> list[str]:
    """The header row of a CSV file, checked as read_csv_text checks it, without reading the rest."""
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            first = fh.readline()
    except UnicodeDecodeError:
        _fail(path.name, "not a text CSV file")
    return _checked_header(path, next(csv.reader([first.removeprefix("\ufeff")]), []))


def _checked_header(path: Path, cells: list[str]) -> list[str]:
    if not any(c.strip() for c in cells):
        _fail(path.name, "empty file (a header row is required)")
    header = [c.strip() for c in cells]
    if len(set(header)) != len(header):
        dup = next(c for c in header if header.count(c) > 1)
        _fail(path.name, "duplicate column", col=dup)
    return header


def read_numeric(path: Path, required: list[str], src: str, nan_ok: tuple[str, ...] = (),
                  missing_ok: bool = False):
    """t (N,) and the required columns (N, C) as float64, fully validated.

    Columns named in nan_ok are read when present (appended after `required`, in
    that order) and may hold NaN; the returned header lists what was read. With
    missing_ok, an empty cell or 'nan' in a required column (not t) is read as NaN."""
    fast = None if missing_ok else _read_numeric_fast(path)
    if fast is not None:
        header, out = fast
        for c in ["t"] + required:
            if c not in header:
                _fail(src, "missing column", col=c)
        wanted = ["t"] + required + [c for c in nan_ok if c in header]
        out = out[:, [header.index(c) for c in wanted]]
        _check_finite(out, wanted, src, nan_ok, missing_ok)
        return header if not nan_ok else wanted, out[:, 0], out[:, 1:]
    header, rows = read_csv_text(path)
    if missing_ok:
        rows = [[c if c.strip() else "nan" for c in row] for row in rows]
    for c in ["t"] + required:
        if c not in header:
            _fail(src, "missing column", col=c)
    if not rows:
        _fail(src, "no data rows")
    wanted = ["t"] + required + [c for c in nan_ok if c in header]
    idx = [header.index(c) for c in wanted]
    for r, row in enumerate(rows):
        if len(row) != len(header):
            _fail(src, f"{len(row)} fields, the header has {len(header)}", row=r)
    try:
        if any(not plain_number_text(row[k]) for row in rows for k in idx):
            raise ValueError("not a plain number")
        out = np.array([[row[k] for k in idx] for row in rows], dtype=float)
    except ValueError:  # find the first bad cell for the message
        for r, row in enumerate(rows):
            for k in idx:
                try:
                    if not plain_number_text(row[k]):
                        raise ValueError
                    float(row[k])
                except ValueError:
                    _fail(src, f"not a number: '{row[k].strip()}'", row=r, col=header[k])
        raise
    _check_finite(out, wanted, src, nan_ok, missing_ok)
    return header if not nan_ok else wanted, out[:, 0], out[:, 1:]


def plain_number_text(cell: str) -> bool:
    """Python's float() also accepts '1_000' and non-ASCII digits ('\uff11'); a number cell does not."""
    return cell.isascii() and "_" not in cell


def _check_finite(out: np.ndarray, wanted: list[str], src: str, nan_ok: tuple[str, ...], missing_ok: bool) -> None:
    strict = np.array([c not in nan_ok for c in wanted])
    bad = np.argwhere(~np.isfinite(out) & strict)
    if missing_ok:
        bad = np.argwhere((~np.isfinite(out) & strict) & ~(np.isnan(out) & (np.arange(len(wanted)) > 0)))
    if len(bad):
        r, j = bad[0]
        _fail(src, f"not a finite number ({out[r, j]})", row=r, col=wanted[j])


def _read_numeric_fast(path: Path):
    """(header, (N, C) floats) of a well-formed numeric CSV through NumPy's C parser, or None when the file
    is anything else (then the line-by-line reader finds and names the fault): a bad header, a blank or
    ragged row, a cell that is not a plain number."""
    try:
        header = read_csv_header(path)
        if not all(header):
            return None
        n_lines = 0
        last = b""
        with open(path, "rb") as f:
            f.readline()
            for chunk in iter(lambda: f.read(1 << 20), b""):
                n_lines += chunk.count(b"\n")
                last = chunk
        if last and not last.endswith(b"\n"):
            n_lines += 1
        if n_lines == 0:
            return None
        with warnings.catch_warnings():
            warnings.simplefilter("error")          # e.g. 'input contained no data'
            a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, comments=None, dtype=float, encoding="utf-8")
    except (ValueError, UnicodeDecodeError, UserWarning):
        return None
    if a.shape != (n_lines, len(header)):           # blank lines are skipped by loadtxt: the slow path names them
        return None
    return header, a


def check_time(t: np.ndarray, src: str, strict: bool):
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0 if strict else dt < 0)
    if len(bad):
        r = bad[0] + 1
        rel = "strictly increasing" if strict else "non-decreasing"
        _fail(src, f"time must be {rel} (t = {float(t[r])!r} after {float(t[r - 1])!r})", row=r, col="t")


def _check_quaternions(a: np.ndarray, cols: list[str], groups: list[list[str]], src: str):
    for g in groups:
        j = [cols.index(c) for c in g]
        n = np.linalg.norm(a[:, j], axis=1)
        bad = np.flatnonzero(np.abs(n - 1) > QUAT_NORM_TOL)
        if len(bad):
            _fail(src, f"quaternion norm {n[bad[0]]:.6f} is not 1 (tolerance {QUAT_NORM_TOL:g})",
                  row=bad[0], col=",".join(g))
        fix = np.abs(n - 1) > 1e-12   # unit to rounding: left bit-exact, so round trips are exact
        a[np.ix_(fix, j)] /= n[fix, None]


def _check_foot_columns(header: list[str], cls, meta: dict, src: str):
    rx = _FOOT_COLUMN_RE.get(cls)
    if rx is None:
        return
    for c in header:
        m = rx.match(c)
        if m and m.group(1) not in meta["feet"]:
            _fail(src, f"unknown foot name '{m.group(1)}' (feet: {', '.join(meta['feet'])})", col=c)


def _check_missing_feet(a: np.ndarray, cols: list[str], feet: list[str], src: str) -> None:
    """A foot's values in feet.csv are missing together (all its columns) or not at all."""
    for f in feet:
        j = [k for k, c in enumerate(cols) if c.startswith(f + "_")]
        miss = np.isnan(a[:, j])
        part = np.flatnonzero(miss.any(axis=1) & ~miss.all(axis=1))
        if len(part):
            r = part[0]
            col = cols[j[int(np.flatnonzero(~miss[r])[0])]]
            _fail(src, f"foot '{f}' has missing values in other columns of this row; a foot out of contact "
                       "leaves all its columns empty", row=r, col=col)


def _check_missing_in_contact(feet: "FeetStream", contacts: "ContactStream", names: list[str]) -> None:
    """A missing foot in feet.csv is allowed only where contacts.csv says that foot is not in contact."""
    miss = np.isnan(feet.p_base_sole).any(axis=-1)                 # (N, F)
    if not miss.any():
        return
    idx = np.searchsorted(contacts.t, feet.t, side="right") - 1
    down = np.where(idx[:, None] >= 0, contacts.in_contact[np.maximum(idx, 0)], False)
    bad = np.argwhere(miss & down)
    if len(bad):
        r, f = bad[0]
        _fail(FeetStream.FILE, f"foot '{names[f]}' is missing while contacts.csv says it is in contact "
                               f"(contacts.csv row {idx[r] + 1}, t = {contacts.t[idx[r]]!r})", row=r,
              col=f"{names[f]}_px")


# the largest magnitude a reading of each kind can have (far beyond any robot's sensors: a value past it
# is a corrupted cell, not a measurement); column -> (limit, what)
_PLAUSIBLE = {ImuStream: {**{c: (100.0, "gyro reading (rad/s)") for c in ("gx", "gy", "gz")},
                          **{c: (2000.0, "accelerometer reading (m/s^2)") for c in ("ax", "ay", "az")}}}
_PLAUSIBLE_ANY = (1e6, "value (a position, velocity, angle or rate of a walking log)")


def _check_plausible(a: np.ndarray, cols: list[str], cls, src: str) -> None:
    """One line naming the first cell whose magnitude no sensor of that kind produces (e.g. 1e300)."""
    limits = np.array([_PLAUSIBLE.get(cls, {}).get(c, _PLAUSIBLE_ANY)[0] for c in cols[:a.shape[1]]])
    bad = np.argwhere(np.abs(a[:, :len(limits)]) > limits)          # NaN (a missing foot) compares False
    if len(bad):
        r, j = bad[0]
        limit, what = _PLAUSIBLE.get(cls, {}).get(cols[j], _PLAUSIBLE_ANY)
        _fail(src, f"{float(a[r, j])!r} is not a plausible {what}: beyond +-{limit:g}", row=int(r), col=cols[j])


def _read_stream(folder: Path, cls, meta: dict):
    path = folder / cls.FILE
    header, t, a = read_numeric(path, cls.columns(meta), cls.FILE, missing_ok=cls is FeetStream)
    if cls is FeetStream:
        _check_missing_feet(a, cls.columns(meta), meta["feet"], cls.FILE)
    _check_foot_columns(header, cls, meta, cls.FILE)
    check_time(t, cls.FILE, strict=cls not in _NON_DECREASING)
    _check_plausible(a, cls.columns(meta), cls, cls.FILE)
    if cls is ImuStream and len(t) > 1:
        step = float(np.median(np.diff(t)))
        if step > 0.5:
            hint = " (they look like nanoseconds)" if step > 1e5 else ""
            _fail(cls.FILE, f"the median interval is {step:g} s: time stamps must be in seconds{hint}", col="t")
    if cls in _QUAT_GROUPS:
        _check_quaternions(a, cls.columns(meta), _QUAT_GROUPS[cls](meta), cls.FILE)
    return cls.from_array(t, a, meta, cls.FILE)


def _read_frames(folder: Path) -> FramesStream:
    src = FramesStream.FILE
    header, rows = read_csv_text(folder / src)
    for c in ("t", "file"):
        if c not in header:
            _fail(src, "missing column", col=c)
    it, jf = header.index("t"), header.index("file")
    t = np.empty(len(rows))
    files = []
    for r, row in enumerate(rows):
        if len(row) != len(header):
            _fail(src, f"{len(row)} fields, the header has {len(header)}", row=r)
        try:
            t[r] = float(row[it])
        except ValueError:
            _fail(src, f"not a number: '{row[it]}'", row=r, col="t")
        if not np.isfinite(t[r]):
            _fail(src, f"not a finite number ({t[r]})", row=r, col="t")
        if not row[jf].strip():
            _fail(src, "empty file name", row=r, col="file")
        files.append(row[jf].strip())
    if not rows:
        _fail(src, "no data rows")
    check_time(t, src, strict=True)
    return FramesStream(t, tuple(files))


def _get(d: dict, key: str, kind, src="metadata.json", where=""):
    if key not in d:
        _fail(src, f"missing key '{where}{key}'")
    if not isinstance(d[key], kind):
        _fail(src, f"key '{where}{key}' must be {getattr(kind, '__name__', kind)}")
    return d[key]


def _full_joints(joints: JointStream, robot, fixed_at_zero: tuple[str, ...]) -> JointStream:
    """The logged joints in the URDF's full order, the others at zero."""
    if not fixed_at_zero:
        return joints
    q = np.zeros((len(joints.t), len(robot.joint_names)))
    idx = [robot.joint_names.index(n) for n in joints.names]
    q[:, idx] = joints.q
    return JointStream(joints.t, tuple(robot.joint_names), q, fixed_at_zero)


def _foot_imus(raw, feet: dict) -> FootImuSpec:
    """robot.foot_imus of metadata.json, validated."""
    if not isinstance(raw, dict):
        _fail("metadata.json", "key 'robot.foot_imus' must be an object")
    frames = _get(raw, "frames", dict, where="robot.foot_imus.")
    for name, frame in frames.items():
        if name not in feet:
            _fail("metadata.json", f"key 'robot.foot_imus.frames': unknown foot '{name}' (feet: {', '.join(feet)})")
        if not isinstance(frame, str):
            _fail("metadata.json", f"key 'robot.foot_imus.frames.{name}' must be a URDF frame name")
    if set(frames) != set(feet):
        missing = [f for f in feet if f not in frames]
        _fail("metadata.json", f"key 'robot.foot_imus.frames': no IMU frame for foot '{missing[0]}'")
    dens = {}
    for key in ("gyro", "accel"):
        v = raw.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
            _fail("metadata.json", f"key 'robot.foot_imus.{key}' must be a non-negative number, got {v!r}")
        dens[key] = float(v)
    return FootImuSpec(dict(frames), dens["gyro"], dens["accel"])


def _unique_keys(pairs: list) -> dict:
    """A JSON object whose keys are all different (json keeps the last of a repeated key, silently)."""
    out = {}
    for key, value in pairs:
        if key in out:
            raise LogFormatError(f"metadata.json: key '{key}' given twice in one object (json would keep the "
                                 "last one)")
        out[key] = value
    return out


def _read_metadata(folder: Path) -> Metadata:
    path = folder / "metadata.json"
    if not folder.is_dir():
        raise LogFormatError(f"{folder}: log folder not found")
    if not path.is_file():
        _fail(str(path), "required file missing")
    try:
        raw = json.loads(path.read_text(), object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise LogFormatError(f"metadata.json: line {exc.lineno}, column {exc.colno}: invalid JSON ({exc.msg})") from None
    if not isinstance(raw, dict):
        _fail("metadata.json", "must be a JSON object")
    if raw.get("format") != FORMAT_NAME:
        _fail("metadata.json", f"key 'format' must be '{FORMAT_NAME}', got {raw.get('format')!r}")
    if raw.get("version") != FORMAT_VERSION:
        v = raw.get("version")
        kind = f" (a {type(v).__name__}; the version is the number {FORMAT_VERSION})" if not isinstance(v, int) else ""
        _fail("metadata.json", f"key 'version': unsupported version {v!r}{kind}; this reader reads {FORMAT_VERSION}")
    robot = None
    if "robot" in raw:
        r = _get(raw, "robot", dict)
        feet = _get(r, "feet", dict, where="robot.")
        if not feet or not all(isinstance(v, str) for v in feet.values()):
            _fail("metadata.json", "key 'robot.feet' must map foot names to URDF frame names")
        robot = RobotSpec(urdf=(folder / _get(r, "urdf", str, where="robot.")).resolve(),
                          imu_frame=_get(r, "imu_frame", str, where="robot."), feet=dict(feet),
                          foot_imus=_foot_imus(r["foot_imus"], feet) if "foot_imus" in r else None)
    gravity = raw.get("gravity", list(DEFAULT_GRAVITY))
    if not (isinstance(gravity, list) and len(gravity) == 3 and all(isinstance(g, (int, float)) for g in gravity)):
        _fail("metadata.json", "key 'gravity' must be a list of 3 numbers")
    noise = raw.get("noise", {})
    if not isinstance(noise, dict):
        _fail("metadata.json", "key 'noise' must be an object")
    for k, v in noise.items():
        if k not in NOISE_KEYS:
            _fail("metadata.json", f"unknown key 'noise.{k}' (known: {', '.join(NOISE_KEYS)})")
        if not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
            _fail("metadata.json", f"key 'noise.{k}' must be a non-negative number, got {v!r}")
    feet_names = tuple(robot.feet) if robot else ()
    known = {"format", "version", "robot", "gravity", "noise", "camera", "markers"}
    return Metadata(foot_names=feet_names, robot=robot, gravity=np.array(gravity, dtype=float),
                    noise={k: float(v) for k, v in noise.items()}, camera=raw.get("camera"),
                    markers=raw.get("markers"), extra={k: v for k, v in raw.items() if k not in known})


def read_log(folder: str | Path, groundtruth: bool = True) -> WalkingLog:
    """Read and validate a walking-log folder; raises LogFormatError on any violation. groundtruth=False
    leaves the ground-truth files unread (an estimator's run: less memory and time on long logs)."""
    folder = Path(folder)
    meta = _read_metadata(folder)
    has_foot_imu = (folder / FootImuStream.FILE).is_file()
    for name in ("imu.csv", "contacts.csv") + (() if has_foot_imu else ("surface.csv",)):
        if not (folder / name).is_file():
            _fail(name, "required file missing" if name != "surface.csv" else
                  "required file missing (only a log with foot_imu.csv may leave it out)")
    if has_foot_imu and (meta.robot is None or meta.robot.foot_imus is None):
        _fail("metadata.json", "foot_imu.csv needs 'robot.foot_imus' (each foot IMU's URDF frame and noise)")
    has_joints, has_feet = (folder / "joints.csv").is_file(), (folder / "feet.csv").is_file()
    if not (has_joints or has_feet):
        _fail("joints.csv", "one of joints.csv or feet.csv is required")
    if has_joints and meta.robot is None:
        _fail("metadata.json", "joints.csv needs a 'robot' section (URDF, IMU frame, feet)")

    if meta.robot is None:
        # No robot section: the feet are the columns of contacts.csv.
        header = read_csv_header(folder / "contacts.csv")
        names = tuple(c for c in header if c != "t")
        if not names:
            _fail("contacts.csv", "no foot columns")
        meta = replace(meta, foot_names=names)
    ctx: dict = {"feet": list(meta.foot_names)}
    log_robot = None
    fixed_at_zero: tuple[str, ...] = ()
    if meta.robot is not None:
        from .robot import RobotModel
        log_robot = RobotModel(meta.robot.urdf, meta.robot.imu_frame, meta.robot.feet)
        ctx["joint_names"] = log_robot.joint_names
        if has_joints:
            header = set(read_csv_header(folder / "joints.csv"))
            missing = [n for n in log_robot.joint_names if n not in header]
            needed = set(log_robot.chain_joint_names())
            lost = [n for n in missing if n in needed]
            if lost:
                _fail("joints.csv", f"missing column (joint '{lost[0]}' is between the IMU frame and a sole)",
                      col=lost[0])
            if missing:                 # off the IMU-sole chains: at their URDF zero
                fixed_at_zero = tuple(missing)
                ctx["joint_names"] = [n for n in log_robot.joint_names if n not in missing]
    if has_feet:
        header = read_csv_header(folder / "feet.csv")
        ctx["feet_quat"] = any(c.endswith("_qw") for c in header)

    contacts_header = read_csv_header(folder / "contacts.csv")
    for c in contacts_header:
        if c != "t" and c not in meta.foot_names:
            _fail("contacts.csv", f"unknown foot name '{c}' (feet: {', '.join(meta.foot_names)})", col=c)

    def opt(cls):
        return _read_stream(folder, cls, ctx) if (folder / cls.FILE).is_file() else None

    log = WalkingLog(
        metadata=meta,
        imu=_read_stream(folder, ImuStream, ctx),
        contacts=_read_stream(folder, ContactStream, ctx),
        surface=opt(SurfaceStream),
        joints=_full_joints(opt(JointStream), log_robot, fixed_at_zero) if has_joints else None,
        feet=opt(FeetStream) if has_feet else None,
        foot_velocity=opt(FootVelocityStream),
        frames=_read_frames(folder) if (folder / FramesStream.FILE).is_file() else None,
        aruco=opt(ArucoStream),
        foot_imu=opt(FootImuStream),
        groundtruth=opt(GroundTruth) if groundtruth else None,
        groundtruth_feet=opt(GroundTruthFeet) if groundtruth else None,
        folder=folder,
    )
    if log.feet is not None:
        _check_missing_in_contact(log.feet, log.contacts, list(meta.foot_names))
    if log.foot_imu is not None and log_robot is not None:
        model = log_robot.model
        for name, frame in meta.robot.foot_imus.frames.items():
            if not model.existFrame(frame):
                _fail("metadata.json", f"key 'robot.foot_imus.frames.{name}': frame '{frame}' not found in "
                      f"{meta.robot.urdf.name}")
            sole = meta.robot.feet[name]
            if model.frames[model.getFrameId(frame)].parentJoint != model.frames[model.getFrameId(sole)].parentJoint:
                _fail("metadata.json", f"key 'robot.foot_imus.frames.{name}': frame '{frame}' is not fixed to the "
                      f"link of the sole '{sole}' (a joint moves one against the other)")
    log._robot = log_robot
    return log


# --------------------------------------------------------------------------- writing

def _fmt(x: float) -> str:
    return repr(float(x))


def write_table(path: Path, header: list[str], t: np.ndarray, data, int_cols: int = 0) -> None:
    """Write `t` and `data` (N, C), or a list of column blocks (N, C_i), under `header` (without 't'); the
    first int_cols columns as integers. Floats are written with repr() so that reading back is exact;
    the file is replaced whole (atomic.py)."""
    t = np.asarray(t, dtype=float)
    blocks = [np.asarray(b, dtype=float).reshape(len(t), len(header) if len(t) == 0 and not isinstance(data, list)
                                                 else -1) for b in (data if isinstance(data, list) else [data])]
    C = sum(b.shape[1] for b in blocks)
    row_format = ",".join(["%r"] + ["%d"] * int_cols + ["%r"] * (C - int_cols)) + "\n"
    with atomic_open(path, "w", newline="") as fh:
        fh.write(",".join(["t", *header]) + "\n")
        for a in range(0, len(t), 20000):            # in chunks: the text of a long log is never held whole
            rows = np.column_stack([t[a:a + 20000]] + [b[a:a + 20000] for b in blocks]).tolist()  # %d: as int()
            fh.write("".join(row_format % tuple(r) for r in rows))


def _metadata_json(meta: Metadata, urdf_name: str | None) -> dict:
    out: dict = {"format": FORMAT_NAME, "version": FORMAT_VERSION}
    if meta.robot is not None:
        out["robot"] = {"urdf": urdf_name, "imu_frame": meta.robot.imu_frame, "feet": dict(meta.robot.feet)}
        fi = meta.robot.foot_imus
        if fi is not None:
            out["robot"]["foot_imus"] = {"frames": dict(fi.frames), "gyro": fi.gyro, "accel": fi.accel}
    out["gravity"] = [float(g) for g in meta.gravity]
    if meta.noise:
        out["noise"] = dict(meta.noise)
    if meta.camera is not None:
        out["camera"] = meta.camera
    if meta.markers is not None:
        out["markers"] = meta.markers
    out.update(meta.extra)
    return out


def write_log(log: WalkingLog, folder: str | Path) -> Path:
    """Write `log` as a walking-log folder (docs/formats.md); the URDF is copied beside metadata.json."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    meta = log.metadata
    urdf_name = None
    if meta.robot is not None:
        urdf_name = meta.robot.urdf.name
        target = folder / urdf_name
        if not target.exists() or not target.samefile(meta.robot.urdf):
            shutil.copyfile(meta.robot.urdf, target)
    with atomic_open(folder / "metadata.json", "w") as fh:
        fh.write(json.dumps(_metadata_json(meta, urdf_name), indent=2) + "\n")
    ctx: dict = {"feet": list(meta.foot_names)}
    if log.joints is not None:
        ctx["joint_names"] = [n for n in log.joints.names if n not in log.joints.fixed_at_zero]
    if log.feet is not None:
        ctx["feet_quat"] = log.feet.quat_base_sole_wxyz is not None
    for s in (log.imu, log.contacts, log.surface, log.joints, log.feet, log.foot_velocity,
              log.aruco, log.foot_imu, log.groundtruth, log.groundtruth_feet):
        if s is not None:
            int_cols = {ContactStream: len(meta.foot_names), ArucoStream: 1}.get(type(s), 0)
            write_table(folder / s.FILE, s.columns(ctx), s.t, s.to_array(ctx), int_cols=int_cols)
    if log.frames is not None:
        with atomic_open(folder / FramesStream.FILE, "w", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(["t", "file"])
            for t, f in zip(log.frames.t.tolist(), log.frames.files):
                w.writerow([repr(t), f])
    return folder


LOG_FILES = ("metadata.json", ImuStream.FILE, JointStream.FILE, FeetStream.FILE, ContactStream.FILE, SurfaceStream.FILE,
             FootVelocityStream.FILE, ArucoStream.FILE, FootImuStream.FILE, GroundTruth.FILE, GroundTruthFeet.FILE,
             FramesStream.FILE, "groundtruth_bias.csv")


def prepare_log_folder(folder: str | Path, force: bool, flag: str = "OUT", inputs: tuple = ()) -> Path:
    """A folder a new log is written into: absent or empty, or (force) with the log files a
    previous log left there removed first (the URDF its metadata.json names and the frames/ folder
    too; anything else is kept), so that no stream of an old log survives beside the new one.
    inputs: the run's sources, which may not lie in it (they would be deleted or overwritten)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise LogFormatError(f"{flag}: {folder} exists and is not a folder")
    real = folder.resolve()
    for src in inputs:
        if src is not None and (Path(src).resolve() == real or real in Path(src).resolve().parents):
            raise LogFormatError(f"{flag}: {folder} holds an input of this run ({src}): write the log elsewhere")
    if not folder.exists() or not any(folder.iterdir()):
        return folder
    if not force:
        raise LogFormatError(f"{flag}: {folder} is not empty (a log is written into a new or empty folder; "
                             "--force replaces the log files in it)")
    try:
        urdf = json.loads((folder / "metadata.json").read_text()).get("robot", {}).get("urdf")
    except (OSError, ValueError, AttributeError):
        urdf = None
    for name in LOG_FILES:
        (folder / name).unlink(missing_ok=True)
    if isinstance(urdf, str) and Path(urdf).name == urdf:
        (folder / urdf).unlink(missing_ok=True)
    if (folder / "frames").is_dir():
        shutil.rmtree(folder / "frames")
    return folder
