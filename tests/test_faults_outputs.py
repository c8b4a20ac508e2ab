"""Outputs are whole or untouched: no output may overwrite an input or another output, a log is
written into a new or empty folder (--force replaces the log files there), and a write that fails
half-way leaves the previous file as it was."""
from pathlib import Path

import numpy as np
import pytest

from drs_smoother.cli import main
from cli_helpers import fail_line
from drs_smoother.tables import write_table


@pytest.fixture(scope="module")
def log2(tmp_path_factory):
    out = tmp_path_factory.mktemp("faults") / "log"
    assert main(["simulate", str(out), "--duration", "2"]) == 0
    return out


def test_an_output_that_is_an_input_is_refused(log2, capsys):
    before = (log2 / "imu.csv").read_bytes()
    assert "-o: " in fail_line(capsys, "filter", log2, "-o", log2 / "imu.csv") and "is an input of this run" in \
        fail_line(capsys, "smooth", log2, "-o", log2 / "imu.csv")
    assert (log2 / "imu.csv").read_bytes() == before


def test_two_outputs_on_one_file_and_a_directory_are_refused(log2, tmp_path, capsys):
    assert "--tum" in fail_line(capsys, "filter", log2, "-o", tmp_path / "same.tum", "--tum")
    assert not (tmp_path / "same.tum").exists()
    (tmp_path / "dir").mkdir()
    assert "is a directory" in fail_line(capsys, "filter", log2, "-o", tmp_path / "dir")


def test_simulate_and_import_refuse_a_non_empty_folder_and_force_removes_the_old_log(tmp_path, capsys):
    out = tmp_path / "log"
    assert main(["simulate", str(out), "--duration", "1", "--camera"]) == 0
    assert (out / "frames").is_dir() and (out / "frames.csv").exists()
    (out / "notes.txt").write_text("mine\n")
    meta = (out / "metadata.json").read_bytes()
    assert "is not empty" in fail_line(capsys, "simulate", out, "--duration", "1")
    assert (out / "metadata.json").read_bytes() == meta
    from drs_smoother.crosscheck import staircase_source
    assert "is not empty" in fail_line(capsys, "import", "gtsam-legged", staircase_source(), out)
    assert main(["simulate", str(out), "--duration", "1", "--force"]) == 0
    assert not (out / "frames").exists() and not (out / "frames.csv").exists()      # the old camera log is gone
    assert (out / "notes.txt").read_text() == "mine\n"                                # not a log file: kept
    assert (out / "foot_velocity.csv").exists()


def test_a_write_that_fails_half_way_leaves_the_previous_file(tmp_path):
    path = tmp_path / "contacts.csv"
    write_table(path, ["a"], np.arange(3.0), np.ones((3, 1)), int_cols=1)
    before = path.read_bytes()
    data = np.ones((50000, 1))
    data[30000, 0] = np.nan                     # an integer column cannot hold NaN: fails in the second chunk
    with pytest.raises(ValueError):
        write_table(path, ["a"], np.arange(50000.0), data, int_cols=1)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["contacts.csv"]          # no temporary file left


def _corrupt(log2, tmp_path, name, edit):
    import shutil
    out = tmp_path / "bad"
    shutil.copytree(log2, out)
    p = out / name
    p.write_text(edit(p.read_text()))
    return out


def test_corrupted_cells_and_headers_are_named(log2, tmp_path, capsys):
    """1e300 in an accelerometer cell, '1_000', a UTF-8 byte-order mark, version "1" as a string."""
    def cell(value):
        def edit(text):
            lines = text.splitlines()
            parts = lines[5].split(",")
            parts[4] = value
            lines[5] = ",".join(parts)
            return "\n".join(lines) + "\n"
        return edit
    err = fail_line(capsys, "filter", _corrupt(log2, tmp_path / "a", "imu.csv", cell("1e300")), "-o", tmp_path / "e.csv")
    assert "imu.csv: row 5 (line 6), column 'ax': 1e+300 is not a plausible accelerometer reading" in err
    err = fail_line(capsys, "filter", _corrupt(log2, tmp_path / "b", "imu.csv", cell("1_000")), "-o", tmp_path / "e.csv")
    assert "imu.csv: row 5 (line 6), column 'ax': not a number: '1_000'" in err
    bom = _corrupt(log2, tmp_path / "c", "imu.csv", lambda text: "\ufeff" + text)
    assert main(["filter", str(bom), "-o", str(tmp_path / "bom.csv")]) == 0
    ver = _corrupt(log2, tmp_path / "d", "metadata.json", lambda text: text.replace('"version": 1', '"version": "1"'))
    assert "key 'version': unsupported version '1' (a str; the version is the number 1)" in \
        fail_line(capsys, "filter", ver, "-o", tmp_path / "e.csv")


