"""Outputs written whole or not at all: every file goes to a temporary sibling, renamed over the
target only once it is complete (a full disk, an error or an interrupt leave the previous file)."""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path in the target's folder; on success it replaces `path` (os.replace),
    on any exception it is removed and `path` is left as it was."""
    path = Path(path)
    if path.exists() and not path.is_file() and not path.is_dir():      # /dev/stdout, a pipe: written directly
        yield path
        return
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
    """open() of a temporary sibling that replaces `path` when the block ends without an exception."""
    with atomic_path(path) as tmp, open(tmp, mode, **kwargs) as fh:
        yield fh


def check_outputs(outputs: dict[str, str | Path], inputs: list[str | Path] = ()) -> None:
    """Before a run: every output (flag -> path) is a writable file path, none is an input of the run
    (a file, or a file inside an input folder) or another output; one DrsError line otherwise."""
    from .errors import DrsError
    from .logs import LOG_FILES
    taken: dict[Path, str] = {}
    protected = set()
    folders = set()
    for src in inputs:
        src = Path(src)
        if src.is_dir():
            folders.add(src.resolve())
        protected |= {p.resolve() for p in src.iterdir() if p.is_file()} if src.is_dir() else {src.resolve()}
    for flag, path in outputs.items():
        path = Path(path)
        real = path.resolve()
        if path.is_dir():
            raise DrsError(f"{flag}: {path} is a directory (give a file path)")
        if path.exists() and not path.is_file():          # /dev/stdout, a pipe
            continue
        if real in protected:
            raise DrsError(f"{flag}: {path} is an input of this run (it would be overwritten)")
        if real.parent in folders and real.name in LOG_FILES:
            raise DrsError(f"{flag}: {path} would become the log's own {real.name} (give another name)")
        if real in taken:
            raise DrsError(f"{flag}: {path} is also the output of {taken[real]}")
        taken[real] = flag
        folder = next((p for p in [real.parent, *real.parent.parents] if p.exists()), None)
        if folder is None or not folder.is_dir() or not os.access(folder, os.W_OK):
            raise DrsError(f"{flag}: cannot write into {folder or real.parent}")
