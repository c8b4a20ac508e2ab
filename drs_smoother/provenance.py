"""Where an estimate came from: a sidecar EST.json beside each estimate CSV with the source log
(path and a content hash of its input streams), the estimator and its options, and the span
covered; `evaluate` warns when the log it is given is not the estimate's, or is covered only in part."""
from __future__ import annotations

import hashlib
import json
from importlib import metadata as importlib_metadata
from pathlib import Path

import numpy as np

from .atomic import atomic_open
from .streams import LOG_FILES

SIDECAR_FORMAT = "drs-smoother-estimate"
SIDECAR_VERSION = 1
GROUNDTRUTH_FILES = ("groundtruth.csv", "groundtruth_feet.csv", "groundtruth_bias.csv")
SPAN_TOLERANCE_S = 1.0


def sidecar_path(estimate_csv: str | Path) -> Path:
    """EST.csv -> EST.json."""
    return Path(estimate_csv).with_suffix(".json")


def log_fingerprint(log_folder: str | Path) -> str:
    """SHA-256 of the log's input files (metadata.json and every stream an estimator reads; not the
    ground truth), name and content, in a fixed order."""
    h = hashlib.sha256()
    folder = Path(log_folder)
    for name in LOG_FILES:
        path = folder / name
        if name in GROUNDTRUTH_FILES or not path.is_file():
            continue
        h.update(name.encode() + b"\0")
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def write_sidecar(estimate_csv: str | Path, log_folder: str | Path, estimator: str, options: dict,
                  t_s: np.ndarray, messages: list[str] = (), fingerprint: str | None = None) -> Path | None:
    """Write EST.json beside EST.csv (not for an estimate written to a device such as /dev/stdout);
    messages: the notes and warnings the run printed; fingerprint: the log's log_fingerprint as the run read
    it (taken before it was read; default: now)."""
    est = Path(estimate_csv)
    if est.exists() and not est.is_file():
        return None
    record = {"format": SIDECAR_FORMAT, "version": SIDECAR_VERSION,
              "log": str(Path(log_folder).resolve()),
              "log_sha256": fingerprint if fingerprint is not None else log_fingerprint(log_folder),
              "estimator": estimator, "options": options,
              "span_s": [float(t_s[0]), float(t_s[-1])] if len(t_s) else None, "rows": int(len(t_s)),
              "messages": list(messages), "drs_smoother": _version()}
    path = sidecar_path(est)
    with atomic_open(path) as fh:
        json.dump(record, fh, indent=2, default=str)
        fh.write("\n")
    return path


def read_sidecar(estimate_csv: str | Path) -> tuple[dict | None, str | None]:
    """(the sidecar's record, None) or (None, why it cannot be used); (None, None) when there is none."""
    path = sidecar_path(estimate_csv)
    if not path.is_file():
        return None, None
    try:
        record = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return None, f"{path.name}: unreadable ({str(exc).splitlines()[0]}): the estimate's source is not checked"
    if not isinstance(record, dict) or record.get("format") != SIDECAR_FORMAT:
        return None, f"{path.name}: not an estimate sidecar: the estimate's source is not checked"
    return record, None


def estimate_start(estimate_csv: str | Path) -> str | None:
    """The --init an estimate's sidecar records ("" for the command line's own start; None: no sidecar)."""
    record, _ = read_sidecar(estimate_csv)
    options = (record or {}).get("options") if isinstance(record, dict) else None
    if not isinstance(options, dict):
        return None
    init = options.get("init")
    return init if isinstance(init, str) else ""


def estimate_frame(estimate_csv: str | Path) -> dict | None:
    """The relative frame an estimate's sidecar records (None: a world-frame estimate, or no sidecar)."""
    record, _ = read_sidecar(estimate_csv)
    options = (record or {}).get("options")
    frame = options.get("frame") if isinstance(options, dict) else None
    if not (isinstance(frame, dict) and frame.get("frame") == "surface-relative"):
        return None
    t0 = frame.get("t0")
    if not (isinstance(frame.get("foot"), str) and isinstance(t0, (int, float)) and not isinstance(t0, bool)
            and np.isfinite(t0)):
        from .errors import DrsError
        raise DrsError(f"{sidecar_path(estimate_csv).name}: 'options.frame' is not a relative frame (a foot name "
                       "and a time t0 in s): the estimate's frame is unknown")
    return frame


def provenance_warnings(estimate_csv: str | Path, log_folder: str | Path, est_t_s: np.ndarray,
                        log_t_s: np.ndarray, fingerprint: str | None = None) -> list[str]:
    """One line per reason the figures of this estimate against this log may mean little: another
    source log (by content), or an estimate covering only part of the log's IMU span (fingerprint: the
    log's log_fingerprint when the caller has it)."""
    name = Path(estimate_csv).name
    out = []
    record, problem = read_sidecar(estimate_csv)
    if problem:
        out.append(problem)
    elif record is not None and record.get("log_sha256") != (fingerprint or log_fingerprint(log_folder)):
        out.append(f"{name} was made from {record.get('log')} ({record.get('estimator')}), whose input streams "
                   f"differ from {log_folder}'s: the figures compare it with another log")
    if len(est_t_s) and len(log_t_s):
        missed = max(est_t_s[0] - log_t_s[0], 0.0) + max(log_t_s[-1] - est_t_s[-1], 0.0)
        if missed > SPAN_TOLERANCE_S:
            share = 100.0 * (est_t_s[-1] - est_t_s[0]) / max(log_t_s[-1] - log_t_s[0], 1e-12)
            out.append(f"{name} covers {est_t_s[0]:.2f}-{est_t_s[-1]:.2f} s of the log's "
                       f"{log_t_s[0]:.2f}-{log_t_s[-1]:.2f} s ({share:.0f} %): the figures are over that part only")
    return out


def _version() -> str:
    try:
        return importlib_metadata.version("drs-smoother")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"
