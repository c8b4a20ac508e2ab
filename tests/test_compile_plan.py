"""The plan by which two processes build the compiled core (drs_smoother/compile_plan.py)."""
import os
import subprocess
import sys
import textwrap
import types

import pytest

from drs_smoother import compile_plan


class _Dispatcher:
    """Stands for a numba dispatcher in a compile trace: its py_func names the module holding it."""

    def __init__(self, module: str, name: str):
        self.py_func = types.FunctionType((lambda: None).__code__, {}, name)
        self.py_func.__module__ = module


@pytest.fixture
def fake_module(monkeypatch):
    mod = types.ModuleType("drs_smoother._trace_test")
    for name in ("loop", "a", "b", "c", "d"):
        setattr(mod, name, _Dispatcher(mod.__name__, name))
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    return mod


def _events(calls, label="core"):
    """Trace events from nested (dispatcher, args, [children]) calls, one second each."""
    out, clock = [], [0.0]

    def visit(node):
        d, args, children = node
        clock[0] += 1.0
        out.append(("start", d, args, clock[0], label))
        for child in children:
            visit(child)
        out.append(("end", d, args, clock[0], label))
    for node in calls:
        visit(node)
    return out


def test_entries_are_the_loops_calls_the_top_level_and_every_signature_of_a_function_with_several(fake_module):
    m, numba_impl = fake_module, _Dispatcher("numba.np.arrayobj", "impl")
    calls = [(m.d, ("f8",), []),
             (m.loop, ("tuple",), [(m.a, ("f8",), [(m.c, ("i8",), []), (numba_impl, (), [])]),
                                   (m.b, ("f8",), [(m.c, ("i8",), [])]),
                                   (m.c, ("Literal0",), [])])]
    entries = compile_plan.entries_of(_events(calls) + _events([(m.d, ("i8",), [])], "later"), m.loop)
    got = [(g, a, args) for g, _, a, args, _ in entries]
    # c: two signatures (first), each once; a and b: the loop's calls; d: twice at the top, so first too
    assert got == [("first", "d", ("f8",)), ("first", "c", ("i8",)), ("core", "a", ("f8",)),
                   ("core", "b", ("f8",)), ("first", "c", ("Literal0",)), ("loop", "loop", ("tuple",)),
                   ("first", "d", ("i8",))]
    seconds = {(a, args): s for _, _, a, args, s in entries}
    assert seconds[("a", ("f8",))] > seconds[("c", ("i8",))]          # with what it compiled


def test_split_balances_the_cores_seconds_in_the_plans_order():
    entries = [("core", "m", f"f{i}", (), s) for i, s in enumerate([5.0, 1.0, 4.0, 2.0, 3.0, 3.0])]
    entries += [("first", "m", "g", (), 9.0), ("later", "m", "h", (), 9.0), ("loop", "m", "l", (), 9.0)]
    a, b = compile_plan.split(entries)
    assert sorted(e[2] for e in a + b) == [f"f{i}" for i in range(6)]
    assert abs(sum(e[4] for e in a) - sum(e[4] for e in b)) <= 1.0
    for share in (a, b):
        assert share == sorted(share, key=entries.index)


def test_the_shipped_plan_is_these_sources_and_names_compiled_functions():
    plan = compile_plan.load()
    assert plan is not None, ("drs_smoother/compile_plan.pkl was recorded for other sources (or another numba or "
                              "Python): run python scripts/compile_plan.py")
    groups = {e[0] for e in plan["entries"]}
    assert groups == {"first", "core", "later", "loop"}
    import importlib
    for _, module, attribute, args, _ in plan["entries"]:
        assert hasattr(getattr(importlib.import_module(module), attribute), "compile"), (module, attribute)
    from drs_smoother.inekf.engine import apply_events
    loops = [e for e in plan["entries"] if e[0] == "loop"]
    assert [getattr(importlib.import_module(e[1]), e[2]) for e in loops] == [apply_events]


