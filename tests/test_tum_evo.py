"""--tum output loads in evo (the trajectory tool users compare with)."""
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drs_smoother.cli import main
from drs_smoother.sim import SimConfig, simulate


def evo_traj() -> str:
    """evo_traj beside this interpreter (evo is a test dependency: pip puts it in the same bin
    folder), then on PATH; a missing evo fails the test instead of skipping it."""
    found = shutil.which("evo_traj", path=str(Path(sys.executable).parent)) or shutil.which("evo_traj")
    if found is None:
        pytest.fail(f"evo_traj is neither beside {sys.executable} nor on PATH: "
                    "install the test extras (pip install -e '.[test]')")
    return found


def test_filter_and_smoother_tum_files_load_in_evo_traj(tmp_path):
    exe = evo_traj()
    from drs_smoother.logs import write_log
    log = simulate(SimConfig(duration_s=2.0, seed=3))[0]
    write_log(log, tmp_path / "log")
    assert main(["filter", str(tmp_path / "log"), "-o", str(tmp_path / "f.csv"), "--tum"]) == 0
    assert main(["smooth", str(tmp_path / "log"), "-o", str(tmp_path / "s.csv"), "--tum", "--no-cov"]) == 0
    for name, n_rows in (("f", len(log.imu.t)), ("s", None)):
        out = subprocess.run([exe, "tum", str(tmp_path / f"{name}.tum")], capture_output=True, text=True,
                             timeout=120)
        assert out.returncode == 0, out.stderr
        n = int(out.stdout.split("poses")[0].split()[-1])
        if n_rows is not None:
            assert n == n_rows
        assert n == len(np.loadtxt(tmp_path / f"{name}.tum"))
