"""Logs that would give a silently wrong answer: refused in one line naming the file and columns,
or run with a note; an estimate's provenance (its sidecar) checked by evaluate; the log reader
under random corruptions (hypothesis): the project's format error naming a file, or the data."""
import json
import re
import shutil

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings, strategies as st

from drs_smoother.cli import main
from cli_helpers import fail_line, run_fail
from drs_smoother.errors import LogFormatError
from drs_smoother.logs import read_log


@pytest.fixture(scope="module")
def log2(tmp_path_factory):
    out = tmp_path_factory.mktemp("inputs") / "log"
    assert main(["simulate", str(out), "--duration", "3", "--imu-rate", "200", "--seed", "4"]) == 0
    return out


def _edited(log2, tmp_path, name, edit):
    out = tmp_path / "edited"
    shutil.copytree(log2, out)
    lines = (out / name).read_text().splitlines()
    (out / name).write_text("\n".join(edit(lines)) + "\n")
    return out


def _cells(lines, value):
    """Every data cell but t set to value."""
    return [lines[0]] + [",".join([r.split(",")[0]] + [value] * (len(r.split(",")) - 1)) for r in lines[1:]]


def test_contact_flags_that_never_change_while_the_legs_move_are_noted(log2, tmp_path, capsys):
    log = _edited(log2, tmp_path, "contacts.csv", lambda lines: _cells(lines, "1"))
    code, err = run_fail(capsys, "filter", log, "-o", tmp_path / "est.csv")
    assert code == 0
    note = next(line for line in err.splitlines() if "contacts.csv" in line)
    assert "never change" in note and "rad" in note
    _, err = run_fail(capsys, "filter", log2, "-o", tmp_path / "est2.csv")      # the walking log: no such note
    assert "never change" not in err


def test_no_contact_is_noted_by_the_filter_and_refused_by_the_batch_smoother(log2, tmp_path, capsys):
    log = _edited(log2, tmp_path, "contacts.csv", lambda lines: _cells(lines, "0"))
    code, err = run_fail(capsys, "filter", log, "-o", tmp_path / "est.csv")
    assert code == 0 and "no leg-kinematics update at all" in err
    assert "contacts.csv" in fail_line(capsys, "smooth", log, "-o", tmp_path / "sm.csv")


def test_an_imu_stream_ending_early_is_noted_with_every_streams_span(log2, tmp_path, capsys):
    log = _edited(log2, tmp_path, "imu.csv", lambda lines: [lines[0]] + [r for r in lines[1:]
                                                                       if float(r.split(",")[0]) <= 1.5])
    code, err = run_fail(capsys, "filter", log, "-o", tmp_path / "est.csv")
    assert code == 0
    note = next(line for line in err.splitlines() if "different spans" in line)
    assert "imu.csv 0.00-1.50 s" in note and "contacts.csv 0.00-3.00 s" in note


def test_a_surface_stream_that_cannot_cover_the_log_is_refused(log2, tmp_path, capsys):
    one_row = _edited(log2, tmp_path, "surface.csv", lambda lines: lines[:2])
    before = (tmp_path / "keep.csv")
    before.write_text("previous\n")
    msg = fail_line(capsys, "filter", one_row, "-o", before)
    assert msg.startswith("drs-smoother filter: error: surface.csv: 1 row") and before.read_text() == "previous\n"
    assert "surface.csv" in fail_line(capsys, "smooth", one_row, "-o", before)
    code, _ = run_fail(capsys, "filter", one_row, "-o", tmp_path / "sc.csv", "--variant", "static-contact")
    assert code == 0                                        # Hartley et al.'s filter does not read the surface
    shutil.rmtree(one_row)
    short = _edited(log2, tmp_path, "surface.csv", lambda lines: [lines[0]] + [r for r in lines[1:]
                                                                             if float(r.split(",")[0]) <= 1.0])
    assert "outside it while the surface moves" in fail_line(capsys, "filter", short, "-o", tmp_path / "e.csv")
    shutil.rmtree(short)
    # a stationary floor may be one row (its zero twist extrapolates exactly)
    still = _edited(log2, tmp_path, "surface.csv", lambda lines: [lines[0], ",".join(lines[1].split(",")[:8] + ["0"] * 6)])
    assert run_fail(capsys, "filter", still, "-o", tmp_path / "still.csv")[0] == 0


