"""Keep numba's on-disk cache of the compiled core consistent with its sources.

numba (`cache=True`) checks a cached function against its own file's time stamp only, not against
the compiled functions it calls from other files: after an edit of inekf/kernel.py, the event loop
of engine.py would still load its cached copy with the old kernel inlined. So before the first
compiled function is defined (the package's modules take `njit` from here) the sources of every
module with compiled functions are hashed and, when the hash differs from the one recorded beside
the cache, the package's cache files are removed (the next run recompiles). The cache is where numba
puts it: beside the sources (`__pycache__`), or, under NUMBA_CACHE_DIR or for a read-only install in
numba's user-wide folder, one folder per source folder named as numba names it (`<folder>_<SHA-1 of its
path>`), each location with its own record of the hash. `import drs_smoother` itself does nothing of this.

A process may instead run the compiled core as plain Python (`interpret_uncompiled`, before the first compiled
function is defined: `njit` then returns the function itself): the command line does so for the first run on a
short log, while a background process fills the cache (warmup.py), so that a first run takes seconds, not the
minutes of the compile. The results are the compiled code's (the same NumPy operations; tested).
"""
from __future__ import annotations

import contextlib
import hashlib
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
STAMP = PACKAGE / "__pycache__" / "numba-sources.sha1"


def sources_digest() -> str:
    """SHA-1 of the compiled core's modules (_compiled)."""
    h = hashlib.sha1()
    for path in sorted(PACKAGE.rglob("*.py")):
        if _compiled(path):
            h.update(path.relative_to(PACKAGE).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


def _compiled(path: Path) -> bool:
    """Whether a module's source is part of the compiled core: it defines compiled functions, or it is in
    inekf/ (the loop's data layout, registers.py and events.py, is frozen into the compiled code)."""
    return path.parent.name == "inekf" or b"@njit" in path.read_bytes()


def _writable_folder(path: Path) -> bool:
    """Whether numba can cache in path (it creates it, then needs to write there)."""
    import os
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return path.is_dir() and os.access(path, os.W_OK)


def _external_root() -> Path | None:
    """The folder numba caches the package's functions under when not beside their sources: NUMBA_CACHE_DIR (when
    numba can write there: else it falls back as without it), or for a package folder it cannot write, its
    user-wide cache folder; None: beside the sources (__pycache__)."""
    import os
    if os.environ.get("NUMBA_CACHE_DIR") and _writable_folder(Path(os.environ["NUMBA_CACHE_DIR"])):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    pycache = PACKAGE / "__pycache__"
    if os.access(pycache if pycache.is_dir() else PACKAGE, os.W_OK):
        return None
    from numba.misc.appdirs import AppDirs
    return Path(AppDirs(appname="numba", appauthor=False).user_cache_dir)


def external_folder(root: Path, source_dir: Path) -> Path:
    """The folder under root where numba caches the functions of source_dir's modules (numba's
    _CacheLocator.get_suitable_cache_subpath: the folder's name and the SHA-1 of its path)."""
    return root / f"{source_dir.name}_{hashlib.sha1(str(source_dir).encode()).hexdigest()}"


def cache_locations() -> tuple[list[Path], Path]:
    """(the folders that hold the package's cache files, the file recording the sources' hash for them)."""
    root = _external_root()
    if root is None:
        return [d / "__pycache__" for d in sorted({p.parent for p in PACKAGE.rglob("*.py")})], STAMP
    folders = [external_folder(root, d) for d in sorted({p.parent for p in PACKAGE.rglob("*.py") if _compiled(p)})]
    return folders, external_folder(root, PACKAGE) / STAMP.name


def invalidate_if_sources_changed() -> bool:
    """Remove the package's numba cache files (cache_locations) when the compiled sources changed since they
    were written; True when it did. Silent when the cache folder cannot be written (numba then does not cache)."""
    digest = sources_digest()
    folders, stamp = cache_locations()
    try:
        if stamp.is_file() and stamp.read_text().strip() == digest:
            return False
        for folder in folders:
            for f in [*folder.glob("*.nbi"), *folder.glob("*.nbc")]:
                f.unlink(missing_ok=True)
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest + "\n")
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
    return (_core_cache_folder() / name).is_file()


def cache_writable() -> bool:
    """Whether numba can write its cache of the event loop's module (cache_locations)."""
    return _writable_folder(_core_cache_folder())


