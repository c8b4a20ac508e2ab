"""The walking-log folder of docs/formats.md (version 1): read, validate, write.

`read_log` validates everything the format promises and returns a `WalkingLog` (streams.py), raising
a one-line `LogFormatError` naming the file, the row (1-based data row and the file's line number)
and the column; `write_log` writes the same folder back. Quaternions within QUAT_NORM_TOL of unit
norm are normalised on read; any further off is an error. Unknown files and unknown extra columns
are ignored.
"""
from __future__ import annotations

import csv
import json
import re
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np

from .atomic import atomic_open
from .errors import LogFormatError
from .streams import (FootImuSpec, RobotSpec, Metadata, ImuStream, JointStream, FeetStream, ContactStream,
                      SurfaceStream, FootVelocityStream, FootImuStream, ArucoStream, GroundTruth,
                      GroundTruthFeet, FramesStream, FootForceStream, FootWrenchStream, WalkingLog, LOG_FILES, FORMAT_NAME, FORMAT_VERSION, QUAT_NORM_TOL,
                      DEFAULT_GRAVITY, NOISE_KEYS, WXYZ)
from .tables import (fail_at, read_csv_text, read_csv_header, read_numeric, check_time, write_table)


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
    FootWrenchStream: re.compile(r"^(.+)_(fx|fy|fz|tx|ty|tz)$"),
    FootVelocityStream: re.compile(r"^(.+)_(vx|vy|vz)$"),
    GroundTruthFeet: re.compile(r"^(.+)_(px|py|pz)$"),
}