def test_swapped_gyro_and_accelerometer_columns_and_readings_in_g_are_named(log2, tmp_path, capsys):
    swapped = _edited(log2, tmp_path, "imu.csv", lambda lines: ["t,ax,ay,az,gx,gy,gz"] + lines[1:])
    msg = fail_line(capsys, "filter", swapped, "-o", tmp_path / "e.csv")
    assert "imu.csv: columns ax, ay, az" in msg and "swapped" in msg
    shutil.rmtree(swapped)

    def in_g(lines):
        head = lines[0].split(",")
        out = [lines[0]]
        for r in lines[1:]:
            cells = r.split(",")
            for c in ("ax", "ay", "az"):
                cells[head.index(c)] = repr(float(cells[head.index(c)]) / 9.81)
            out.append(",".join(cells))
        return out
    assert "in g rather than m/s^2" in fail_line(capsys, "smooth", _edited(log2, tmp_path, "imu.csv", in_g),
                                             "-o", tmp_path / "e.csv")


def test_the_sidecar_records_the_source_and_evaluate_warns_on_another_log(log2, tmp_path, capsys):
    est = tmp_path / "est.csv"
    assert run_fail(capsys, "filter", log2, "-o", est, "--debounce", "0.05")[0] == 0
    side = json.loads((tmp_path / "est.json").read_text())
    assert side["log"] == str(log2.resolve()) and side["estimator"] == "filter"
    assert side["options"]["debounce"] == 0.05 and side["rows"] == len(read_log(log2).imu.t)
    code, err = run_fail(capsys, "evaluate", log2, est, "--settle", "1")
    assert code == 0 and "warning" not in err
    other = _edited(log2, tmp_path, "contacts.csv", lambda lines: lines[:-1])
    code, err = run_fail(capsys, "evaluate", other, est, "--settle", "1")
    assert code == 0 and "whose input streams differ" in err and "est.csv was made from" in err


