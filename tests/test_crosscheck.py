"""The staircase cross-check (issue 7): our estimators against GTSAM's legged estimators on recorded data."""
import pytest

from drs_smoother.crosscheck import LABELS, import_staircase, markdown, run_crosscheck
from drs_smoother.logs import read_log
from drs_smoother.plots import plot_crosscheck


@pytest.fixture(scope="module")
def crosscheck(tmp_path_factory):
    return run_crosscheck(read_log(import_staircase(tmp_path_factory.mktemp("st") / "log")))


def _row(cc, pair):
    return next(r for r in cc.table() if r["pair"] == pair)


def test_filter_agrees_with_gtsam_legged_invariant_ekf(crosscheck):
    # bounds at ~1.5x the figures measured in December 2026 (final 0.041, climb +0.032, max 0.171, rms 0.047 m)
    r = _row(crosscheck, "filter vs gtsam-legged-iekf")
    assert r["final_m"] < 0.06 and abs(r["climb_m"]) < 0.05
    assert r["max_m"] < 0.26 and r["rms_m"] < 0.07          # the same filter, over the whole log


def test_batch_smoother_agrees_with_gtsam_legged_fixed_lag_smoother_at_the_end(crosscheck):
    # measured: final 0.078, climb -0.067 m (the prior difference the README explains)
    r = _row(crosscheck, "batch vs gtsam-legged-fls")
    assert r["final_m"] < 0.12 and abs(r["climb_m"]) < 0.1
    # ours online fixed-lag vs theirs: about as close as GTSAM's own filter and fixed-lag smoother are
    # (measured: final 0.091, climb +0.054, max 0.17 m; gtsam-legged-iekf vs -fls: 0.079, -0.008, 0.10 m).
    # Our window's past is our filter's estimate (base and support point), theirs is iSAM2's marginal.
    r = _row(crosscheck, "fixed-lag vs gtsam-legged-fls")
    theirs = _row(crosscheck, "gtsam-legged-iekf vs gtsam-legged-fls")
    assert r["final_m"] < 1.5 * theirs["final_m"] and abs(r["climb_m"]) < 0.08 and r["max_m"] < 0.26


def test_the_climb_is_a_staircase_climb(crosscheck):
    for name, d in crosscheck.displacement.items():
        assert 3.7 < d[-1, 2] < 4.0, name                  # 3.81-3.90 m up over 15.46-15.55 m forward
        assert 15.3 < d[-1, 0] < 15.7, name
    assert 0.85 < crosscheck.nis_per_dof < 1.0              # the noise model fits this log (0.927)


def test_report_and_plot(crosscheck, tmp_path):
    text = markdown(crosscheck)
    for label in LABELS.values():
        assert label in text
    png = plot_crosscheck(crosscheck, tmp_path / "cc.png")
    assert png.stat().st_size > 20_000
