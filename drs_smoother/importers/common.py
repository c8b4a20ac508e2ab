"""What the importers share: strict CSV columns, pose and noise flags, a static floor, the report."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DrsError, LogFormatError
from ..lie import quat_wxyz_to_rotation
from ..streams import NOISE_KEYS, SurfaceStream
from ..tables import plain_number_text, read_csv_text


@dataclass
class ImportReport:
    """What an importer wrote and what it noticed in the source (printed by the CLI)."""

    out: Path
    counts: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        return ", ".join(f"{v} {k}" for k, v in self.counts.items())


def read_columns(path: Path, numeric: list[str], text: tuple[str, ...] = ()) -> tuple[dict, int]:
    """The named columns of a CSV file: numeric ones as float64 arrays (finite), text ones as lists.

    Errors name the file, the 1-based data row (and line) and the column."""
    if not path.is_file():
        raise LogFormatError(f"{path}: file not found")
    header, rows = read_csv_text(path)
    for c in [*numeric, *text]:
        if c not in header:
            raise LogFormatError(f"{path}: missing column '{c}' (columns: {', '.join(header)})")
    if not rows:
        raise LogFormatError(f"{path}: no data rows")
    out: dict = {}
    for r, row in enumerate(rows):
        if len(row) != len(header):
            raise LogFormatError(f"{path}: row {r + 1} (line {r + 2}): {len(row)} fields, the header has {len(header)}")
    for c in numeric:
        k = header.index(c)
        vals = np.empty(len(rows))
        for r, row in enumerate(rows):
            try:
                vals[r] = float(row[k])
            except ValueError:
                raise LogFormatError(f"{path}: row {r + 1} (line {r + 2}), column '{c}': "
                                     f"not a number: '{row[k].strip()}'") from None
            if not np.isfinite(vals[r]):
                raise LogFormatError(f"{path}: row {r + 1} (line {r + 2}), column '{c}': not a finite number")
        out[c] = vals
    for c in text:
        k = header.index(c)
        out[c] = [row[k].strip() for row in rows]
    return out, len(rows)


def check_increasing(t: np.ndarray, src: str, what: str = "timestamp") -> None:
    """Strictly increasing times, else a one-line error naming the first offending row."""
    bad = np.flatnonzero(np.diff(t) <= 0)
    if len(bad):
        r = bad[0] + 1
        raise LogFormatError(f"{src}: row {r + 1} (line {r + 2}): {what} {float(t[r])!r} does not increase "
                             f"(previous {float(t[r - 1])!r}); rows are never reordered")


def parse_pose(text: str, flag: str) -> tuple[np.ndarray, np.ndarray]:
    """'x,y,z' or 'x,y,z,qw,qx,qy,qz' -> (R, t): a frame's pose in another (Hamilton quaternion)."""
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise DrsError(f"{flag}: expected 'x,y,z' or 'x,y,z,qw,qx,qy,qz', got '{text}'") from None
    if len(vals) not in (3, 7) or not np.all(np.isfinite(vals)):
        raise DrsError(f"{flag}: expected 3 or 7 finite numbers, got '{text}'")
    t = np.array(vals[:3])
    if len(vals) == 3:
        return np.eye(3), t
    q = np.array(vals[3:])
    if abs(np.linalg.norm(q) - 1) > 1e-3:
        raise DrsError(f"{flag}: quaternion norm {np.linalg.norm(q):.6f} is not 1")
    return quat_wxyz_to_rotation(q / np.linalg.norm(q)), t


def parse_noise(text: str | None, flag: str = "--noise") -> dict:
    """'gyro=8e-4,accel=0.02' -> metadata.json noise entries (docs/formats.md keys)."""
    if not text:
        return {}
    out = {}
    for item in text.split(","):
        key, _, value = item.partition("=")
        key = key.strip()
        if key in out:
            raise DrsError(f"{flag}: '{key}' given twice")
        if key not in NOISE_KEYS:
            raise DrsError(f"{flag}: unknown noise key '{key}' (known: {', '.join(NOISE_KEYS)})")
        try:
            if not plain_number_text(value.strip()):
                raise ValueError
            out[key] = float(value)
        except ValueError:
            raise DrsError(f"{flag}: '{item}' is not key=number") from None
        if not np.isfinite(out[key]) or out[key] < 0:
            raise DrsError(f"{flag}: '{key}' must be a non-negative number")
    return out


def static_floor(t0: float, t1: float) -> SurfaceStream:
    """surface.csv of a stationary level floor: the identity at each end (docs/formats.md)."""
    t = np.array([t0, t1]) if t1 > t0 else np.array([t0, t0 + 1e-6])
    zero = np.zeros((2, 3))
    return SurfaceStream(t, zero.copy(), np.tile([1.0, 0, 0, 0], (2, 1)), zero.copy(), zero.copy())


def imu_frame_points(p_body: np.ndarray, R_body_imu: np.ndarray, t_body_imu: np.ndarray) -> np.ndarray:
    """Points given in the body frame, expressed in the IMU frame: R_bi^T (p_b - t_bi)."""
    return (np.asarray(p_body) - t_body_imu) @ R_body_imu
