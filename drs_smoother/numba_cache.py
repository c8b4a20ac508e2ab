"""Keep numba's on-disk cache of the compiled core consistent with its sources.

numba (`cache=True`) checks a cached function against its own file's time stamp only, not against
the compiled functions it calls from other files: after an edit of inekf/kernel.py, the event loop
of engine.py would still load its cached copy with the old kernel inlined. So before the first
compiled function is defined (the package's modules take `njit` from here) the sources of every
module with compiled functions are hashed and, when the hash differs from the one recorded beside
the cache, the package's cache files are removed (the next run recompiles). `import drs_smoother`
itself does nothing of this.

A process may instead run the compiled core as plain Python (`interpret_uncompiled`, before the first compiled
function is defined: `njit` then returns the function itself): the command line does so for the first run on a
short log, while a background process fills the cache (warmup.py), so that a first run takes seconds, not the
minutes of the compile. The results are the compiled code's (the same NumPy operations; tested).
"""
from __future__ import annotations

import hashlib
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
STAMP = PACKAGE / "__pycache__" / "numba-sources.sha1"


def sources_digest() -> str:
    """SHA-1 of the package's modules that define compiled (njit) functions and of every module of
    inekf/ (the loop's data layout, registers.py and events.py, is frozen into the compiled code)."""
    h = hashlib.sha1()
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_bytes()
        if b"@njit" in text or path.parent.name == "inekf":
            h.update(path.relative_to(PACKAGE).as_posix().encode() + b"\0" + text)
    return h.hexdigest()


def invalidate_if_sources_changed() -> bool:
    """Remove the package's numba cache files when the compiled sources changed since they were
    written; True when it did. Silent when the package folder is read-only (numba then caches
    elsewhere or not at all)."""
    digest = sources_digest()
    try:
        if STAMP.is_file() and STAMP.read_text().strip() == digest:
            return False
        for f in [*PACKAGE.rglob("*.nbi"), *PACKAGE.rglob("*.nbc")]:
            f.unlink(missing_ok=True)
        STAMP.parent.mkdir(exist_ok=True)
        STAMP.write_text(digest + "\n")
    except OSError:
        return False
    return True


_checked = False
_interpreted = False
# the compiled function whose cache entry stands for the core's (the event loop; engine.py)
CORE = ("inekf", "engine.py", "_apply_events_builtin")


def interpret_uncompiled() -> bool:
    """From now on `njit` returns plain Python functions (module docstring); False (nothing changed) when a
    compiled function was already defined in this process."""
    global _interpreted
    if _checked:
        return False
    _interpreted = True
    return True


def interpreted() -> bool:
    """Whether this process runs the compiled core as plain Python (interpret_uncompiled)."""
    return _interpreted


def _cache_dirs() -> list[Path]:
    """Where numba looks for the core's cache files: NUMBA_CACHE_DIR when set, else beside the sources (or, for
    a read-only install, the user-wide cache folder)."""
    import os
    if os.environ.get("NUMBA_CACHE_DIR"):
        return [Path(os.environ["NUMBA_CACHE_DIR"])]
    home = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "numba"
    return [PACKAGE / CORE[0] / "__pycache__", home]


def core_is_cached() -> bool:
    """Whether numba's cache holds the event loop for the current sources (its index file, named by numba after
    the function's module, name, first line and Python version), without defining any compiled function."""
    import re
    import sys
    if invalidate_if_sources_changed():
        return False
    source = (PACKAGE / CORE[0] / CORE[1]).read_text()
    match = re.search(rf"^def {CORE[2]}\(", source, re.M)
    if match is None:
        return False
    line = source.count("\n", 0, match.start()) + 1
    name = f"{Path(CORE[1]).stem}.{CORE[2]}-{line}.py{sys.version_info[0]}{sys.version_info[1]}.nbi"
    return any(next(d.rglob(name), None) is not None for d in _cache_dirs() if d.is_dir())


def njit(*args, **kwargs):
    """numba.njit, after invalidate_if_sources_changed (once per process, before the first compiled function
    is defined: numba loads a cached function when it is first called); the function itself when the process
    interprets (interpret_uncompiled)."""
    global _checked
    if _interpreted:
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]
        return lambda fn: fn
    if not _checked:
        _checked = True
        invalidate_if_sources_changed()
    from numba import njit as numba_njit
    return numba_njit(*args, **kwargs)
