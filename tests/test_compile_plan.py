"""The plan by which two processes build the compiled core (drs_smoother/compile_plan.py)."""
import os
import subprocess
import sys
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
    failed = [("start", m.b, ("text",), 9.0, "later"), ("failed", m.b, ("text",), 9.5, "later")]
    entries = compile_plan.entries_of(_events(calls) + _events([(m.d, ("i8",), [])], "later") + failed, m.loop)
    got = [(g, a, args) for g, _, a, args, _ in entries]
    # c: two signatures (first), each once; a and b: the loop's calls; d: twice at the top, so first too; b's failed
    # compilation is not an entry (and does not make b a function of two signatures)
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
    import pickle
    plan = pickle.loads(compile_plan.PLAN_FILE.read_bytes())
    if (plan["numba"], plan["python"]) != compile_plan._versions():
        pytest.skip(f"the plan is numba {plan['numba']}'s on Python {plan['python']} (a build then compiles as before)")
    from drs_smoother.numba_cache import sources_digest
    assert plan["digest"] == sources_digest(), ("drs_smoother/compile_plan.pkl was recorded for other sources: run "
                                                "python scripts/compile_plan.py")
    assert compile_plan.load() is not None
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


_BUILD_SCRIPT = """
import sys
from numba import types as t
from drs_smoother import compile_plan
from drs_smoother.inekf import kernel
v3, m3 = t.Array(t.float64, 1, "C"), t.Array(t.float64, 2, "C")
first = sys.argv[2]
entries = [("first", "drs_smoother.inekf.kernel", "small_matmul", (m3, m3), 1.0),
           ("first", "drs_smoother.inekf.kernel", first, (t.Array(t.float64, 2, "F"), m3), 1.0),
           ("core", "drs_smoother.inekf.kernel", "small_matvec", (m3, v3), 2.0),
           ("core", "drs_smoother.inekf.kernel", "so3_exp_tuple", (t.float64, t.float64, t.float64), 1.0),
           ("loop", "drs_smoother.inekf.kernel", "so3_exp", (v3,), 1.0)]
path = compile_plan.Path(sys.argv[1])
compile_plan.write(entries, path)
mine, theirs = compile_plan.split(entries)
assert [e[2] for e in mine] == ["small_matvec"] and [e[2] for e in theirs] == ["so3_exp_tuple"]
assert compile_plan.build(path)
stats = lambda name: getattr(kernel, name).stats
# the loop's callee: loaded from the cache the helper filled, or compiled here when the helper was stopped
series = stats("so3_exp_tuple")
print(sum(series.cache_hits.values()), sum(series.cache_misses.values()), len(kernel.small_matvec.overloads))
"""


@pytest.mark.skipif(compile_plan.usable_cores() < 2 or os.name != "posix", reason="build has no helper on one core")
@pytest.mark.parametrize("first, expected", [("small_matmul", "1 0 1"),
                                             pytest.param("so3_log", "0 1 1", id="a-first-entry-fails")])
def test_build_compiles_the_helpers_share_in_the_helper_and_the_loop_loads_it(tmp_path, first, expected):
    """A small plan built in a fresh cache: the loop's callee (the helper's share) is loaded from the cache, not
    compiled here; with a first-group entry that fails to compile, the helper is stopped before it compiles anything
    and this process compiles its share (so3_log takes one argument: that entry's two fail)."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("NUMBA_DISABLE_JIT", None)
    run = subprocess.run([sys.executable, "-c", _BUILD_SCRIPT, str(tmp_path / "plan.pkl"), first], env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.strip() == expected, run.stderr[-3000:]
    assert "compile helper" not in run.stderr           # it ended as it should (exit 0, or 2 when stopped)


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


def test_the_trace_tells_a_failed_compilation_from_a_compiled_one():
    """numba's compile events: a signature that does not type ends "failed", one that compiles "end"."""
    from numba import njit, types

    def add_one(x):
        return x + 1
    fn = njit(add_one)
    trace = compile_plan.Trace()
    try:
        fn.compile((types.float64,))
        with pytest.raises(Exception):
            fn.compile((types.unicode_type,))
    finally:
        trace.close()
    ends = [(kind, args) for kind, d, args, _, _ in trace.events if d is fn and kind != "start"]
    assert ends == [("end", (types.float64,)), ("failed", (types.unicode_type,))]