def _core_cache_folder() -> Path:
    """The folder numba caches the event loop's module in (cache_locations)."""
    root = _external_root()
    return PACKAGE / CORE[0] / "__pycache__" if root is None else external_folder(root, PACKAGE / CORE[0])


def njit(*args, opt: int | None = None, internal: bool = False, **kwargs):
    """numba.njit, after invalidate_if_sources_changed (once per process, before the first compiled function
    is defined: numba loads a cached function when it is first called), compiling at the package's LLVM
    optimisation level (OPT_LEVEL; opt: this function's, for the few whose arithmetic a higher level speeds up,
    its passes at that level: _at_opt_level), without the C-callable wrapper numba otherwise compiles beside each
    function (for a function passed as a first-class function value or read as a cfunc's address, which the package
    never does: the generic loop calls each kind's functions directly, by literal_unroll; without them the core
    builds in about 0.95x the time: docs/benchmarks.md; njit(no_cfunc_wrapper=False) keeps it); internal=True: a
    function the package calls from compiled code only, compiled without numba's CPython wrapper
    (CompiledOnlyDispatcher); the function itself when the process interprets (interpret_uncompiled)."""
    global _checked
    if _interpreted:
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]
        return lambda fn: fn
    if not _checked:
        _checked = True
        invalidate_if_sources_changed()
    from numba import njit as numba_njit
    level = OPT_LEVEL if opt is None else opt
    kwargs.setdefault("no_cfunc_wrapper", True)

    def decorate(fn):
        if not internal:
            return _at_opt_level(lambda: numba_njit(**kwargs)(fn), level)
        dispatcher = _at_opt_level(lambda: numba_njit(no_cpython_wrapper=True, **kwargs)(fn), level)
        if hasattr(dispatcher, "compile"):          # (NUMBA_DISABLE_JIT: the function itself)
            dispatcher.__class__ = compiled_only_dispatcher_class()
            dispatcher.twin_recipe, dispatcher.twin = (kwargs, level), None
        return dispatcher
    if args and not (len(args) == 1 and callable(args[0])):
        raise TypeError("numba_cache.njit takes keyword options only (no signatures)")
    return decorate(args[0]) if args else decorate


TWIN_SUFFIX = "__from_python"       # the name of an internal function's twin (its cache files' too)


def compiled_only_dispatcher_class():
    """The class of an internal function's dispatcher (njit(internal=True)), made at its first use (numba is
    imported then). numba compiled the function without the CPython wrapper by which Python calls compiled code:
    the wrappers are about a third of the code numba generates for the core (a wrapper unboxes every argument, and
    the kinds' functions take the filter's state, registers and outputs, tens of arrays), and leaving them out of
    the functions only compiled code calls shortens the build (docs/benchmarks.md). numba's own dispatcher would
    jump to the missing wrapper (a crash): a call from Python (a test, a user's script) goes to the function's twin
    instead, the same function compiled with the wrapper under its own name (TWIN_SUFFIX) and cache files, at its
    first such call (python_callable). Calls from compiled code are numba's, unchanged."""
    global _COMPILED_ONLY
    if _COMPILED_ONLY is None:
        from numba.core.registry import CPUDispatcher

        class CompiledOnlyDispatcher(CPUDispatcher):
            def __call__(self, *args, **kwargs):
                return python_callable(self)(*args, **kwargs)

        CompiledOnlyDispatcher.__module__, CompiledOnlyDispatcher.__qualname__ = __name__, "CompiledOnlyDispatcher"
        CompiledOnlyDispatcher.__doc__ = compiled_only_dispatcher_class.__doc__
        _COMPILED_ONLY = CompiledOnlyDispatcher
    return _COMPILED_ONLY


_COMPILED_ONLY = None


def __getattr__(name: str):
    """CompiledOnlyDispatcher by its name (as pickle finds a class), made on demand."""
    if name == "CompiledOnlyDispatcher":
        return compiled_only_dispatcher_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def python_callable(dispatcher):
    """What Python calls for a compiled function: the dispatcher itself, or for an internal function its twin
    (compiled_only_dispatcher_class), made at the first call and kept."""
    if _COMPILED_ONLY is None or not isinstance(dispatcher, _COMPILED_ONLY):
        return dispatcher
    if getattr(dispatcher, "twin", None) is None:
        from numba import njit as numba_njit
        fn = dispatcher.py_func
        twin = renamed(fn, fn.__name__ + TWIN_SUFFIX, fn.__qualname__ + TWIN_SUFFIX)
        # (a dispatcher numba rebuilt from a pickle has its options, not njit's arguments: its twin is not cached)
        kwargs, level = getattr(dispatcher, "twin_recipe", None) or (
            {k: v for k, v in dispatcher.targetoptions.items() if k not in ("nopython", "no_cpython_wrapper")},
            OPT_LEVEL)
        dispatcher.twin = _at_opt_level(lambda: numba_njit(**kwargs)(twin), level)
    return dispatcher.twin


