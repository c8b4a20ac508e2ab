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
skip), each followed by its warm run; then the README's first command as a new user runs it (--no-install to skip):
`pip install -e .` in a clean clone of this repository's HEAD (committed work only: a note says when the working
tree differs), in a new virtual environment that sees the machine's installed packages (--system-site-packages:
the project's dependencies are not downloaded; pip's isolated build environment, setuptools and wheel, is fetched
as on a new machine, from pip's cache where it has them), then its `drs-smoother demo` (numba's cache beside the
clone's sources, empty). Last, the host's speed in the same run: gtsam.LeggedFixedLagSmoother over the demo's
30 s log from its true initial state, in this script's process (the host's speed varies by up to 2x between
hours: compare figures taken at different times by this one).
Targets (issue 31): the first filter <= 15 s, the first smooth <= 15 s, install and demo <= 90 s.
Usage: python scripts/bench_first_run.py [--demo-duration 30] [--no-install] [--keep DIR]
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


def timed(argv: list[str], env: dict, cwd: Path | None = None) -> tuple[float, float, str]:
    """(wall s, peak RSS MB, the last stderr line) of one command in its own process (in the folder cwd)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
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
    ap.add_argument("--no-install", action="store_true", help="skip the README's first command in a clean clone")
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
    if not args.no_install:
        rows += readme_first_command(work, env)
    print(f"{'command':22s} {'numba cache, compiled by':29s} {'wall [s]':>9s} {'peak RSS [MB]':>14s}  what it said")
    for name, state, wall, rss, line in rows:
        print(f"{name:22s} {state:29s} {wall:9.1f} {rss:14.0f}  {line[:70]}")
    for line in ratios:
        print(line)
    print(f"the host's speed in this run: gtsam.LeggedFixedLagSmoother over the demo's 30 s log "
          f"{gtsam_yardstick():.2f} s")
    if args.keep is None:
        shutil.rmtree(work, ignore_errors=True)


def readme_first_command(work: Path, env: dict) -> list[tuple]:
    """Rows of `pip install -e . && drs-smoother demo` in a clean clone of this repository's HEAD (a new virtual
    environment seeing the machine's packages; env without its PYTHONPATH and NUMBA_CACHE_DIR), and their sum."""
    repo = Path(__file__).resolve().parents[1]
    clone, venv = work / "clone", work / "venv"
    if subprocess.run(["git", "-C", str(repo), "status", "--porcelain"], capture_output=True, text=True).stdout.strip():
        print("note: the working tree has uncommitted changes: the clean clone measures HEAD without them",
              file=sys.stderr)
    shutil.rmtree(clone, ignore_errors=True)           # (a kept work folder's earlier run)
    shutil.rmtree(venv, ignore_errors=True)
    subprocess.run(["git", "clone", "-q", str(repo), str(clone)], check=True)
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    env = {k: v for k, v in env.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}    # the clone's own
    install = timed([str(venv / "bin" / "pip"), "install", "-q", "-e", "."], env, clone)
    demo = timed([str(venv / "bin" / "drs-smoother"), "demo"], env, clone)
    return [("pip install -e .", "clean clone, new venv", *install),
            ("then drs-smoother demo", "empty, beside the clone", *demo),
            ("install and demo", "", install[0] + demo[0], float("nan"), "the README's first command")]


def gtsam_yardstick() -> float:
    """Seconds of gtsam.LeggedFixedLagSmoother over the demo's log (the rocking treadmill, 30 s, seed 0) from the
    true initial state: the host's speed in this run."""
    import gtsam
    import numpy as np

    from drs_smoother.lie import quat_wxyz_to_rotation
    from drs_smoother.peers import legged_peer_or_fallback
    from drs_smoother.sim import SimConfig, simulate
    log, _ = simulate(SimConfig(scenario="rocking-treadmill", duration_s=30.0, seed=0))
    gt = log.groundtruth
    nav0 = gtsam.NavState(gtsam.Rot3(quat_wxyz_to_rotation(gt.quat_world_base_wxyz[0])), gt.p_world_base[0],
                          gt.v_world_base[0])
    res, _ = legged_peer_or_fallback(log, nav0, np.diag([0.01] * 3 + [1e-4] * 3 + [0.01] * 3), "gtsam-legged-fls")
    return res.seconds


if __name__ == "__main__":
    main()
