"""The compiled core's cache is dropped when any compiled module's source changes (numba alone
checks only each function's own file)."""
import os

from drs_smoother import numba_cache


def test_cache_files_are_removed_when_a_compiled_source_changes(tmp_path, monkeypatch):
    pkg = tmp_path / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    (pkg / "kernel.py").write_text("@njit\ndef f():\n    return 1\n")
    (pkg / "plain.py").write_text("x = 1\n")
    cached = pkg / "__pycache__" / "engine.loop-10.py311.nbi"
    monkeypatch.setattr(numba_cache, "PACKAGE", pkg)
    monkeypatch.setattr(numba_cache, "STAMP", pkg / "__pycache__" / "numba-sources.sha1")
    cached.write_text("old")
    assert numba_cache.invalidate_if_sources_changed() and not cached.exists()
    cached.write_text("new")
    assert not numba_cache.invalidate_if_sources_changed() and cached.exists()      # unchanged sources
    (pkg / "plain.py").write_text("x = 2\n")                                        # not compiled: kept
    assert not numba_cache.invalidate_if_sources_changed() and cached.exists()
    (pkg / "kernel.py").write_text("@njit\ndef f():\n    return 2\n")
    assert numba_cache.invalidate_if_sources_changed() and not cached.exists()


def test_a_numba_cache_dir_is_dropped_too_in_numbas_own_folders(tmp_path, monkeypatch):
    """Under NUMBA_CACHE_DIR numba caches each source folder's functions in a folder it names itself (its
    _CacheLocator.get_suitable_cache_subpath, the outside reference here); those are dropped when the compiled
    sources change, with the hash recorded there, and a module without compiled functions changes nothing."""
    from numba.core.caching import _CacheLocator
    pkg, root = tmp_path / "pkg", tmp_path / "numba-cache"
    (pkg / "inner").mkdir(parents=True)
    (pkg / "kernel.py").write_text("@njit\ndef f():\n    return 1\n")
    (pkg / "inner" / "loop.py").write_text("@njit\ndef g():\n    return 1\n")
    (pkg / "plain.py").write_text("x = 1\n")
    monkeypatch.setattr(numba_cache, "PACKAGE", pkg.resolve())
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(root))
    folders, stamp = numba_cache.cache_locations()
    expected = {root / _CacheLocator.get_suitable_cache_subpath(str(pkg.resolve() / name))
                for name in ("kernel.py", "inner/loop.py")}
    assert set(folders) == expected
    cached = [f / "loop.g-1.py311.nbi" for f in folders]
    for f in cached:
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("old")
    assert numba_cache.invalidate_if_sources_changed() and not any(f.exists() for f in cached)
    assert stamp.is_file() and stamp.parent.parent == root
    for f in cached:
        f.write_text("new")
    assert not numba_cache.invalidate_if_sources_changed() and all(f.exists() for f in cached)
    (pkg / "plain.py").write_text("x = 2\n")
    assert not numba_cache.invalidate_if_sources_changed()
    (pkg / "inner" / "loop.py").write_text("@njit\ndef g():\n    return 2\n")
    assert numba_cache.invalidate_if_sources_changed() and not any(f.exists() for f in cached)
    assert not (pkg / "__pycache__").exists() and os.environ["NUMBA_CACHE_DIR"] == str(root)


