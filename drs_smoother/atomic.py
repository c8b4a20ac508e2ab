"""Outputs written whole or not at all: every file goes to a temporary sibling, renamed over the
target only once it is complete (a full disk, an error or an interrupt leave the previous file).

What is not a regular file is written directly and never renamed over: a device, a pipe, a socket,
or a path whose symlinks lead into /dev or /proc (/dev/stdout is a symlink to the process's own
descriptor: renaming over it would replace the system's link, whatever the descriptor points at).
"-" is standard output."""
from __future__ import annotations

import contextlib
import errno
import os
import stat
import sys
import tempfile
from pathlib import Path

STDOUT = "-"


def is_direct(path: str | Path) -> bool:
    """Whether an output goes straight to `path` (module docstring): "-", a device, a pipe, a socket, or a path
    whose symlinks lead into /dev or /proc. A symlink loop is not (the output check says what it is)."""
    if str(path) == STDOUT:
        return True
    p = Path(path).absolute()
    for _ in range(40):
        if str(p).startswith(("/dev/", "/proc/")):
            return True
        if not p.is_symlink():
            break
        p = (p.parent / os.readlink(p)).absolute()
    try:
        return p.exists() and not p.is_file() and not p.is_dir()
    except OSError:
        return False


def _check_reader(path: Path) -> int | None:
    """A pipe with no reader would block the run forever: refuse it in one line. Returns the probe's write
    end (None: not a pipe), for the caller to close only once its own writer has opened the pipe: closing it
    first would give the reader its end of file before the output (it then leaves, and the writer waits)."""
    from .errors import DrsError
    try:
        if not stat.S_ISFIFO(os.stat(path).st_mode):
            return None
        return os.open(path, os.O_WRONLY | os.O_NONBLOCK)
    except OSError as exc:
        if exc.errno == errno.ENXIO:
            raise DrsError(f"{path}: a named pipe with no reader (start the reader first)") from None
        return None


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path in the target's folder; on success it replaces `path` (os.replace),
    on any exception it is removed and `path` is left as it was. A direct output (is_direct) is
    yielded as it is ("-": /dev/stdout)."""
    if is_direct(path):
        path = Path("/dev/stdout") if str(path) == STDOUT else Path(path)
        probe = _check_reader(path)
        try:
            yield path
        finally:
            if probe is not None:
                os.close(probe)
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, path.stat().st_mode & 0o7777 if path.is_file() else 0o666 & ~umask)   # not mkstemp's 0600
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", **kwargs):
    """open() of a temporary sibling that replaces `path` when the block ends without an exception
    ("-": standard output itself)."""
    if str(path) == STDOUT and "b" not in mode:
        yield sys.stdout
        sys.stdout.flush()
        return
    with atomic_path(path) as tmp, open(tmp, mode, **kwargs) as fh:
        yield fh


def check_outputs(outputs: dict[str, str | Path], inputs: list[str | Path] = ()) -> None:
    """Before a run: every output (its setting or flag -> path) is a writable file path, none is an input of the run
    (a file, or a file inside an input folder) or another output; one SettingError naming it otherwise."""
    from .errors import DrsError, SettingError
    from .streams import LOG_FILES
    taken: dict[Path, str] = {}
    protected = set()
    folders = set()
    for src in inputs:
        src = Path(src)
        try:
            src.resolve(strict=False)
        except (RuntimeError, OSError):                   # (Python < 3.13: RuntimeError on a loop)
            raise DrsError(f"{src}: a symlink loop") from None
        if src.is_dir():
            folders.add(src.resolve())
        protected |= {p.resolve() for p in src.iterdir() if p.is_file()} if src.is_dir() else {src.resolve()}
    for flag, path in outputs.items():
        if is_direct(path):                               # "-", /dev/stdout, a pipe: written directly
            continue
        path = Path(path)
        try:
            real = path.resolve(strict=False)
        except (RuntimeError, OSError):                   # (Python < 3.13: RuntimeError on a loop)
            raise SettingError(flag, f"{path}: a symlink loop") from None
        if path.is_dir():
            raise SettingError(flag, f"{path} is a directory (give a file path)")
        if real in protected:
            raise SettingError(flag, f"{path} is an input of this run (it would be overwritten)")
        if real.parent in folders and real.name in LOG_FILES:
            raise SettingError(flag, f"{path} would become the log's own {real.name} (give another name)")
        if real in taken:
            raise SettingError(flag, f"{path} is also the output of {taken[real]}")
        taken[real] = flag
        folder = next((p for p in [real.parent, *real.parent.parents] if p.exists()), None)
        if folder is None or not folder.is_dir() or not os.access(folder, os.W_OK):
            raise SettingError(flag, f"cannot write into {folder or real.parent}")