@pytest.mark.parametrize("flag, value, message", [("--duration", "nan", "must be finite"), ("--duration", "inf",
                         "must be finite"), ("--imu-rate", "nan", "must be finite"), ("--seed", "-5", "must be >= 0"),
                         ("--belt-speed", "nan", "--belt-speed: must be finite")])
def test_simulate_flags_are_checked(tmp_path, capsys, flag, value, message):
    assert message in fail_line(capsys, "simulate", tmp_path / "log", flag, value)
    assert not (tmp_path / "log").exists()


def test_time_stamps_in_nanoseconds_are_named(log2, tmp_path, capsys):
    def to_ns(text):
        lines = text.splitlines()
        return "\n".join([lines[0]] + [f"{int(float(r.split(',')[0]) * 1e9) + 1_700_000_000_000_000_000},"
                                       + r.split(",", 1)[1] for r in lines[1:]]) + "\n"
    bad = _corrupt(log2, tmp_path, "imu.csv", to_ns)
    err = fail_line(capsys, "filter", bad, "-o", tmp_path / "e.csv")
    assert "imu.csv: column 't': the median interval is" in err and "nanoseconds" in err


def test_outputs_keep_the_usual_file_mode(log2, tmp_path):
    import os
    import stat
    est = tmp_path / "est.csv"
    assert main(["filter", str(log2), "-o", str(est)]) == 0
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(est.stat().st_mode) == 0o666 & ~umask          # not the temporary file's 0600
    est.chmod(0o640)
    assert main(["filter", str(log2), "-o", str(est)]) == 0
    assert stat.S_IMODE(est.stat().st_mode) == 0o640                   # a replaced file keeps its mode


def test_force_never_deletes_the_runs_own_inputs(tmp_path, capsys):
    import shutil
    from drs_smoother.crosscheck import staircase_source
    src = tmp_path / "src"
    shutil.copytree(staircase_source(), src)
    assert "holds an input of this run" in fail_line(capsys, "import", "gtsam-legged", src, src, "--force")
    assert (src / "imu.csv").exists() and (src / "contacts.csv").exists()


def test_lagged_estimates_are_a_fixed_lag_option(log2, tmp_path, capsys):
    assert "--estimates: only with --mode fixed-lag" in fail_line(capsys, "smooth", log2, "-o", tmp_path / "e.csv",
                                                              "--estimates", "lagged")


def test_evaluate_an_estimate_outside_the_ground_truth_names_both_spans(log2, tmp_path, capsys):
    est = tmp_path / "est.csv"
    assert main(["filter", str(log2), "-o", str(est)]) == 0
    rows = est.read_text().splitlines()
    shifted = [rows[0]] + [f"{float(r.split(',')[0]) + 100.0!r}," + r.split(",", 1)[1] for r in rows[1:]]
    est.write_text("\n".join(shifted) + "\n")
    err = fail_line(capsys, "evaluate", log2, est)
    assert "groundtruth.csv covers" in err and "the estimate [100." in err and "overlap" in err and "--start" not in err


def test_a_full_disk_or_a_read_only_folder_gives_one_line_and_keeps_the_previous_output(log2, tmp_path, capsys,
                                                                                      monkeypatch):
    import os
    from drs_smoother import atomic
    est = tmp_path / "est.csv"
    est.write_text("previous\n")

    def full(src, dst):
        raise OSError(28, "No space left on device", str(dst))
    monkeypatch.setattr(atomic.os, "replace", full)
    msg = fail_line(capsys, "filter", log2, "-o", est)
    assert "No space left on device (that file left as it was)" in msg and str(est) in msg
    assert est.read_text() == "previous\n" and sorted(p.name for p in tmp_path.iterdir()) == ["est.csv"]
    monkeypatch.undo()
    monkeypatch.setattr(atomic.os, "access", lambda path, mode: Path(path) != tmp_path)   # root writes anywhere
    assert f"-o: cannot write into {tmp_path}" in fail_line(capsys, "smooth", log2, "-o", est)
    assert est.read_text() == "previous\n"


def test_simulate_onto_an_existing_file_is_refused(tmp_path, capsys):
    (tmp_path / "afile").write_text("mine\n")
    assert "OUT: " in fail_line(capsys, "simulate", tmp_path / "afile", "--duration", "1")
    assert (tmp_path / "afile").read_text() == "mine\n"


