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
    r = _row(crosscheck, "filter vs gtsam-legged-iekf")
    assert r["final_m"] < 0.25 and abs(r["climb_m"]) < 0.1
    assert r["max_m"] < 0.25 and r["rms_m"] < 0.1          # the same filter, over the whole log


def test_batch_smoother_agrees_with_gtsam_legged_fixed_lag_smoother_at_the_end(crosscheck):
    r = _row(crosscheck, "batch vs gtsam-legged-fls")
    assert r["final_m"] < 0.25 and abs(r["climb_m"]) < 0.1
    # ours online fixed-lag vs theirs: the like-for-like pair agrees over the whole log
    r = _row(crosscheck, "fixed-lag vs gtsam-legged-fls")
    assert r["final_m"] < 0.1 and abs(r["climb_m"]) < 0.05 and r["max_m"] < 0.2


def test_the_climb_is_a_staircase_climb(crosscheck):
    for name, d in crosscheck.displacement.items():
        assert 3.5 < d[-1, 2] < 4.3, name                  # about 3.9 m up over 15.5 m forward
        assert 15.0 < d[-1, 0] < 16.0, name
    assert 0.8 < crosscheck.nis_per_dof < 1.2               # the noise model fits this log


def test_report_and_plot(crosscheck, tmp_path):
    text = markdown(crosscheck)
    for label in LABELS.values():
        assert label in text
    png = plot_crosscheck(crosscheck, tmp_path / "cc.png")
    assert png.stat().st_size > 20_000
