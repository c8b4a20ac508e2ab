"""Keep numba's on-disk cache of the compiled core consistent with its sources.

numba (`cache=True`) checks a cached function against its own file's time stamp only, not against
the compiled functions it calls from other files: after an edit of inekf/kernel.py, the event loop
of engine.py would still load its cached copy with the old kernel inlined. So before the first
compiled function is defined (the package's modules take `njit` from here) the sources of every
module with compiled functions are hashed and, when the hash differs from the one recorded beside
the cache, the package's cache files are removed (the next run recompiles). `import drs_smoother`
itself does nothing of this.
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


def njit(*args, **kwargs):
    """numba.njit, after invalidate_if_sources_changed (once per process, before the first compiled function
    is defined: numba loads a cached function when it is first called)."""
    global _checked
    if not _checked:
        _checked = True
        invalidate_if_sources_changed()
    from numba import njit as numba_njit
    return numba_njit(*args, **kwargs)