def test_evaluate_reports_a_partial_estimate_and_checks_align(log2, tmp_path, capsys):
    est = tmp_path / "est.csv"
    assert run_fail(capsys, "filter", log2, "-o", est)[0] == 0
    lines = est.read_text().splitlines()
    est.write_text("\n".join(lines[: len(lines) // 3]) + "\n")
    code, err = run_fail(capsys, "evaluate", log2, est, "--settle", "0.1")
    assert code == 0 and "est.csv covers 0.00-" in err and "of the log's 0.00-3.00 s" in err
    assert "--align 100: after the estimate's end" in fail_line(capsys, "evaluate", log2, est, "--align", "100")
    assert "--align" in fail_line(capsys, "evaluate", log2, est, "--align", "nan")
    (tmp_path / "d.tum").mkdir()
    assert "a directory, not an estimate file" in fail_line(capsys, "evaluate", log2, tmp_path / "d.tum")


def test_the_sidecar_never_overwrites_an_input(log2, tmp_path, capsys):
    meta = (log2 / "metadata.json").read_bytes()
    assert "sidecar" in fail_line(capsys, "filter", log2, "-o", log2 / "metadata.csv")
    assert (log2 / "metadata.json").read_bytes() == meta and not (log2 / "metadata.csv").exists()


def test_an_output_below_a_file_is_refused_before_the_work(log2, tmp_path, capsys):
    (tmp_path / "afile").write_text("x\n")
    assert "cannot write into" in fail_line(capsys, "smooth", log2, "-o", tmp_path / "afile" / "est.csv")


# -- the reader under random corruptions ------------------------------------------------------------

@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("reader") / "log"
    assert main(["simulate", str(out), "--duration", "1", "--imu-rate", "100"]) == 0
    return out


STREAMS = ("imu.csv", "joints.csv", "contacts.csv", "surface.csv", "foot_velocity.csv", "groundtruth.csv")
GARBAGE = st.text(alphabet="0123456789.-+eE xyz_#@,;\"'", min_size=1, max_size=8).filter(
    lambda s: any(c in s for c in "xyz_#@;\"'")) | st.sampled_from(
    ["1_000", "0x10", "1e999", "-1e999", "1e300", "1.2.3", "--1", "\uff11", "1,5", "True", "0b1", "1d3"])


def _arrays(log) -> dict:
    out = {}
    for name in ("imu", "joints", "contacts", "surface", "foot_velocity", "groundtruth"):
        stream = getattr(log, name)
        for field, value in vars(stream).items():
            if isinstance(value, np.ndarray):
                out[f"{name}.{field}"] = value
    return out


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@example(name="imu.csv", kind="garbage", row=0, col=0, garbage='""0', cut=0.0)    # csv's quotes read it as 0
@given(name=st.sampled_from(STREAMS), kind=st.sampled_from(["garbage", "ragged", "truncate", "benign"]),
       row=st.integers(0, 10 ** 6), col=st.integers(0, 10 ** 6), garbage=GARBAGE, cut=st.floats(0, 1))
def test_random_corruptions_raise_the_format_error_or_read_back_the_data(small_log, tmp_path_factory, name, kind,
                                                                        row, col, garbage, cut):
    work = tmp_path_factory.mktemp("corrupt") / "log"
    shutil.copytree(small_log, work)
    text = (small_log / name).read_text()
    lines = text.splitlines()
    r = 1 + row % (len(lines) - 1)
    cells = lines[r].split(",")
    c = col % len(cells)
    prefix = None
    if kind == "garbage":                  # a cell that is no number
        cells[c] = garbage
        lines[r] = ",".join(cells)
        new = "\n".join(lines) + "\n"
    elif kind == "ragged":                 # a cell dropped
        lines[r] = ",".join(cells[:c] + cells[c + 1:])
        new = "\n".join(lines) + "\n"
    elif kind == "truncate":               # the file cut at any byte
        k = int(cut * len(text))
        new = text[:k]
        prefix = max(new.count("\n") - 1, 0)     # whole rows kept: those rows (and the cut one), or an error
    else:                                  # the same numbers written otherwise: read back exactly
        cells = [f" {float(x):.17e} " if x.strip() not in ("", "nan") else x for x in cells]
        lines[r] = ",".join(cells)
        new = "\r\n".join(lines) + "\r\n"
    (work / name).write_text(new, newline="")
    try:
        got = read_log(work)
    except LogFormatError as exc:
        assert name in str(exc) or "metadata.json" in str(exc) or kind == "truncate", str(exc)
        assert kind != "benign", str(exc)
        return
    assert kind in ("benign", "truncate"), f"{kind} corruption of {name} read without an error"
    want = _arrays(read_log(small_log))
    stream = name.removesuffix(".csv")
    for key, value in _arrays(got).items():
        expected = want[key]
        if kind == "truncate" and key.startswith(stream + "."):
            assert len(value) in (prefix, prefix + 1), key
            value, expected = value[:prefix], expected[:prefix]
        np.testing.assert_array_equal(value, expected, err_msg=key)


@pytest.mark.parametrize("args", [["smooth", "--lag"], ["smooth", "--keyframe-rate"], ["filter", "--debounce"],
                                  ["smooth", "--debounce"], ["replay", "--speed"], ["replay", "--tolerance"],
                                  ["replay", "--deadline"], ["replay", "--lag"], ["evaluate", "--settle"],
                                  ["evaluate", "--align"], ["simulate", "--jitter"]])
@pytest.mark.parametrize("value", ["nan", "inf", "1_0", "\uff11"])
def test_every_number_flag_takes_plain_finite_numbers_only(tmp_path, capsys, args, value):
    command, flag = args
    where = {"filter": ["LOG", "-o", tmp_path / "e.csv"], "smooth": ["LOG", "-o", tmp_path / "e.csv"],
             "replay": ["LOG"], "evaluate": ["LOG", "EST.csv"], "simulate": [tmp_path / "new"]}[command]
    msg = fail_line(capsys, command, *where, flag, value)
    assert f"argument {flag}:" in msg and not (tmp_path / "e.csv").exists()


def test_library_errors_name_their_setting_and_the_command_line_its_flag(log2, tmp_path, capsys):
    """A setting the library refuses is named as the library names it (SimConfig.duration_s, init); a refusal
    from the command line names the flag (--init), and every setting the library raises has one."""
    import re
    from drs_smoother.cli import FLAG_OF
    from drs_smoother.errors import SettingError
    from drs_smoother.sim import SimConfig, simulate
    with pytest.raises(SettingError, match=r"^SimConfig\.duration_s: must be positive"):
        simulate(SimConfig(duration_s=-1.0))
    from drs_smoother.initial import start_time
    with pytest.raises(SettingError, match=r"^init: 'groundtruth@x': the time after '@' must be a number"):
        start_time("groundtruth@x")
    line = fail_line(capsys, "filter", log2, "-o", tmp_path / "e.csv", "--init", "groundtruth@x")
    assert "error: --init: 'groundtruth@x': the time after '@' must be a number" in line
    from pathlib import Path
    root = Path(__file__).resolve().parents[1] / "drs_smoother"
    raised = {m for p in root.rglob("*.py") for m in re.findall(r'SettingError\("([\w.]+)"', p.read_text())}
    assert raised and raised <= set(FLAG_OF), raised - set(FLAG_OF)


def test_a_zero_imu_noise_and_a_bad_scheduler_address_are_one_line(log2, tmp_path, capsys, monkeypatch):
    """smooth --noise accel=0 made GTSAM's IMU factors singular (its traceback); a scheduler address that is not one
    was a ValueError traceback from Dask's parser (after the study's log was simulated); one where nothing
    listens failed after 33 s with a message about a file."""
    from drs_smoother import study
    for mode in ("batch", "fixed-lag"):
        line = fail_line(capsys, "smooth", log2, "-o", tmp_path / "s.csv", "--mode", mode, "--noise", "accel=0")
        assert "error: --noise: 'accel' is 0" in line and "positive" in line and not (tmp_path / "s.csv").exists()
    for address in ("not-an-address", "http://127.0.0.1"):
        line = fail_line(capsys, "study", "--trials", "1", "--duration", "2", "--estimators", "proposed",
                         "--scheduler", address, "--out", tmp_path / "st")
        assert f"error: --scheduler: '{address}': not a Dask scheduler address" in line
    monkeypatch.setattr(study, "SCHEDULER_TIMEOUT_S", 1.0)
    line = fail_line(capsys, "study", "--trials", "1", "--duration", "2", "--settle", "1", "--estimators", "proposed",
                     "--scheduler", "tcp://127.0.0.1:1", "--out", tmp_path / "st")
    assert line.endswith("error: --scheduler: 'tcp://127.0.0.1:1': no Dask scheduler answered within 1 s "
                         "(is `dask scheduler` running there?)") and not (tmp_path / "st").exists()


def test_a_hole_in_the_middle_of_a_stream_is_said(log2, tmp_path, capsys):
    """Half a second missing from joints.csv and from surface.csv: one note each, naming the file and the interval
    (they ran with no word); the unmodified log has none."""
    shutil.copytree(log2, tmp_path / "log")
    for name in ("joints.csv", "surface.csv"):
        rows = (tmp_path / "log" / name).read_text().splitlines()
        kept = [rows[0]] + [r for r in rows[1:] if not 0.8 <= float(r.split(",")[0]) < 1.3]
        (tmp_path / "log" / name).write_text("\n".join(kept) + "\n")
    code, err = run_fail(capsys, "filter", tmp_path / "log", "-o", tmp_path / "e.csv")
    assert code == 0
    for name in ("joints.csv", "surface.csv"):
        assert re.search(rf"note: {name}: a hole in the middle of the stream, 0\.5\d s at 0\.[78]\d-1\.3\d s", err), err
    code, err = run_fail(capsys, "filter", log2, "-o", tmp_path / "f.csv")
    assert code == 0 and "a hole" not in err


def test_flags_that_were_silently_taken_are_refused_or_said(log2, tmp_path, capsys):
    """--estimators "" ran all seven, proposed,proposed two identical columns; --noise gyro=..,gyro=.. kept the last;
    --init "" was ignored; --workers 500 started 500 processes for 2 trials (now: no more than the tasks)."""
    study = ["study", "--trials", "2", "--duration", "2", "--settle", "1", "--out", tmp_path / "st"]
    assert "--estimators: unknown ''" in fail_line(capsys, *study, "--estimators", "")
    assert "--estimators: 'proposed' given twice" in fail_line(capsys, *study, "--estimators", "proposed,proposed")
    assert "--noise: 'gyro' given twice" in fail_line(capsys, "filter", log2, "-o", tmp_path / "e.csv", "--noise",
                                                    "gyro=0.002,gyro=0.5")
    assert "argument --init: empty" in fail_line(capsys, "filter", log2, "-o", tmp_path / "e.csv", "--init", "")
    code, err = run_fail(capsys, *study, "--estimators", "proposed", "--workers", "500")
    assert code == 0 and "on 1 local process" in err


def test_indeterminate_smoother_covariances_are_one_line(tmp_path, capsys):
    """A 2 s ship log whose last keyframe the factors leave unconstrained: GTSAM's Marginals raised its
    'Indeterminate linear system' traceback after the solve; now one line pointing at --no-cov (which runs)."""
    log = tmp_path / "log"
    assert main(["simulate", str(log), "--duration", "2", "--scenario", "ship", "--seed", "1"]) == 0
    code, err = run_fail(capsys, "smooth", log, "-o", tmp_path / "s.csv")
    assert "Traceback" not in err
    if code != 0:                       # (the indeterminacy is the log's: it may not show on every BLAS)
        line = err.strip().splitlines()[-1]
        assert "the covariances cannot be computed" in line and "--no-cov" in line
        assert not (tmp_path / "s.csv").exists()
    assert main(["smooth", str(log), "-o", str(tmp_path / "s.csv"), "--no-cov"]) == 0
    assert (tmp_path / "s.csv").is_file()


def test_unclear_messages_name_the_fault(log2, tmp_path, capsys):
    """imu.csv a FIFO said 'required file missing' (and a reader of it would block); a debounce longer than the
    stances ran with every change unconfirmed; rosbag --feet left=..,left=.. kept the last."""
    import os
    fifo = tmp_path / "fifo"
    shutil.copytree(log2, fifo)
    (fifo / "imu.csv").unlink()
    os.mkfifo(fifo / "imu.csv")
    line = fail_line(capsys, "filter", fifo, "-o", tmp_path / "e.csv")
    assert f"imu.csv: {fifo / 'imu.csv'} is not a regular file (a FIFO" in line, line
    code, err = run_fail(capsys, "filter", log2, "-o", tmp_path / "d.csv", "--debounce", "1.0", "--no-bias")
    assert code == 0 and re.search(r"note: --debounce 1 s is longer than \d+ of contacts.csv's \d+ stances and swings "
                                   r"\(the shortest 0\.\d+ s\): their changes are never confirmed", err), err
    _, err = run_fail(capsys, "filter", log2, "-o", tmp_path / "d.csv", "--no-bias")
    assert "stances and swings" not in err
    from drs_smoother.errors import DrsError
    from drs_smoother.importers.rosbag import REQUIRED, load_mapping
    given = {**{k: f"/{k}" for k in REQUIRED + ("contacts",)}, "urdf": "u.urdf", "imu_frame": "imu", "feet": "left=a,left=b"}
    with pytest.raises(DrsError, match="--feet: foot left given twice in 'left=a,left=b'"):
        load_mapping(None, given)
