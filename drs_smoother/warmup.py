"""The compiled core built in the background, once: `python -m drs_smoother.warmup`.

A first run on a short log interprets the core (numba_cache.interpret_uncompiled) and starts this in a process
of its own, at low priority (`start`): it runs `filter` (both bias models) and the batch `smooth` on a 2 s
simulated walk in a temporary folder, which compiles into numba's cache what those commands use, so that the
next command loads it in about a second; in one process (no compile_plan helper: the interpreted command has the
other core). A lock file beside the temporary files keeps it to one at a time.
"""
from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import tempfile
from pathlib import Path

STARTED: list[int] = []          # the pid of the warm-up this process started (start)
_USER = os.getuid() if hasattr(os, "getuid") else 0
LOCK = Path(tempfile.gettempdir()) / f"drs-smoother-warmup-{_USER}.pid"
COMPILE_LOCK = Path(tempfile.gettempdir()) / f"drs-smoother-compile-{_USER}.lock"


@contextlib.contextmanager
def compile_lock():
    """Held by the one process that compiles the core while others that need it wait for its cache (a study's
    workers): an exclusive lock (flock) on a file beside the temporary files, released when the holder ends
    even if it fails; no lock where the platform has no flock."""
    try:
        import fcntl
    except ImportError:                      # (Windows: each process compiles for itself, as before)
        yield
        return
    with open(COMPILE_LOCK, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def running() -> int | None:
    """The pid of a warm-up that is running (its lock file names a live process), else None."""
    try:
        pid = int(LOCK.read_text().strip())
        os.kill(pid, 0)
        return pid
    except (OSError, ValueError):
        return None


def start() -> int | None:
    """Start the warm-up in the background (detached, nice 10, output discarded) unless one is running or
    DRS_SMOOTHER_NO_WARMUP is set; returns its pid (or the running one's), None when not started."""
    if os.environ.get("DRS_SMOOTHER_NO_WARMUP"):
        return None
    pid = running()
    if pid is not None:
        return pid
    # one compiling process (no compile_plan helper): the interpreted command runs on the other core, which a
    # second compiling process would share (the first filter on a 2 s log took 14-19 s instead of 10 beside two)
    env = {**{k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"}, "DRS_SMOOTHER_NO_PLAN": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "drs_smoother.warmup"], env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                            preexec_fn=(lambda: os.nice(10)) if hasattr(os, "nice") else None)
    STARTED.append(proc.pid)
    return proc.pid


def main() -> int:
    """Compile by running the commands (module docstring); the lock file held meanwhile."""
    if running() not in (None, os.getpid()):
        return 0
    LOCK.write_text(f"{os.getpid()}\n")
    try:
        from .cli import main as cli
        with tempfile.TemporaryDirectory(prefix="drs-smoother-warmup-") as tmp, \
                contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            log = Path(tmp) / "walk"
            for argv in (["simulate", str(log), "--duration", "2", "--seed", "1"],
                         ["filter", str(log), "-o", str(Path(tmp) / "f.csv")],
                         ["smooth", str(log), "-o", str(Path(tmp) / "s.csv"), "--mode", "batch", "--no-cov"]):
                if cli(argv) != 0:
                    return 1
        return 0
    finally:
        with contextlib.suppress(OSError):
            if running() == os.getpid():
                LOCK.unlink()


if __name__ == "__main__":
    sys.exit(main())