def test_an_unusable_numba_cache_dir_falls_back_beside_the_sources_as_numba_does(tmp_path, monkeypatch):
    """NUMBA_CACHE_DIR naming a regular file: numba cannot cache there and caches beside the sources, so the
    package keeps (and checks) its record there too (a first run would otherwise be interpreted every time)."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "kernel.py").write_text("@njit\ndef f():\n    return 1\n")
    monkeypatch.setattr(numba_cache, "PACKAGE", pkg)
    monkeypatch.setattr(numba_cache, "STAMP", pkg / "__pycache__" / "numba-sources.sha1")
    (tmp_path / "a-file").write_text("")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "a-file"))
    assert numba_cache.cache_locations() == ([pkg / "__pycache__"], pkg / "__pycache__" / "numba-sources.sha1")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "new-folder"))
    folders, stamp = numba_cache.cache_locations()
    assert stamp.parent.parent == tmp_path / "new-folder" and (tmp_path / "new-folder").is_dir()


def test_a_compiled_call_goes_through_the_entry_point_of_its_keys_types():
    """numba_cache.CompiledCall: the first call of a key through the dispatcher, the next ones through the compiled
    entry point of those arguments' types (the same results); a new key (here: arguments of another layout and
    type) goes through the dispatcher again; a plain Python function is called as it is."""
    import numpy as np
    from numba import njit

    @njit
    def weighted(a, w):
        s = 0.0
        for i in range(a.shape[0]):
            s += a[i] * w
        return s

    call = numba_cache.CompiledCall(weighted)
    a = np.arange(6.0)
    assert call("c", (a, 2.0)) == 30.0
    assert call.key == "c" and call.entry is not None
    assert call("c", (a + 1.0, 0.5)) == 10.5                     # through the entry point
    strided = np.arange(12.0)[::2]                               # another layout: another key, another overload
    assert call("a", (strided, 2.0)) == 60.0
    assert call.key == "a" and len(weighted.overloads) == 2
    assert call("a", (np.arange(12.0)[1::2], 1.0)) == 36.0
    plain = numba_cache.CompiledCall(weighted.py_func)
    assert plain("x", (a, 1.0)) == 15.0 and plain.entry is None and plain.key is None


def test_the_packages_functions_are_optimised_at_its_level_and_other_code_at_numbas(monkeypatch):
    """numba_cache.njit's functions go through LLVM's passes at OPT_LEVEL, or their own opt= (numba's pass
    builder, spied on, is the outside reference), a plain numba.njit function in the same process at numba's own
    level, which is restored after each compile; a NUMBA_OPT set in the environment rules the package's functions
    too."""
    import numba
    import pytest
    from numba.core import codegen, config
    if numba_cache.interpreted() or "NUMBA_OPT" in os.environ:
        pytest.skip("this process interprets the compiled core, or NUMBA_OPT rules every level")
    levels = []
    real = codegen.create_pass_builder

    def spy(tm, opt, **kwargs):
        if opt:                                  # (numba's cheap inlining pass runs at 0 for every function)
            levels.append(int(opt))
        return real(tm, opt=opt, **kwargs)
    monkeypatch.setattr(codegen, "create_pass_builder", spy)
    numba_level = int(config.OPT)
    assert numba_cache.OPT_LEVEL != numba_level

    monkeypatch.delenv("NUMBA_OPT", raising=False)
    ours = numba_cache.njit(lambda x: x + 1)
    assert ours(1) == 2 and levels and set(levels) == {numba_cache.OPT_LEVEL}
    assert int(config.OPT) == numba_level
    levels.clear()
    theirs = numba.njit(lambda x: x + 2)
    assert theirs(1) == 3 and levels and set(levels) == {numba_level}
    levels.clear()
    own_level = numba_cache.njit(cache=False, opt=2)(lambda x: x + 4)      # a function's own level
    assert own_level(1) == 5 and levels and set(levels) == {2}
    levels.clear()
    explicit = numba_cache.njit(cache=False)(lambda x: x * 2)               # compile_plan's .compile(signature)
    explicit.compile((numba.types.float64,))
    assert levels and set(levels) == {numba_cache.OPT_LEVEL} and explicit(2.0) == 4.0
    assert int(config.OPT) == numba_level

    monkeypatch.setenv("NUMBA_OPT", str(numba_level))
    levels.clear()
    ruled = numba_cache.njit(cache=False)(lambda x: x + 3)
    assert ruled(1) == 4 and levels and set(levels) == {numba_level}


def test_with_numbas_jit_disabled_the_package_imports_and_runs_its_functions_as_python(monkeypatch):
    """NUMBA_DISABLE_JIT: numba.njit gives the function itself back, which numba_cache.njit passes on."""
    from numba.core import config
    if numba_cache.interpreted() or "NUMBA_OPT" in os.environ:
        return
    with monkeypatch.context() as m:
        m.setenv("NUMBA_DISABLE_JIT", "1")         # (numba_cache re-reads numba's environment before decorating)
        plain = numba_cache.njit(cache=True)(lambda x: x + 1)
    config.reload_config()                          # numba's JIT on again for the tests after this one
    assert not config.DISABLE_JIT
    assert not hasattr(plain, "compile") and plain(1) == 2


def _wrappers(dispatcher) -> set[str]:
    """Which of numba's wrappers the LLVM module it compiled for the dispatcher's first signature defines: "cfunc"
    (the C-callable one, named "cfunc." and the function's mangled name) and "cpython" (by which Python calls it,
    the mangled name with a "cpython" namespace)."""
    import re
    cres = dispatcher.overloads[dispatcher.signatures[0]]
    ir, name = cres.library.get_llvm_str(), cres.fndesc.mangled_name
    names = {"cfunc": "cfunc." + name, "cpython": "_ZN7cpython" + name[len("_ZN"):]}
    return {kind for kind, n in names.items() if re.search(rf'^define [^@]*@"?{re.escape(n)}"?\(', ir, re.M)}


def test_the_packages_functions_are_compiled_without_a_c_callable_wrapper():
    """numba_cache.njit leaves out the wrapper numba's njit compiles for a first-class function value (read in the
    LLVM module numba made); njit(no_cfunc_wrapper=False) keeps it, as a plain numba.njit function has it. The
    package's own functions run the same (the rest of the suite)."""
    import numba
    import pytest
    if numba_cache.interpreted():
        pytest.skip("this process interprets the compiled core")
    ours = numba_cache.njit(cache=False)(lambda x: x * 3.0)
    kept = numba_cache.njit(cache=False, no_cfunc_wrapper=False)(lambda x: x * 5.0)
    theirs = numba.njit(lambda x: x * 7.0)
    assert (ours(1.0), kept(1.0), theirs(1.0)) == (3.0, 5.0, 7.0)
    assert "cfunc" not in _wrappers(ours)
    assert "cfunc" in _wrappers(kept) and "cfunc" in _wrappers(theirs)
    from drs_smoother.inekf import kernel
    assert kernel.so3_exp.targetoptions["no_cfunc_wrapper"] is True


