"""`drs-smoother import gtsam-legged` on GTSAM's staircase log, feet.csv's missing-foot rule, malformed sources."""
import json
import shutil
from pathlib import Path

import gtsam
import numpy as np
import pytest

from drs_smoother.cli import main
from drs_smoother.crosscheck import STAIRCASE_BODY_P_IMU, import_staircase, staircase_source
from drs_smoother.errors import LogFormatError
from drs_smoother.importers.gtsam_legged import import_gtsam_legged
from drs_smoother.logs import read_log
from drs_smoother.peers import legged_peer


@pytest.fixture(scope="module")
def staircase(tmp_path_factory):
    return read_log(import_staircase(tmp_path_factory.mktemp("st") / "log"))


def test_staircase_import_keeps_every_sample_and_leaves_feet_out_of_contact_empty(staircase):
    log = staircase
    assert len(log.imu.t) == 2399 and len(log.contacts.t) == 269 and log.foot_names == ("FL", "FR", "RL", "RR")
    missing = np.isnan(log.feet.p_base_sole).any(axis=-1)
    np.testing.assert_array_equal(missing, ~log.contacts.in_contact)       # empty exactly where not in contact
    assert log.contacts.in_contact.sum() == 574                            # one per contacts.csv row
    # the first row: FR and RL, body point minus the IMU offset (identity rotation)
    np.testing.assert_allclose(log.feet.p_base_sole[0, 1], [0.346935451031, -0.085262663662, -0.513376712799]
                               - STAIRCASE_BODY_P_IMU)
    assert log.metadata.noise["accel"] == 0.05


def test_frame_conversion_matches_gtsams_own_body_P_imu():
    """GTSAM's invariant EKF on the raw body-frame points with the example's body_P_imu, replayed by
    GTSAM's own example code, equals the same filter on our IMU-frame points with the identity."""
    import gtsam.examples.LeggedEstimatorExample as L
    L.DEFAULT_FORCED_HEIGHT_PRIOR_UNTIL_S = -1.0           # no terrain-height pseudo-measurement
    ds = L.load_legged_csv_dataset()
    ex = L.replay_legged_estimator(L.make_legged_estimator("invariant_ekf", ds["foot_names"]), ds)
    ref = np.array([[r["timestamp_s"], r["x"], r["y"], r["z"]] for r in ex["trajectory"] if r["kind"] == "contact"])
    log = read_log(import_staircase(Path(__import__("tempfile").mkdtemp()) / "log"))
    params = L.make_legged_estimator_params()
    params.body_P_imu = gtsam.Pose3()
    res = legged_peer(log, L._initial_state(), L._initial_covariance(4)[:9, :9], "gtsam-legged-iekf",
                      params=params, at_kinematics=True, foot_std_m=0.5, feet0=np.zeros((3, 4)))
    np.testing.assert_array_equal(res.t, ref[:, 0])
    np.testing.assert_allclose(res.p, ref[:, 1:], atol=1e-9)


def test_import_and_filter_from_the_command_line(tmp_path, capsys):
    src = staircase_source()
    assert main(["import", "gtsam-legged", str(src), str(tmp_path / "log")]) == 0
    err = capsys.readouterr().err
    assert "2399 IMU samples, 269 contact events" in err and "--body-p-imu" in err   # the frame note
    assert main(["filter", str(tmp_path / "log"), "-o", str(tmp_path / "est.csv"), "--variant", "static-contact"]) == 0
    err = capsys.readouterr().err          # four feet: one contact column each, by default, said in a note
    assert "note: 4 feet: --contacts all" in err and "contacts: all" in err and "touchdowns" in err
    assert json.loads((tmp_path / "est.json").read_text())["options"]["contacts"] == "all"
    assert main(["filter", str(tmp_path / "log"), "-o", str(tmp_path / "one.csv"), "--variant", "static-contact",
                 "--contacts", "support"]) == 0
    assert "4 feet" not in capsys.readouterr().err
    assert main(["filter", str(tmp_path / "log"), "-o", str(tmp_path / "all.csv"), "--variant", "static-contact",
                 "--contacts", "all", "--debounce", "0", "--tum"]) == 0
    err = capsys.readouterr().err
    assert "touchdowns" in err and "foot samples without kinematics" in err
    assert (tmp_path / "all.tum").is_file()


