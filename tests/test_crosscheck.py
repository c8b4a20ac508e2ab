"""The staircase cross-check (issue 7): our estimators against GTSAM's legged estimators on recorded data."""
import numpy as np
import pytest

from drs_smoother.cli import main
from drs_smoother.crosscheck import LABELS, first_full_contact, import_staircase, markdown, run_crosscheck, staircase_source
from drs_smoother.estimates import read_estimate_csv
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


@pytest.mark.parametrize("command", ["filter", "smooth"])
def test_the_command_lines_defaults_end_within_a_metre_of_gtsam_legged_invariant_ekf(crosscheck, command, tmp_path,
                                                                                    capsys):
    """The staircase as a user imports and runs it (the bias model chosen by the data, the command line's
    start): no still start, the bias model ahead by +12.8 but below its price (bias_choice.keep_threshold).
    Measured: filter 0.24 m, batch smoother 0.90 m from GTSAM's IEKF (the bias model: 1.23 m, 4.0 m)."""
    log = tmp_path / "log"
    assert main(["import", "gtsam-legged", str(staircase_source()), str(log), "--body-p-imu", "0.30,0,0.15"]) == 0
    assert main([command, str(log), "-o", str(tmp_path / "e.csv"), "--variant", "static-contact",
                 "--contacts", "all"]) == 0
    assert "no bias states" in capsys.readouterr().err
    est, grid = read_estimate_csv(tmp_path / "e.csv"), crosscheck.t_grid
    assert abs(first_full_contact(read_log(log)) - crosscheck.t_align) < 1e-9
    p = np.stack([np.interp(grid, est.t, est.p_world_base[:, c]) for c in range(3)], axis=1)
    gap = np.linalg.norm((p[-1] - p[0]) - crosscheck.displacement["gtsam-legged-iekf"][-1])
    assert gap < (0.4 if command == "filter" else 1.0), gap
