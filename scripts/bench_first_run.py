#!/usr/bin/env python3
"""The first run of a fresh install: wall time and peak memory of the commands a new user types first, with
numba's cache empty (a temporary NUMBA_CACHE_DIR), and the same commands again with the cache filled.

Runs, each in its own process: `drs-smoother filter LOG -o EST.csv` on a 2 s simulated log (a fresh install's
first run: the core interpreted while the background warm-up compiles it, drs_smoother/warmup.py), then `smooth`
on it at once (the warm-up still running), then the wait for the warm-up to finish (its time since the first
command), then both again warm; then `filter` on the 2 s log compiling the core in the foreground
(DRS_SMOOTHER_INTERPRET=never, as a longer log does), each with an empty cache: built by two processes (drs_smoother/compile_plan.py) and, its
peer, by this process alone (DRS_SMOOTHER_NO_PLAN=1); and, with empty caches again, `drs-smoother demo` (the
README's main job, a 30 s log: compiled in the foreground) the same two ways (--demo-duration to shorten it, 0 to
skip), each followed by its warm run.
Targets (issue 31): the first filter <= 15 s, the first smooth <= 15 s, install and demo <= 90 s.
Usage: python scripts/bench_first_run.py [--demo-duration 30] [--keep DIR]
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def timed(argv: list[str], env: dict) -> tuple[float, float, str]:
    """(wall s, peak RSS MB, the last stderr line) of one command in its own process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)}: exit {proc.returncode}: {err.strip().splitlines()[-1:]}")
    lines = [ln for ln in err.splitlines() if ln.strip()]
    return wall, usage.ru_maxrss / 1024.0, next((ln for ln in lines if "compiling" in ln or "interprets" in ln),
                                                 lines[-1] if lines else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demo-duration", type=float, default=30.0, help="the demo's log length in s (0: skip it)")
    ap.add_argument("--keep", default=None, help="work folder to keep (default: a temporary one, removed)")
    args = ap.parse_args()
    work = Path(args.keep or tempfile.mkdtemp(prefix="first_run_"))
    work.mkdir(parents=True, exist_ok=True)
    exe = [sys.executable, "-m", "drs_smoother.cli"]
    log = work / "log2"
    subprocess.run(exe + ["simulate", str(log), "--duration", "2", "--seed", "1", "--force"], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rows = []
    cache = work / "cache"
    shutil.rmtree(cache, ignore_errors=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith("DRS_SMOOTHER_")}
    env["NUMBA_CACHE_DIR"] = str(cache)
    from drs_smoother import warmup
    t_first = time.perf_counter()
    for state in ("empty cache", "cached"):
        for cmd in (["filter", str(log), "-o", str(work / "f.csv")],
                    ["smooth", str(log), "-o", str(work / "s.csv"), "--no-cov"]):
            wall, rss, line = timed(exe + cmd, env)
            rows.append((f"{cmd[0]} (2 s log)", state, wall, rss, line))
        if state == "empty cache":
            while warmup.running() is not None:
                time.sleep(0.5)
            rows.append(("background warm-up", "done", time.perf_counter() - t_first, float("nan"),
                         "compiled since the first command started"))
    ratios = []
    foreground = {**env, "DRS_SMOOTHER_INTERPRET": "never", "DRS_SMOOTHER_NO_WARMUP": "1"}
    runs = [("filter (2 s log)", ["filter", str(log), "-o", str(work / "f.csv")], ("empty cache",))]
    if args.demo_duration > 0:
        runs.append((f"demo ({args.demo_duration:g} s log)",
                     ["demo", "--out", str(work / "demo"), "--duration", f"{args.demo_duration:g}"],
                     ("empty cache", "cached")))
    for name, cmd, states in runs:
        walls = []
        for how, extra in (("two processes", {}), ("one process", {"DRS_SMOOTHER_NO_PLAN": "1"})):
            shutil.rmtree(cache, ignore_errors=True)
            for state in states:
                wall, rss, line = timed(exe + cmd, {**foreground, **extra})
                rows.append((name, f"{state}, {how}" if state == "empty cache" else state, wall, rss, line))
                if state == "empty cache":
                    walls.append(wall)
        ratios.append(f"{name}, empty cache: two processes / one process = {walls[0] / walls[1]:.2f}x")
    print(f"{'command':22s} {'numba cache, compiled by':29s} {'wall [s]':>9s} {'peak RSS [MB]':>14s}  what it said")
    for name, state, wall, rss, line in rows:
        print(f"{name:22s} {state:29s} {wall:9.1f} {rss:14.0f}  {line[:70]}")
    for line in ratios:
        print(line)
    if args.keep is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