def test_a_plan_of_other_sources_is_not_used(tmp_path):
    compile_plan.write([("core", "drs_smoother.inekf.kernel", "so3_exp", (), 1.0)], tmp_path / "p.pkl")
    assert compile_plan.load(tmp_path / "p.pkl") is not None
    import pickle
    plan = pickle.loads((tmp_path / "p.pkl").read_bytes())
    plan["digest"] = "0" * 40
    (tmp_path / "p.pkl").write_bytes(pickle.dumps(plan))
    assert compile_plan.load(tmp_path / "p.pkl") is None
    (tmp_path / "p.pkl").write_bytes(b"not a pickle")
    assert compile_plan.load(tmp_path / "p.pkl") is None


def test_build_compiles_the_helpers_share_in_the_helper(tmp_path):
    """A small plan built in a fresh cache: after build, the cache holds the core's entries; this process compiled
    its share, the first group and the plan's loop, the helper the other share (this process has no overload of
    it)."""
    script = textwrap.dedent(f"""
        import numba, sys
        from numba import types as t
        from drs_smoother import compile_plan
        from drs_smoother.inekf import kernel
        v3 = t.Array(t.float64, 1, "C")
        m3 = t.Array(t.float64, 2, "C")
        entries = [("first", "drs_smoother.inekf.kernel", "small_matmul", (m3, m3), 1.0),
                   ("first", "drs_smoother.inekf.kernel", "small_matmul", (t.Array(t.float64, 2, "F"), m3), 1.0),
                   ("core", "drs_smoother.inekf.kernel", "so3_exp", (v3,), 2.0),
                   ("core", "drs_smoother.inekf.kernel", "small_matvec", (m3, v3), 1.0),
                   ("later", "drs_smoother.inekf.kernel", "so3_log", (m3,), 1.0),
                   ("loop", "drs_smoother.inekf.kernel", "coefficients", (t.float64,), 1.0)]
        compile_plan.write(entries, compile_plan.Path(r"{tmp_path / 'plan.pkl'}"))
        assert compile_plan.build(compile_plan.Path(r"{tmp_path / 'plan.pkl'}"))
        mine, theirs = compile_plan.split(entries)
        here = lambda name: len(getattr(kernel, name).overloads)
        assert here("small_matmul") == 2 and here("coefficients") == 1
        assert [here(e[2]) for e in mine] == [1] and [here(e[2]) for e in theirs] == [0], (mine, theirs)
        print("ok")
    """)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("NUMBA_DISABLE_JIT", None)
    run = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stderr[-3000:]
    index = {p.name.split("-")[0] for p in (tmp_path / "cache").rglob("*.nbi")}
    # the helper's share is in the cache although this process never compiled it; its later group follows
    assert {"kernel.so3_exp", "kernel.small_matvec", "kernel.small_matmul", "kernel.coefficients"} <= index


def test_the_warm_up_compiles_in_one_process(monkeypatch):
    """The background warm-up is started without the plan's helper (it would share the interpreted command's core)."""
    from drs_smoother import warmup
    seen = {}

    class _Proc:
        pid = 12345

    def popen(argv, **kwargs):
        seen.update(kwargs)
        return _Proc()
    monkeypatch.delenv("DRS_SMOOTHER_NO_WARMUP", raising=False)
    monkeypatch.setattr(warmup, "running", lambda: None)
    monkeypatch.setattr(warmup.subprocess, "Popen", popen)
    monkeypatch.setattr(warmup, "STARTED", [])
    assert warmup.start() == 12345
    assert seen["env"]["DRS_SMOOTHER_NO_PLAN"] == "1"


def test_build_waits_for_a_running_warm_up_instead_of_compiling_beside_it(monkeypatch):
    from drs_smoother import numba_cache, warmup
    states = iter([4242, 4242, 4242, None])
    cached = iter([False, True])            # buildable's check, then after the warm-up ended
    monkeypatch.delenv("DRS_SMOOTHER_NO_PLAN", raising=False)
    monkeypatch.setattr(warmup, "running", lambda: next(states))
    monkeypatch.setattr(numba_cache, "core_is_cached", lambda: next(cached))
    monkeypatch.setattr(numba_cache, "cache_writable", lambda: True)
    monkeypatch.setattr(compile_plan, "load", lambda path: {"entries": []})
    monkeypatch.setattr("time.sleep", lambda s: None)
    assert compile_plan.build() is False            # nothing compiled here: the warm-up's cache is the core
    assert next(states, "done") == "done"