def test_an_internal_function_lacks_the_cpython_wrapper_and_python_calls_its_twin():
    """njit(internal=True): compiled code calls the function as numba does; its own module has no CPython wrapper
    (numba's would crash if Python called it); Python's calls, and a CompiledCall's, go to its twin, compiled once
    with the wrapper, and give the same results."""
    import numpy as np
    import pytest
    if numba_cache.interpreted():
        pytest.skip("this process interprets the compiled core")

    @numba_cache.njit(cache=False, internal=True)
    def doubled_sum(a):
        return 2.0 * a.sum()

    @numba_cache.njit(cache=False)
    def caller(a):
        return doubled_sum(a) + 1.0

    x = np.arange(4.0)
    assert caller(x) == 13.0
    assert "cpython" not in _wrappers(doubled_sum) and "cpython" in _wrappers(caller)
    assert numba_cache.python_callable(caller) is caller
    twin = numba_cache.python_callable(doubled_sum)
    assert twin is not doubled_sum and not twin.signatures       # not compiled before Python calls it
    assert doubled_sum(x) == 12.0 and doubled_sum(x + 1.0) == 20.0 == doubled_sum.py_func(x + 1.0)
    assert numba_cache.python_callable(doubled_sum) is twin and len(twin.signatures) == 1
    assert "cpython" in _wrappers(twin) and twin.py_func.__name__ == "doubled_sum" + numba_cache.TWIN_SUFFIX
    call = numba_cache.CompiledCall(doubled_sum)
    assert call("key", (x,)) == 12.0 and call("key", (x,)) == 12.0 and call.entry is not None

    del doubled_sum.twin_recipe, doubled_sum.twin       # as a dispatcher numba rebuilt from a pickle has them
    assert doubled_sum(x) == 12.0 and numba_cache.python_callable(doubled_sum) is not twin

    from drs_smoother.inekf import kernel
    assert isinstance(kernel.so3_exp, numba_cache.CompiledOnlyDispatcher)
    assert np.array_equal(kernel.so3_exp(np.zeros(3)), np.eye(3))
