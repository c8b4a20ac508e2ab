"""GTSAM's legged CSV logs (the `legged_staircase` example that ships in the gtsam wheel) -> a walking log.

Source folder:
- `metadata.csv`: `key,value_0,...` rows; `foot_names` (required), `dense_contact_stream`
  (must be 1: every contact event lists all feet on the ground), `sequence_name`, ...;
- `imu.csv`: `sample_index, timestamp_s, omega_x..z (rad/s), acc_x..z (m/s^2)`, IMU frame;
- `contacts.csv`: `event_index, timestamp_s, foot_index, foot_name, is_new_contact,
  body_x..z`: one row per foot on the ground per event, the contact point in the body frame.

Written: `imu.csv` as is; `contacts.csv` and `feet.csv` at the event times (1 and the
contact point for the feet listed, 0 and empty cells for the others, the feet.csv rule in
the README); `surface.csv` a static level floor; `metadata.json` without a robot section.
The contact points are moved into the IMU frame with body_P_imu (the IMU's pose in the body
frame), which the source does not record: GTSAM's example uses (0.30, 0, 0.15), identity
rotation (`make_legged_estimator_params`); without `--body-p-imu` the points are taken as
IMU-frame points and the report says so. `is_new_contact` is checked against the event
sequence (disagreements are counted and reported; the flags follow the sequence).
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..errors import LogFormatError
from ..streams import ContactStream, FeetStream, ImuStream, Metadata, WalkingLog
from ..logs import write_log
from .common import ImportReport, check_increasing, imu_frame_points, read_columns, static_floor

IMU_COLUMNS = ["timestamp_s", "omega_x", "omega_y", "omega_z", "acc_x", "acc_y", "acc_z"]
CONTACT_COLUMNS = ["event_index", "timestamp_s", "foot_index", "is_new_contact", "body_x", "body_y", "body_z"]


def read_metadata_csv(path: Path) -> dict:
    """metadata.csv as {key: [values]} (empty trailing cells dropped)."""
    if not path.is_file():
        raise LogFormatError(f"{path}: file not found (a GTSAM legged log has metadata.csv, imu.csv, contacts.csv)")
    try:
        rows = list(csv.reader(path.read_text().splitlines()))
    except UnicodeDecodeError:
        raise LogFormatError(f"{path}: not a text CSV file") from None
    if not rows:
        raise LogFormatError(f"{path}: empty file")
    out = {}
    for r, row in enumerate(rows):
        if not row or not row[0].strip() or (r == 0 and row[0].strip() == "key"):
            continue
        out[row[0].strip()] = [v.strip() for v in row[1:] if v.strip()]
    if not out.get("foot_names"):
        raise LogFormatError(f"{path}: no 'foot_names' row")
    dense = out.get("dense_contact_stream", ["1"])[0]
    if dense != "1":
        raise LogFormatError(f"{path}: dense_contact_stream = {dense}: only dense contact streams "
                             "(every event lists all feet on the ground) can be converted")
    return out


def import_gtsam_legged(src: str | Path, out: str | Path, R_body_imu: np.ndarray | None = None,
                        t_body_imu: np.ndarray | None = None, noise: dict | None = None,
                        gravity=(0.0, 0.0, -9.81)) -> ImportReport:
    """Convert the GTSAM legged log in folder `src` into the walking log `out`."""
    src, out = Path(src), Path(out)
    if not src.is_dir():
        raise LogFormatError(f"{src}: source folder not found")
    meta = read_metadata_csv(src / "metadata.csv")
    names = meta["foot_names"]
    F = len(names)
    report = ImportReport(out)

    imu_path = src / "imu.csv"
    imu, _ = read_columns(imu_path, IMU_COLUMNS)
    t_imu = imu["timestamp_s"]
    check_increasing(t_imu, str(imu_path), "timestamp_s")

    c_path = src / "contacts.csv"
    c, n_rows = read_columns(c_path, CONTACT_COLUMNS, ("foot_name",))
    ev = c["event_index"]
    starts = np.flatnonzero(np.r_[True, ev[1:] != ev[:-1]])
    t_ev = c["timestamp_s"][starts]
    for r in range(n_rows):
        where = f"{c_path}: row {r + 1} (line {r + 2})"
        f = c["foot_index"][r]
        if f != int(f) or not 0 <= f < F:
            raise LogFormatError(f"{where}, column 'foot_index': {f:g} is not a foot index 0..{F - 1}")
        if c["foot_name"][r] != names[int(f)]:
            raise LogFormatError(f"{where}, column 'foot_name': '{c['foot_name'][r]}' but foot {int(f)} "
                                 f"is '{names[int(f)]}' in metadata.csv")
        if c["is_new_contact"][r] not in (0, 1):
            raise LogFormatError(f"{where}, column 'is_new_contact': must be 0 or 1")
    if np.any(np.diff(ev) < 0):
        r = int(np.flatnonzero(np.diff(ev) < 0)[0]) + 1
        raise LogFormatError(f"{c_path}: row {r + 1} (line {r + 2}), column 'event_index': "
                             f"{ev[r]:g} after {ev[r - 1]:g}; rows are never reordered")
    event_of_row = np.cumsum(np.r_[True, ev[1:] != ev[:-1]]) - 1
    same_t = c["timestamp_s"] == t_ev[event_of_row]
    if not same_t.all():
        r = int(np.flatnonzero(~same_t)[0])
        raise LogFormatError(f"{c_path}: row {r + 1} (line {r + 2}), column 'timestamp_s': differs from the "
                             f"first row of event {ev[r]:g}")
    bad = np.flatnonzero(np.diff(t_ev) <= 0)
    if len(bad):
        r = int(starts[bad[0] + 1])
        raise LogFormatError(f"{c_path}: row {r + 1} (line {r + 2}), column 'timestamp_s': event {ev[r]:g} at "
                             f"{float(t_ev[bad[0] + 1])!r} s is not after the previous event; rows are never reordered")

    if R_body_imu is None:
        R_body_imu, t_body_imu = np.eye(3), np.zeros(3)
        report.notes.append("no --body-p-imu: contact points taken as IMU-frame points "
                            "(GTSAM's staircase example uses 0.30,0,0.15)")
    flags = np.zeros((len(t_ev), F), dtype=bool)
    p = np.full((len(t_ev), F, 3), np.nan)
    body = np.stack([c["body_x"], c["body_y"], c["body_z"]], axis=1)
    new_disagree = 0
    for r in range(n_rows):
        k, f = event_of_row[r], int(c["foot_index"][r])
        if flags[k, f]:
            raise LogFormatError(f"{c_path}: row {r + 1} (line {r + 2}): foot '{names[f]}' listed twice in "
                                 f"event {ev[r]:g}")
        flags[k, f] = True
        p[k, f] = imu_frame_points(body[r], R_body_imu, t_body_imu)
        was_down = flags[k - 1, f] if k > 0 else True      # feet on the ground at the first event are not new
        new_disagree += int(bool(c["is_new_contact"][r]) != (not was_down))
    skipped = int(np.sum(np.diff(ev[starts]) > 1))
    if skipped:
        report.notes.append(f"{skipped} gaps in event_index (events without listed contacts have no "
                            "timestamp here and are not written)")
    if new_disagree:
        report.notes.append(f"is_new_contact disagrees with the event sequence at {new_disagree} rows "
                            "(the written flags follow the sequence)")
    if t_ev[0] < t_imu[0] or t_ev[-1] > t_imu[-1]:
        report.notes.append("contact events outside the IMU's time span")

    extra = {"source": {"format": "gtsam-legged", "folder": str(src.resolve()),
                        "sequence_name": (meta.get("sequence_name") or [""])[0],
                        "body_P_imu_translation": [float(x) for x in t_body_imu],
                        "body_P_imu_rotation": np.asarray(R_body_imu, float).tolist()}}
    log = WalkingLog(
        metadata=Metadata(foot_names=tuple(names), gravity=np.asarray(gravity, float), noise=dict(noise or {}),
                          extra=extra),
        imu=ImuStream(t_imu, np.stack([imu["omega_x"], imu["omega_y"], imu["omega_z"]], axis=1),
                      np.stack([imu["acc_x"], imu["acc_y"], imu["acc_z"]], axis=1)),
        contacts=ContactStream(t_ev, flags),
        surface=static_floor(min(t_imu[0], t_ev[0]), max(t_imu[-1], t_ev[-1])),
        feet=FeetStream(t_ev, p, None),
    )
    write_log(log, out)
    report.counts = {"IMU samples": len(t_imu), "contact events": len(t_ev), "feet": F,
                     "contact rows": n_rows}
    return report