def _copy_source(tmp_path):
    dst = tmp_path / "src"
    shutil.copytree(staircase_source(), dst)
    return dst


@pytest.mark.parametrize("edit, message", [
    (lambda d: (d / "imu.csv").write_text(""), "imu.csv: empty file"),
    (lambda d: (d / "contacts.csv").unlink(), "contacts.csv: file not found"),
    (lambda d: _replace(d / "imu.csv", "acc_z", "acc_q"), "imu.csv: missing column 'acc_z'"),
    (lambda d: _replace(d / "imu.csv", "0.100301757455", "abc"), "row 1 (line 2), column 'omega_y': not a number"),
    (lambda d: _replace(d / "contacts.csv", ",FR,", ",XX,", count=1), "column 'foot_name': 'XX' but foot 1 is 'FR'"),
    (lambda d: _replace(d / "metadata.csv", "dense_contact_stream,1", "dense_contact_stream,0"),
     "only dense contact streams"),
    (lambda d: _replace(d / "imu.csv", "1,0.019389629364", "1,0.0100"), "imu.csv: row 2 (line 3): timestamp_s 0.01 does not increase"),
    (lambda d: _replace(d / "contacts.csv", "1,0.123033761978", "1,0.0100"),
     "contacts.csv: row 3 (line 4), column 'timestamp_s': event 1 at 0.01 s is not after"),
])
def test_malformed_sources_give_one_line_errors(tmp_path, capsys, edit, message):
    src = _copy_source(tmp_path)
    edit(src)
    assert main(["import", "gtsam-legged", str(src), str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def _replace(path, old, new, count=-1):
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, count))


def test_feet_csv_missing_foot_must_be_out_of_contact(tmp_path, staircase):
    from drs_smoother.logs import write_log
    folder = write_log(staircase, tmp_path / "log")
    read_log(folder)                                          # the rule holds for the import
    text = (folder / "contacts.csv").read_text().splitlines()
    text[1] = text[1][:text[1].index(",")] + ",1,1,1,0"      # FL in contact in row 1, but its cells are empty
    (folder / "contacts.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(LogFormatError, match=r"feet.csv: row 1 \(line 2\), column 'FL_px': foot 'FL' is missing "
                                             r"while contacts.csv says it is in contact"):
        read_log(folder)


def test_feet_csv_partly_missing_foot_is_an_error(tmp_path, staircase):
    from drs_smoother.logs import write_log
    folder = write_log(staircase, tmp_path / "log")
    lines = (folder / "feet.csv").read_text().splitlines()
    cells = lines[1].split(",")
    cells[1] = "0.1"                                          # FL_px present, FL_py/FL_pz empty
    lines[1] = ",".join(cells)
    (folder / "feet.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(LogFormatError, match=r"feet.csv: row 1 \(line 2\), column 'FL_px': foot 'FL' has missing"):
        read_log(folder)


def test_body_p_imu_flag_is_validated(tmp_path, capsys):
    assert main(["import", "gtsam-legged", str(staircase_source()), str(tmp_path / "o"), "--body-p-imu", "1,2"]) == 1
    assert "--body-p-imu: expected 3 or 7 finite numbers" in capsys.readouterr().err


def test_import_rotated_body_frame(tmp_path):
    """A rotated body_P_imu: points are R^T (p - t)."""
    R = gtsam.Rot3.Yaw(0.5).matrix()
    t = np.array([0.1, -0.2, 0.3])
    import_gtsam_legged(staircase_source(), tmp_path / "log", R, t)
    log = read_log(tmp_path / "log")
    np.testing.assert_allclose(log.feet.p_base_sole[0, 1],
                               R.T @ (np.array([0.346935451031, -0.085262663662, -0.513376712799]) - t), atol=1e-12)
