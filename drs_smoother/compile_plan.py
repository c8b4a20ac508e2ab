"""The compiled core built by two processes at once when numba's cache lacks it (a fresh install, edited sources).

numba compiles one function at a time, in one thread: the core's first compile is some two minutes of one core
(the event loop itself about 40 s, after the ~90 functions it calls). What numba compiles for the package's
commands is recorded once, for the sources' digest and numba's version (`scripts/compile_plan.py` runs the
commands with numba's compile events on and writes compile_plan.pkl beside this module): the functions the loop
calls, each with the argument types it calls them with, and the compiled functions the commands call from
Python, with the seconds each took. `build()` starts a helper process that compiles about half of the filter's
share into numba's cache while this process compiles the other half; this process then compiles the loop, which
loads the helper's functions from the cache, while the helper goes on with the smoothers' and the streaming
API's (build returns once it has ended).
While the background warm-up (warmup.py, one process) compiles the core, build waits for it instead. A plan
recorded for other sources or another numba or Python is not used (the core then compiles at its first
call, as without a plan); a function of the plan that fails to compile is left to that first call.
"""
from __future__ import annotations

import contextlib
import importlib
import os
import pickle
import select
import signal
import subprocess
import sys
from pathlib import Path

PLAN_FILE = Path(__file__).resolve().with_name("compile_plan.pkl")
PACKAGE_PARENT = Path(__file__).resolve().parent.parent
CORE_GROUP, LATER_GROUP = "core", "later"    # the filter's functions; the smoothers' and the streaming API's
FIRST_GROUP = "first"                        # compiled before the two processes share the rest (entries_of)
READY = "ready"                              # the helper's line once its share of the core is in the cache
HELPER_TIMEOUT_S = 600.0                     # how long build waits for the helper (and for the warm-up)


def _versions() -> tuple[str, str]:
    import numba
    return numba.__version__, f"{sys.version_info[0]}.{sys.version_info[1]}"


# ---- recording (scripts/compile_plan.py) ----

class Trace:
    """numba's compile events of this process as (kind "start" | "end" | "failed", dispatcher, argument types,
    time s, group: the label in force), while registered (numba.core.event)."""

    def __init__(self):
        import time

        from numba.core import event
        self.events: list[tuple] = []
        self.label = CORE_GROUP
        trace = self

        class _Listener(event.Listener):
            def on_start(self, ev):
                trace.events.append(("start", ev.data["dispatcher"], ev.data["args"], time.perf_counter(),
                                     trace.label))

            def on_end(self, ev):
                # (numba 0.68's Event.is_failed says the opposite: it tests that no exception is carried)
                failed = getattr(ev, "_exc_details", None) is not None
                trace.events.append(("failed" if failed else "end", ev.data["dispatcher"], ev.data["args"],
                                     time.perf_counter(), trace.label))

        self._listener = _Listener()
        event.register("numba:compile", self._listener)

    def close(self) -> None:
        from numba.core import event
        event.unregister("numba:compile", self._listener)


def entries_of(events: list[tuple], loop) -> list[tuple]:
    """The plan's entries from a compile trace (Trace.events), each as (group, module, attribute, argument types,
    seconds with what it compiled), in the trace's order: the loop's ("loop"); every compilation of a package
    function that no other package function's compilation contains, or that the loop's contains directly
    (the group in force when it started); and, "first", every compilation of a function compiled with more than
    one signature in the trace, at any depth (two processes must not compile one function's two signatures at
    once: numba's cache index would give both the same data file). Each function and signature once, where first
    compiled."""
    stack, found = [], []          # stack: (dispatcher, its package name or None, start time, group)
    for kind, dispatcher, args, t, label in events:
        if kind == "start":
            stack.append((dispatcher, _attribute_of(dispatcher), t, label))
            continue
        disp, name, t0, group = stack.pop()
        if name is None or kind == "failed":
            continue
        outer = next((d for d, outer_name, _, _ in reversed(stack) if outer_name is not None), None)
        found.append((disp is loop, outer is None or outer is loop, (*name, tuple(args)), t - t0, group))
    signatures: dict = {}
    for _, _, key, _, _ in found:
        signatures.setdefault(key[:2], set()).add(key[2])
    out, known = [], set()
    for is_loop, is_root, key, seconds, group in found:
        multi = len(signatures[key[:2]]) > 1
        if key in known or not (is_root or multi):
            continue
        known.add(key)
        out.append(("loop" if is_loop else FIRST_GROUP if multi else group, *key, seconds))
    return out


def _attribute_of(dispatcher) -> tuple[str, str] | None:
    """(module, attribute) under which a package module holds a compiled function, None for numba's own."""
    fn = getattr(dispatcher, "py_func", None)
    module = sys.modules.get(getattr(fn, "__module__", "") or "")
    if module is None or not module.__name__.startswith("drs_smoother."):
        return None
    return next(((module.__name__, k) for k, v in vars(module).items() if v is dispatcher), None)


def write(entries: list[tuple], path: Path = PLAN_FILE) -> None:
    """The plan for the current sources, numba and Python (written whole: atomic.py)."""
    from .atomic import atomic_open
    from .numba_cache import sources_digest
    numba_version, python = _versions()
    plan = {"digest": sources_digest(), "numba": numba_version, "python": python, "entries": entries}
    with atomic_open(path, "wb") as fh:
        pickle.dump(plan, fh, protocol=4)


# ---- building ----

