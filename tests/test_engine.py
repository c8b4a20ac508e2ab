"""The compiled filter (engine.py) against the estimates of the filter's NumPy implementation before
it (data/filter_reference_2026-12.npz, scripts/make_filter_reference.py): the same numbers to 1e-9."""
import importlib.util
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from drs_smoother.inekf import run_filter
from filter_helpers import seed_initial_state

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = np.load(ROOT / "data" / "filter_reference_2026-12.npz")


def _reference_script():
    """The script that wrote the reference (its CASES and case())."""
    spec = importlib.util.spec_from_file_location("make_filter_reference", ROOT / "scripts" / "make_filter_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


SCRIPT = _reference_script()


@pytest.mark.parametrize("name", list(SCRIPT.CASES))
def test_estimates_equal_the_numpy_implementation(name):
    log, c, with_bias = SCRIPT.case(name)
    c = replace(c, vd_model="input")            # the seed's v~d, which the NumPy implementation had
    r = run_filter(log, c, seed_initial_state(log, c, with_bias=with_bias))
    ref = {k.split("/")[1]: REFERENCE[k] for k in REFERENCE.files if k.startswith(name + "/")}
    np.testing.assert_allclose(r.R[0, ::5], ref["R"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.v[0, ::5], ref["v"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.p[0, ::5], ref["p"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.d[0, ::5], ref["d"], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(r.support[::5], ref["support"])
    scale = np.abs(ref["P"]).max(axis=(-1, -2), keepdims=True)
    np.testing.assert_allclose(r.P_xi[0] / scale, ref["P"] / scale, rtol=0, atol=1e-9)
    if "bias" in ref:
        np.testing.assert_allclose(r.bias[0, ::5], ref["bias"], rtol=0, atol=1e-9)