def renamed(fn, name: str, qualname: str, globals_: dict | None = None):
    """fn's code as another function, named name and qualname (numba names its cache files after the qualified name:
    the copy is cached apart from fn), with fn's globals or globals_."""
    import types
    copy = types.FunctionType(fn.__code__, fn.__globals__ if globals_ is None else globals_, name, fn.__defaults__,
                              fn.__closure__)
    copy.__qualname__, copy.__module__ = qualname, fn.__module__
    copy.__kwdefaults__, copy.__doc__ = fn.__kwdefaults__, fn.__doc__
    return copy


# LLVM's optimisation level for the package's functions (numba's default, NUMBA_OPT, is 3): -O1 builds the core
# in 0.8-0.9x the time, as fast warm and with byte-equal estimates; the chain kinematics and the smoother's IMU
# windows ask for 3 (their loops over 3x3 rotations: docs/benchmarks.md). A NUMBA_OPT set in the environment rules
# the functions a process compiles (a cache is loaded as it was built).
OPT_LEVEL = 1


def _at_opt_level(make_dispatcher, level: int):
    """The dispatcher make_dispatcher() returns, compiling at LLVM's optimisation level `level`: numba's pass
    builders read numba.core.config.OPT when a function (with the code it calls, linked into its library) is
    optimised, within its dispatcher's compile, so it is set for that call only and other numba code in the
    process keeps its own level. The process's first dispatcher also makes numba's code generator, whose
    machine-code level (instruction selection, register allocation) is then that dispatcher's for every function
    of the process, another library's too (a generator made earlier keeps its own). A cached function loads as
    it was compiled."""
    import functools
    import os
    if "NUMBA_OPT" in os.environ:
        return make_dispatcher()
    with _numba_opt_level(level):
        dispatcher = make_dispatcher()
    if not hasattr(dispatcher, "compile"):          # NUMBA_DISABLE_JIT: numba gives the Python function back
        return dispatcher
    original_compile = dispatcher.compile

    @functools.wraps(original_compile)
    def compile_at_level(sig):
        with _numba_opt_level(level):
            return original_compile(sig)
    dispatcher.compile = compile_at_level
    return dispatcher


@contextlib.contextmanager
def _numba_opt_level(level: int):
    """numba's optimisation level set to `level` within, under numba's compiler lock (re-entrant); the environment
    re-read first (numba re-reads it at each compile, which would reset the level after a change of a NUMBA_
    variable)."""
    from numba.core import config
    from numba.core.compiler_lock import global_compiler_lock
    with global_compiler_lock:
        config.reload_config()
        saved = config.OPT
        config.OPT = type(saved)(level)
        try:
            yield
        finally:
            config.OPT = saved


class CompiledCall:
    """A compiled function called through numba's compiled entry point for its arguments' types, which skips the
    dispatcher's typing of every argument at each call (the streaming filter's loop, at every state query; the
    chain kinematics of a joints reading, 20 arrays). The caller gives a key that changes whenever an argument's type may (a buffer made or
    replaced, another layout): on a new key the dispatcher runs the call (compiling or loading it if need be) and
    the entry point of the arguments' types is looked up; a function run as plain Python (interpret_uncompiled)
    is called as it is."""

    def __init__(self, dispatcher):
        self.dispatcher = python_callable(dispatcher)
        self.key, self.entry = None, None

    def __call__(self, key, args: tuple):
        if key is self.key or key == self.key:
            return self.entry(*args)
        result = self.dispatcher(*args)
        overloads = getattr(self.dispatcher, "overloads", None)
        cres = None if overloads is None else overloads.get(tuple(self.dispatcher.typeof_pyval(a) for a in args))
        self.key, self.entry = (key, cres.entry_point) if cres is not None else (None, None)
        return result
