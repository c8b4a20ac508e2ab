"""The compiled core's cache is dropped when any compiled module's source changes (numba alone
checks only each function's own file)."""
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