def _check_quaternions(a: np.ndarray, cols: list[str], groups: list[list[str]], src: str):
    for g in groups:
        j = [cols.index(c) for c in g]
        n = np.linalg.norm(a[:, j], axis=1)
        bad = np.flatnonzero(np.abs(n - 1) > QUAT_NORM_TOL)
        if len(bad):
            fail_at(src, f"quaternion norm {n[bad[0]]:.6f} is not 1 (tolerance {QUAT_NORM_TOL:g})",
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
            fail_at(src, f"unknown foot name '{m.group(1)}' (feet: {', '.join(meta['feet'])})", col=c)


def _check_missing_feet(a: np.ndarray, cols: list[str], feet: list[str], src: str) -> None:
    """A foot's values in feet.csv are missing together (all its columns) or not at all."""
    for f in feet:
        j = [k for k, c in enumerate(cols) if c.startswith(f + "_")]
        miss = np.isnan(a[:, j])
        part = np.flatnonzero(miss.any(axis=1) & ~miss.all(axis=1))
        if len(part):
            r = part[0]
            odd_empty = miss[r].sum() <= (~miss[r]).sum()     # name the cell that differs from most of the foot's
            col = cols[j[int(np.flatnonzero(miss[r] if odd_empty else ~miss[r])[0])]]
            what = "empty while foot '{}' has values in" if odd_empty else "foot '{}' has missing values in"
            fail_at(src, what.format(f) + " other columns of this row; a foot out of contact leaves all its columns "
                    "empty", row=r, col=col)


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
        fail_at(FeetStream.FILE, f"foot '{names[f]}' is missing while contacts.csv says it is in contact "
                               f"(contacts.csv row {idx[r] + 1}, t = {float(contacts.t[idx[r]])!r})", row=r,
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
        fail_at(src, f"{float(a[r, j])!r} is not a plausible {what}: beyond +-{limit:g}", row=int(r), col=cols[j])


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
            fail_at(cls.FILE, f"the median interval is {step:g} s: time stamps must be in seconds{hint}", col="t")
    if cls in _QUAT_GROUPS:
        _check_quaternions(a, cls.columns(meta), _QUAT_GROUPS[cls](meta), cls.FILE)
    return cls.from_array(t, a, meta, cls.FILE)


def _read_frames(folder: Path) -> FramesStream:
    src = FramesStream.FILE
    header, rows = read_csv_text(folder / src)
    for c in ("t", "file"):
        if c not in header:
            fail_at(src, "missing column", col=c)
    it, jf = header.index("t"), header.index("file")
    t = np.empty(len(rows))
    files = []
    for r, row in enumerate(rows):
        if len(row) != len(header):
            fail_at(src, f"{len(row)} fields, the header has {len(header)}", row=r)
        try:
            t[r] = float(row[it])
        except ValueError:
            fail_at(src, f"not a number: '{row[it]}'", row=r, col="t")
        if not np.isfinite(t[r]):
            fail_at(src, f"not a finite number ({t[r]})", row=r, col="t")
        if not row[jf].strip():
            fail_at(src, "empty file name", row=r, col="file")
        files.append(row[jf].strip())
    if not rows:
        fail_at(src, "no data rows")
    check_time(t, src, strict=True)
    return FramesStream(t, tuple(files))


def _get(d: dict, key: str, kind, src="metadata.json", where=""):
    if key not in d:
        fail_at(src, f"missing key '{where}{key}'")
    if not isinstance(d[key], kind):
        fail_at(src, f"key '{where}{key}' must be {getattr(kind, '__name__', kind)}")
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
        fail_at("metadata.json", "key 'robot.foot_imus' must be an object")
    frames = _get(raw, "frames", dict, where="robot.foot_imus.")
    for name, frame in frames.items():
        if name not in feet:
            fail_at("metadata.json", f"key 'robot.foot_imus.frames': unknown foot '{name}' (feet: {', '.join(feet)})")
        if not isinstance(frame, str):
            fail_at("metadata.json", f"key 'robot.foot_imus.frames.{name}' must be a URDF frame name")
    if set(frames) != set(feet):
        missing = [f for f in feet if f not in frames]
        fail_at("metadata.json", f"key 'robot.foot_imus.frames': no IMU frame for foot '{missing[0]}'")
    dens = {}
    for key in ("gyro", "accel"):
        v = raw.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
            fail_at("metadata.json", f"key 'robot.foot_imus.{key}' must be a non-negative number, got {v!r}")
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
        fail_at(str(path), "required file missing")
    try:
        raw = json.loads(path.read_text(), object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise LogFormatError(f"metadata.json: line {exc.lineno}, column {exc.colno}: invalid JSON ({exc.msg})") from None
    if not isinstance(raw, dict):
        fail_at("metadata.json", "must be a JSON object")
    if raw.get("format") != FORMAT_NAME:
        fail_at("metadata.json", f"key 'format' must be '{FORMAT_NAME}', got {raw.get('format')!r}")
    if raw.get("version") != FORMAT_VERSION:
        v = raw.get("version")
        kind = f" (a {type(v).__name__}; the version is the number {FORMAT_VERSION})" if not isinstance(v, int) else ""
        fail_at("metadata.json", f"key 'version': unsupported version {v!r}{kind}; this reader reads {FORMAT_VERSION}")
    robot = None
    if "robot" in raw:
        r = _get(raw, "robot", dict)
        feet = _get(r, "feet", dict, where="robot.")
        if not feet or not all(isinstance(v, str) for v in feet.values()):
            fail_at("metadata.json", "key 'robot.feet' must map foot names to URDF frame names")
        robot = RobotSpec(urdf=(folder / _get(r, "urdf", str, where="robot.")).resolve(),
                          imu_frame=_get(r, "imu_frame", str, where="robot."), feet=dict(feet),
                          foot_imus=_foot_imus(r["foot_imus"], feet) if "foot_imus" in r else None)
    gravity = raw.get("gravity", list(DEFAULT_GRAVITY))
    if not (isinstance(gravity, list) and len(gravity) == 3 and all(isinstance(g, (int, float)) for g in gravity)):
        fail_at("metadata.json", "key 'gravity' must be a list of 3 numbers")
    noise = raw.get("noise", {})
    if not isinstance(noise, dict):
        fail_at("metadata.json", "key 'noise' must be an object")
    for k, v in noise.items():
        if k not in NOISE_KEYS:
            fail_at("metadata.json", f"unknown key 'noise.{k}' (known: {', '.join(NOISE_KEYS)})")
        if not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
            fail_at("metadata.json", f"key 'noise.{k}' must be a non-negative number, got {v!r}")
    feet_names = tuple(robot.feet) if robot else ()
    known = {"format", "version", "robot", "gravity", "noise", "camera", "markers"}
    return Metadata(foot_names=feet_names, robot=robot, gravity=np.array(gravity, dtype=float),
                    noise={k: float(v) for k, v in noise.items()}, camera=raw.get("camera"),
                    markers=raw.get("markers"), extra={k: v for k, v in raw.items() if k not in known})


def read_log(folder: str | Path, groundtruth: bool = True) -> WalkingLog:
    """Read and validate a walking-log folder; raises LogFormatError on any violation. groundtruth=False
    leaves the ground-truth files unread (an estimator's run: less memory and time on long logs)."""
    folder = Path(folder)
    if folder.is_dir():
        for name in LOG_FILES:
            if (folder / name).exists() and not (folder / name).is_file():
                fail_at(name, f"{folder / name} is not a regular file (a FIFO, a device or a folder): the log's "
                              "files are read whole")
    meta = _read_metadata(folder)
    has_foot_imu = (folder / FootImuStream.FILE).is_file()
    force_file = next((c.FILE for c in (FootForceStream, FootWrenchStream) if (folder / c.FILE).is_file()), None)
    flags_file = ContactStream.FILE if (folder / ContactStream.FILE).is_file() or force_file is None else force_file
    for name in ("imu.csv", flags_file) + (() if has_foot_imu else ("surface.csv",)):
        if not (folder / name).is_file():
            fail_at(name, "required file missing" if name not in ("surface.csv", "contacts.csv") else
                  "required file missing (only a log with foot_imu.csv may leave it out)" if name == "surface.csv"
                  else "required file missing (or foot_force.csv or foot_wrench.csv, to make the flags from)")
    if has_foot_imu and (meta.robot is None or meta.robot.foot_imus is None):
        fail_at("metadata.json", "foot_imu.csv needs 'robot.foot_imus' (each foot IMU's URDF frame and noise)")
    has_joints, has_feet = (folder / "joints.csv").is_file(), (folder / "feet.csv").is_file()
    if not (has_joints or has_feet):
        fail_at("joints.csv", "one of joints.csv or feet.csv is required")
    if has_joints and meta.robot is None:
        fail_at("metadata.json", "joints.csv needs a 'robot' section (URDF, IMU frame, feet)")

    if meta.robot is None:
        # No robot section: the feet are the columns of contacts.csv (or foot_force.csv).
        header = read_csv_header(folder / flags_file)
        names = tuple(c for c in header if c != "t")
        if not names:
            fail_at(flags_file, "no foot columns")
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
                fail_at("joints.csv", f"missing column (joint '{lost[0]}' is between the IMU frame and a sole)",
                      col=lost[0])
            if missing:                 # off the IMU-sole chains: at their URDF zero
                fixed_at_zero = tuple(missing)
                ctx["joint_names"] = [n for n in log_robot.joint_names if n not in missing]
    if has_feet:
        header = read_csv_header(folder / "feet.csv")
        # any orientation column asks for all four (a missing one is then named)
        ctx["feet_quat"] = any(c.endswith(("_qw", "_qx", "_qy", "_qz")) for c in header)

    for name in (ContactStream.FILE, FootForceStream.FILE):
        if not (folder / name).is_file():
            continue
        for c in read_csv_header(folder / name):
            if c != "t" and c not in meta.foot_names:
                fail_at(name, f"unknown foot name '{c}' (feet: {', '.join(meta.foot_names)})", col=c)

    def opt(cls):
        return _read_stream(folder, cls, ctx) if (folder / cls.FILE).is_file() else None

    wrench = opt(FootWrenchStream)
    forces, trigger = opt(FootForceStream), None
    forces_file = FootForceStream.FILE
    if forces is None and wrench is not None:           # the normal forces are the wrenches' force z
        forces, forces_file = wrench.normal_force(), FootWrenchStream.FILE
    if flags_file == ContactStream.FILE:
        contacts = _read_stream(folder, ContactStream, ctx)
    else:
        from .contact_forces import flags_from_forces
        contacts, trigger = flags_from_forces(forces, meta.extra.get("contact_force"), forces_file)
    log = WalkingLog(
        metadata=meta,
        imu=_read_stream(folder, ImuStream, ctx),
        contacts=contacts,
        foot_force=forces,
        foot_wrench=wrench,
        contact_trigger=trigger,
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
                fail_at("metadata.json", f"key 'robot.foot_imus.frames.{name}': frame '{frame}' not found in "
                      f"{meta.robot.urdf.name}")
            sole = meta.robot.feet[name]
            if model.frames[model.getFrameId(frame)].parentJoint != model.frames[model.getFrameId(sole)].parentJoint:
                fail_at("metadata.json", f"key 'robot.foot_imus.frames.{name}': frame '{frame}' is not fixed to the "
                      f"link of the sole '{sole}' (a joint moves one against the other)")
    log._robot = log_robot
    return log


# --------------------------------------------------------------------------- writing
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
    # flags made from foot_force.csv (log.contact_trigger) stay made from it: no contacts.csv is written
    contacts = log.contacts if log.contact_trigger is None else None
    # normal forces that are the wrenches' force z stay derived from foot_wrench.csv
    forces = log.foot_force
    if forces is not None and log.foot_wrench is not None and _same_forces(forces, log.foot_wrench.normal_force()):
        forces = None
    for s in (log.imu, contacts, log.surface, log.joints, log.feet, log.foot_velocity,
              log.aruco, log.foot_imu, forces, log.foot_wrench, log.groundtruth, log.groundtruth_feet):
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




def _same_forces(a: FootForceStream, b: FootForceStream) -> bool:
    return np.array_equal(a.t, b.t) and np.array_equal(a.force_n, b.force_n)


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