def load(path: Path = PLAN_FILE) -> dict | None:
    """The plan when it was recorded for these sources, this numba and this Python, else None."""
    from .numba_cache import sources_digest
    try:
        plan = pickle.loads(path.read_bytes())
    except Exception:           # noqa: BLE001 (no file, or types another numba cannot read: no plan)
        return None
    if (plan.get("digest"), (plan.get("numba"), plan.get("python"))) != (sources_digest(), _versions()):
        return None
    return plan


def split(entries: list[tuple]) -> tuple[list[tuple], list[tuple]]:
    """The core group's entries in two shares of about equal seconds (the longest first to the lighter share),
    each in the plan's order."""
    shares, load_s = ([], []), [0.0, 0.0]
    for n, e in sorted(enumerate(entries), key=lambda ne: -ne[1][4]):
        if e[0] == CORE_GROUP:
            i = 0 if load_s[0] <= load_s[1] else 1
            shares[i].append((n, e))
            load_s[i] += e[4]
    return tuple([e for _, e in sorted(share)] for share in shares)


def compile_entries(entries: list[tuple]) -> int:
    """Compile each entry (numba loads it if cached); returns how many failed (left to their first call, which
    says why)."""
    failed = 0
    for _, module, attribute, args, _ in entries:
        try:
            getattr(importlib.import_module(module), attribute).compile(args)
        except Exception:       # noqa: BLE001 (a signature the sources no longer take: the first call compiles)
            failed += 1
    return failed


def usable_cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def buildable(path: Path = PLAN_FILE) -> dict | None:
    """The plan build would follow now (build's conditions), else None."""
    from numba import config

    from .numba_cache import cache_writable, core_is_cached, interpreted
    if (interpreted() or config.DISABLE_JIT or os.environ.get("DRS_SMOOTHER_NO_PLAN") or core_is_cached()
            or not cache_writable()):
        return None
    return load(path)


def build(path: Path = PLAN_FILE) -> bool:
    """Compile the core into numba's cache now, with a helper process on another core (module docstring), when
    the cache lacks it, can be written and the plan is this package's; True when it ran. Nothing when this process
    interprets the core, numba's JIT is disabled or DRS_SMOOTHER_NO_PLAN is set (the core then compiles at its
    first call, in this process alone). The helper has ended when build returns (or is stopped if build fails)."""
    plan = buildable(path)
    if plan is None or _wait_for_warmup():
        return False
    entries = plan["entries"]
    mine, theirs = split(entries)
    helper = _start_helper(path) if usable_cores() > 1 and os.name == "posix" else None
    try:
        # a first-group function that failed here could be compiled with another signature by the helper: stop it
        go = compile_entries(_group(entries, FIRST_GROUP)) == 0
        if helper is not None:
            with contextlib.suppress(OSError):
                helper.stdin.write("go\n" if go else "stop\n")
                helper.stdin.close()
            if not go:
                _finish(helper)
                helper = None
        if helper is None:
            mine = mine + theirs
        compile_entries(mine)
        if helper is not None and select.select([helper.stdout], [], [], HELPER_TIMEOUT_S)[0]:
            helper.stdout.readline()            # its share is in the cache (or it ended: end of file)
        compile_entries(_group(entries, "loop"))
        _finish(helper)                         # its later group: within the loop's compile, which is longer
    except BaseException:
        if helper is not None:
            with contextlib.suppress(OSError):
                os.killpg(helper.pid, signal.SIGTERM)
        raise
    return True


def _start_helper(path: Path) -> subprocess.Popen:
    """The helper process (main), importing this package from where this process did."""
    code = (f"import sys; sys.path.insert(0, {str(PACKAGE_PARENT)!r}); from drs_smoother.compile_plan import main; "
            "sys.exit(main(sys.argv[1:]))")
    return subprocess.Popen([sys.executable, "-c", code, str(path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, start_new_session=True)


def _finish(helper: subprocess.Popen | None) -> None:
    """Wait for the helper's end (at most HELPER_TIMEOUT_S, then stop it); a line when it failed (this process
    then compiled what the helper did not)."""
    if helper is None:
        return
    try:
        code = helper.wait(timeout=HELPER_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(OSError):
            os.killpg(helper.pid, signal.SIGTERM)
        code = "stopped after 10 minutes"
    with contextlib.suppress(OSError):
        helper.stdout.close()
    if code not in (0, 2):
        print(f"note: the compile helper (pid {helper.pid}) ended with {code}: this process compiled its share",
              file=sys.stderr)


def _wait_for_warmup() -> bool:
    """Wait while the background warm-up (warmup.py) compiles the same core, rather than compile it beside it (at
    most HELPER_TIMEOUT_S); True when the core is cached then."""
    import time

    from .numba_cache import core_is_cached
    from .warmup import running
    pid = running()
    if pid in (None, os.getpid()):
        return False
    print(f"note: waiting for the background compile of the filter core (pid {pid}) to finish", file=sys.stderr)
    deadline = time.monotonic() + HELPER_TIMEOUT_S
    while running() is not None and time.monotonic() < deadline:
        time.sleep(0.5)
    return core_is_cached()


def _group(entries: list[tuple], group: str) -> list[tuple]:
    return [e for e in entries if e[0] == group]


def main(argv: list[str]) -> int:
    """The helper (build; argv: the plan's path): once this process's parent has compiled the first group (its line
    "go" on stdin; "stop": exit 2), the second share of the core, the line READY, then the later group's
    functions."""
    plan = load(Path(argv[0]))
    if sys.stdin.readline().strip() != "go":
        return 2
    if plan is None:
        print(READY, flush=True)
        return 1
    compile_entries(split(plan["entries"])[1])
    print(READY, flush=True)
    compile_entries(_group(plan["entries"], LATER_GROUP))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
