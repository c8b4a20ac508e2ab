"""The CSV primitives of the log format: numeric tables read strictly (a one-line LogFormatError naming
the file, the row and the column) and written exactly (repr floats, replaced whole)."""
from __future__ import annotations

import csv
import io
import warnings
from pathlib import Path

import numpy as np

from .atomic import atomic_open
from .errors import LogFormatError


def fail_at(src: str, msg: str, row: int | None = None, col: str | None = None):
    """Raise the LogFormatError of src at a 0-based data row and a column: 'src: row R (line L), column 'C': msg'."""
    where = "".join([f": row {row + 1} (line {row + 2})" if row is not None else "",
                     f", column '{col}'" if col is not None and row is not None else
                     (f": column '{col}'" if col is not None else "")])
    raise LogFormatError(f"{src}{where}: {msg}")


def read_csv_text(path: Path, quoting: int = csv.QUOTE_MINIMAL):
    """Header list and data rows (list of lists of str) of a CSV file (a regular file: a FIFO would block
    the read until something writes it, a device never ends); quoting: csv's (QUOTE_NONE: a quote is a
    character of its cell, as a table of numbers reads it)."""
    _require_regular(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        fail_at(path.name, "not a text CSV file")
    text = text.removeprefix("\ufeff")                   # a UTF-8 byte-order mark: not data
    rows = list(csv.reader(io.StringIO(text), quoting=quoting))
    if rows and quoting == csv.QUOTE_NONE:               # the header's names as csv reads them (quotes removed)
        rows[0] = next(csv.reader([text.split("\n", 1)[0]]), [])
    header = _checked_header(path, rows[0] if rows else [])
    data = [r for r in rows[1:] if r and any(c.strip() for c in r)]
    if len(data) != len([r for r in rows[1:] if r]):
        blank = next(i for i, r in enumerate(rows[1:]) if r and not any(c.strip() for c in r))
        fail_at(path.name, "blank row", row=blank)
    return header, data


def _require_regular(path: Path) -> None:
    """A FIFO would block the read until something writes it, a device never ends: refused in one line."""
    if path.exists() and not path.is_file():
        fail_at(path.name, f"{path} is not a regular file (a FIFO, a device or a folder): give the file itself")


def read_csv_header(path: Path) -> list[str]:
    """The header row of a CSV file, checked as read_csv_text checks it, without reading the rest."""
    _require_regular(path)
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            first = fh.readline()
    except UnicodeDecodeError:
        fail_at(path.name, "not a text CSV file")
    return _checked_header(path, next(csv.reader([first.removeprefix("\ufeff")]), []))


def _checked_header(path: Path, cells: list[str]) -> list[str]:
    if not any(c.strip() for c in cells):
        fail_at(path.name, "empty file (a header row is required)")
    header = [c.strip() for c in cells]
    if len(set(header)) != len(header):
        dup = next(c for c in header if header.count(c) > 1)
        fail_at(path.name, "duplicate column", col=dup)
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
                fail_at(src, "missing column", col=c)
        wanted = ["t"] + required + [c for c in nan_ok if c in header]
        out = out[:, [header.index(c) for c in wanted]]
        _check_finite(out, wanted, src, nan_ok, missing_ok)
        return header if not nan_ok else wanted, out[:, 0], out[:, 1:]
    header, rows = read_csv_text(path, csv.QUOTE_NONE)       # a quoted cell is no number ('""0' is not 0)
    if missing_ok:
        rows = [[c if c.strip() else "nan" for c in row] for row in rows]
    for c in ["t"] + required:
        if c not in header:
            fail_at(src, "missing column", col=c)
    if not rows:
        fail_at(src, "no data rows")
    wanted = ["t"] + required + [c for c in nan_ok if c in header]
    idx = [header.index(c) for c in wanted]
    for r, row in enumerate(rows):
        if len(row) != len(header):
            fail_at(src, f"{len(row)} fields, the header has {len(header)}", row=r)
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
                    fail_at(src, f"not a number: '{row[k].strip()}'", row=r, col=header[k])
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
        fail_at(src, f"not a finite number ({out[r, j]})", row=r, col=wanted[j])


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
        fail_at(src, f"time must be {rel} (t = {float(t[r])!r} after {float(t[r - 1])!r})", row=r, col="t")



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