def test_a_closed_stdout_pipe_is_not_reported_as_an_error():
    """`drs-smoother evaluate ... | head -1`: the reader leaving is no error of the run (no message,
    no traceback), exit status 1."""
    import subprocess
    import sys
    child = ("import sys\nfrom drs_smoother import cli\n"
             "def table(args):\n    for _ in range(10000):\n        print('row ' * 20)\n    return 0\n"
             "p = cli.build_parser()\ncli.build_parser = lambda: p\n"
             "p._subparsers._group_actions[0].choices['evaluate'].set_defaults(func=table)\n"
             "sys.exit(cli.main(['evaluate', 'LOG', 'EST.csv']))\n")
    proc = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.readline()
    proc.stdout.close()                                  # as `head -1` does
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 1 and err == "", err


def test_an_output_through_proc_or_dev_is_written_directly_never_renamed_over(log2, tmp_path):
    """-o /dev/stdout > out.csv: /dev/stdout is a symlink to the process's own descriptor. Renaming over it
    replaced the system's link (run as root) and left out.csv empty. Here a link of the same kind in tmp_path
    (a regression renames over it, not over the system's): the rows reach the descriptor, the link stays a link,
    and no sidecar is written beside it."""
    import subprocess
    import sys
    link = tmp_path / "stdout"
    link.symlink_to("/proc/self/fd/1")
    with open(tmp_path / "out.csv", "w") as fh:
        run = subprocess.run([sys.executable, "-m", "drs_smoother.cli", "filter", str(log2), "-o", str(link)],
                             stdout=fh, stderr=subprocess.PIPE, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    rows = (tmp_path / "out.csv").read_text().splitlines()
    assert rows[0].startswith("t,px,py,pz") and len(rows) > 900
    assert link.is_symlink() and not (tmp_path / "stdout.json").exists()


def test_dash_is_standard_output(log2, capsys):
    assert main(["filter", str(log2), "-o", "-"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("t,px,py,pz") and len(out) > 900


def test_a_named_pipe_without_a_reader_is_refused_and_with_one_is_written(log2, tmp_path, capsys):
    import os
    import threading
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    assert "a named pipe with no reader" in fail_line(capsys, "filter", log2, "-o", fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(open(fifo).read()))
    reader.start()
    import time
    time.sleep(0.2)                       # the reader opens the pipe first
    assert main(["filter", str(log2), "-o", str(fifo)]) == 0
    reader.join(60)
    assert got and got[0].startswith("t,px,py,pz") and not (tmp_path / "fifo.json").exists()


def test_a_symlink_loop_is_one_line(log2, tmp_path, capsys):
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    assert fail_line(capsys, "filter", tmp_path / "a", "-o", tmp_path / "e.csv").endswith("a: a symlink loop")
    assert fail_line(capsys, "filter", log2, "-o", tmp_path / "a").endswith("-o: " + str(tmp_path / "a") +
                                                                            ": a symlink loop")
    assert "--tum: not with -o -" in fail_line(capsys, "filter", log2, "-o", "-", "--tum")


@pytest.fixture(scope="module")
def small_study():
    from drs_smoother.sim import SimConfig, simulate
    from drs_smoother.study import StudyConfig, run_study
    log = simulate(SimConfig(duration_s=2.0, seed=1))[0]
    runs = [run_study(log, StudyConfig(trials=2, duration_s=2.0, seed=seed, settle_s=1.0,
                                       estimators=("proposed", "position-only")), workers=1) for seed in (0, 1)]
    return log, runs


def test_a_study_is_replaced_as_a_set_or_not_at_all(small_study, tmp_path, monkeypatch):
    """An interrupt (Ctrl-C, or SIGTERM, which the command line raises where the command is) while a study is
    written over an earlier one: the folder keeps the earlier study's files, whole, and no temporary file (it
    held new tables beside the old figure, and a .study.png.*.part); a finished write replaces them all."""
    from drs_smoother import plots, study as study_module
    from drs_smoother.cli import Terminated
    log, (old, new) = small_study
    out = tmp_path / "study"
    study_module.write_study(old, out, log)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    plot = plots.plot_study
    for stop in (KeyboardInterrupt, Terminated):
        def stopped(*args, stop=stop, **kwargs):
            plot(*args, **kwargs)                     # the figure written, then the signal arrives
            raise stop
        monkeypatch.setattr(plots, "plot_study", stopped)
        with pytest.raises(stop):
            study_module.write_study(new, out, log)
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    monkeypatch.setattr(plots, "plot_study", plot)
    study_module.write_study(new, out, log)
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert set(after) == set(before) and all(after[n] != before[n] for n in ("results.md", "trials.csv"))


def test_sigterm_is_raised_where_the_command_is_and_exits_143(monkeypatch, capsys):
    """main() turns SIGTERM into an exception in the running command (so atomic writes clean up), says it, and
    puts the previous handler back."""
    import signal
    from drs_smoother.cli import Terminated, _terminate
    with pytest.raises(Terminated):
        _terminate(signal.SIGTERM, None)
    seen = {}

    def command(args):
        seen["handler"] = signal.getsignal(signal.SIGTERM)
        raise Terminated
    import argparse

    class Parser:
        def parse_args(self, argv):
            return argparse.Namespace(func=command, command="demo")
    monkeypatch.setattr("drs_smoother.cli.build_parser", Parser)
    previous = signal.getsignal(signal.SIGTERM)
    assert main(["demo"]) == 143 and "terminated" in capsys.readouterr().err
    assert seen["handler"] is _terminate and signal.getsignal(signal.SIGTERM) is previous


def test_the_sidecar_vouches_for_the_log_as_it_was_read(log2, tmp_path, capsys, monkeypatch):
    """metadata.json edited while the run goes: the sidecar's hash is the log's as read at the start (it was the
    edited one's, taken at the end), and a warning says the log changed."""
    import json
    import shutil
    from drs_smoother import estimates
    from drs_smoother.provenance import log_fingerprint
    log = tmp_path / "log"
    shutil.copytree(log2, log)
    before = log_fingerprint(log)
    write = estimates.write_estimate_csv

    def edit_then_write(est, path):
        (log / "metadata.json").write_text((log / "metadata.json").read_text() + " ")
        return write(est, path)
    monkeypatch.setattr(estimates, "write_estimate_csv", edit_then_write)
    assert main(["filter", str(log), "-o", str(tmp_path / "e.csv")]) == 0
    assert "changed during the run" in capsys.readouterr().err
    record = json.loads((tmp_path / "e.json").read_text())
    assert record["log_sha256"] == before != log_fingerprint(log) and "log_sha256" not in record["options"]


def test_ctrl_c_while_modules_load_is_one_line(monkeypatch, capsys, tmp_path):
    """Ctrl-C in the first 0.6 s of a command gave a KeyboardInterrupt traceback (the command line's import), or
    gtsam's 'ImportError: initialization failed' (its C extension loading) with exit 1: both are exit 130."""
    import signal
    import sys
    from drs_smoother import entry
    from drs_smoother.cli import main, parser

    def loading_gtsam(args):
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt:
            raise ImportError("initialization failed") from None

    monkeypatch.setattr(parser, "cmd_filter", loading_gtsam)
    assert main(["filter", str(tmp_path), "-o", str(tmp_path / "e.csv")]) == 130
    assert capsys.readouterr().err.strip() == "drs-smoother: interrupted"

    def broken(args):
        raise ImportError("a missing module")

    monkeypatch.setattr(parser, "cmd_filter", broken)
    with pytest.raises(ImportError, match="a missing module"):         # not an interrupt: not hidden
        main(["filter", str(tmp_path), "-o", str(tmp_path / "e.csv")])

    class Interrupting:
        def find_spec(self, name, path=None, target=None):
            if name == "drs_smoother.cli":
                raise KeyboardInterrupt
            return None

    monkeypatch.delitem(sys.modules, "drs_smoother.cli")
    monkeypatch.setattr(sys, "meta_path", [Interrupting(), *sys.meta_path])
    assert entry.main() == 130 and capsys.readouterr().err.strip() == "drs-smoother: interrupted"


def test_the_pipe_probe_keeps_the_reader_until_the_output_is_written(tmp_path):
    """atomic_path's check that a named pipe has a reader opens it for writing; closing that probe before the
    output's own open gave the reader its end of file first (it left, and the output then waited for a reader
    forever: a suite run hung so). The probe now stays open until the output is written."""
    import os
    import threading
    import time

    from drs_smoother.atomic import atomic_path
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(open(fifo).read()))
    reader.start()
    time.sleep(0.2)
    with atomic_path(fifo) as path:
        time.sleep(0.3)                 # the reader had its end of file by now if the probe were closed
        fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)      # ENXIO once the reader left
        os.write(fd, b"t,px\n")
        os.close(fd)
    reader.join(10)
    assert got == ["t,px\n"]
