"""Streams that contradict each other or the metadata are refused before estimating, in one line naming the
file and what disagrees (log_checks.check_consistency; thresholds in docs/formats.md): a log that passes
every check, and one that fails each."""
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cli_helpers import fail_line
from drs_smoother.cli import main
from drs_smoother.errors import LogFormatError
from drs_smoother.log_checks import check_consistency, check_log
from drs_smoother.streams import ImuStream, JointStream, SurfaceStream
from drs_smoother.logs import read_log
from drs_smoother.sim import SimConfig, simulate

REAL = Path(__file__).resolve().parents[2] / "shared" / "realdata" / "icub-walk-1m"


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("consistency") / "log"
    assert main(["simulate", str(out), "--duration", "2", "--scenario", "deck", "--seed", "3"]) == 0
    return out


@pytest.mark.parametrize("scenario", ["flat", "ship", "rocking-treadmill", "platform", "deck"])
def test_simulated_logs_pass_every_check(scenario):
    log = simulate(SimConfig(scenario=scenario, duration_s=2.0, seed=2))[0]
    check_consistency(log)


@pytest.mark.skipif(not REAL.is_dir(), reason="the iCub walk is not beside the project")
def test_the_real_icub_walk_passes_every_check():
    check_consistency(read_log(REAL))


def _refused(log, match):
    with pytest.raises(LogFormatError, match=match):
        check_log(log)


def test_gravity_that_points_up_or_is_not_in_metres_per_second_squared(folder):
    log = read_log(folder)
    _refused(replace(log, metadata=replace(log.metadata, gravity=(0.0, 0.0, 9.81))),
             r"metadata.json: gravity \[0, 0, 9.81\] does not point down")
    _refused(replace(log, metadata=replace(log.metadata, gravity=(0.0, 0.0, -1.0))),
             r"metadata.json: gravity \[0, 0, -1\]: \|g\| = 1.00 m/s\^2 while imu.csv's specific force averages \d+\.\d\d m/s")


def test_joint_angles_in_degrees(folder):
    log = read_log(folder)
    j = log.joints
    _refused(replace(log, joints=JointStream(j.t, j.names, np.degrees(j.q), j.fixed_at_zero)),
             r"joints.csv: column \w+: \d+% of the rows outside the URDF's limits .* \(degrees\?\)")


def test_an_imu_mounted_upside_down(folder):
    log = read_log(folder)
    flip = np.array([1.0, -1.0, -1.0])            # 180 deg about x: gy, gz, ay, az negated
    imu = log.imu
    _refused(replace(log, imu=ImuStream(imu.t, imu.gyro_base * flip, imu.accel_base * flip)),
             r"imu.csv against the leg kinematics: the feet in contact .* above the IMU .* \(upside down\?\)")


def test_a_jump_in_the_surface_pose(folder):
    log = read_log(folder)
    s = log.surface
    p = s.p_world_surface.copy()
    p[len(p) // 2:, 0] += 10.0
    _refused(replace(log, surface=SurfaceStream(s.t, p, s.quat_world_surface_wxyz, s.v_world_surface,
                                                 s.w_world_surface)),
             r"surface.csv: rows \d+-\d+ \(t = .*\): the pose moves 10\.\d+ m .* a jump in the stream")


def _edited_metadata(folder, tmp_path, edit):
    out = tmp_path / "edited"
    shutil.copytree(folder, out)
    text = (out / "metadata.json").read_text()
    (out / "metadata.json").write_text(edit(text))
    return out


def test_metadata_contradictions_are_one_line(folder, tmp_path, capsys):
    meta = json.loads((folder / "metadata.json").read_text())
    feet = meta["robot"]["feet"]
    left, right = list(feet)
    # a key given twice: the last one won, silently
    twice = _edited_metadata(folder, tmp_path / "a", lambda t: t.replace('"gravity"', '"gravity": [0, 0, -9.81], "gravity"', 1))
    assert "metadata.json: key 'gravity' given twice" in fail_line(capsys, "filter", twice, "-o", tmp_path / "e.csv")
    # both feet on one frame
    same = _edited_metadata(folder, tmp_path / "b", lambda t: t.replace(f'"{feet[right]}"', f'"{feet[left]}"'))
    line = fail_line(capsys, "filter", same, "-o", tmp_path / "e.csv")
    assert f"metadata.json: feet {left} and {right} both name the frame '{feet[left]}'" in line
    # the IMU's frame is a sole
    sole = _edited_metadata(folder, tmp_path / "c", lambda t: t.replace(f'"imu_frame": "{meta["robot"]["imu_frame"]}"',
                                                                       f'"imu_frame": "{feet[left]}"'))
    line = fail_line(capsys, "filter", sole, "-o", tmp_path / "e.csv")
    assert f"metadata.json: imu_frame '{feet[left]}' is the sole frame of foot {left}" in line
    assert not (tmp_path / "e.csv").exists()


def test_an_imu_hole_past_the_limit_is_refused_and_a_shorter_one_noted(folder):
    """A 5 s gap in imu.csv ran with a note, then a yaw std of 0.017 rad beside a 45-52 deg yaw error: past
    IMU_GAP_LIMIT_S (1 s) the log is refused naming the interval; a 0.5 s hole is noted."""
    log = read_log(folder)
    imu = log.imu
    for gap, refused in ((1.2, True), (0.5, False)):
        keep = (imu.t < 0.6) | (imu.t > 0.6 + gap)
        holed = replace(log, imu=ImuStream(imu.t[keep], imu.gyro_base[keep], imu.accel_base[keep]))
        if refused:
            _refused(holed, r"imu.csv: no sample for 1\.2\d s \(0\.60-1\.8\d s\): .* cannot bridge more than 1 s")
        else:
            assert any(n.startswith("imu.csv: a hole in the middle of the stream, 0.5") for n in check_log(holed))


def _swapped_flags(log):
    c = log.contacts
    return replace(log, contacts=replace(c, in_contact=c.in_contact[:, ::-1].copy()))


def test_feet_swapped_in_the_metadata_or_the_contact_columns(folder, tmp_path, capsys):
    """Feet swapped in metadata.json ran to exit 0 with the flags applied to the swinging foot; the flagged
    foot above the other in single support is refused, on a simulated walk and on the real iCub walk."""
    meta = json.loads((folder / "metadata.json").read_text())
    feet = meta["robot"]["feet"]
    left, right = list(feet)
    swap = _edited_metadata(folder, tmp_path, lambda t: t.replace(f'"{feet[left]}"', '"@"')
                            .replace(f'"{feet[right]}"', f'"{feet[left]}"').replace('"@"', f'"{feet[right]}"'))
    line = fail_line(capsys, "filter", swap, "-o", tmp_path / "e.csv")
    assert (f"contacts.csv against the leg kinematics: in " in line and f"are the feet {left} and {right} swapped"
            in line), line
    _refused(_swapped_flags(read_log(folder)), r"the foot flagged in contact is more than 1 cm above the other one")
    if REAL.is_dir():
        _refused(_swapped_flags(read_log(REAL)), r"the foot flagged in contact is more than 1 cm above the other one")


def test_streams_on_another_clock_are_refused(folder):
    """joints.csv 100 s later than imu.csv ran to exit 0 with the legs never measured; an offset of a
    quarter of the span (0.5 s, a step) passes the overlap and is found by the flags against the legs."""
    log = read_log(folder)
    j = log.joints
    span = float(log.imu.t[-1] - log.imu.t[0])
    _refused(replace(log, joints=JointStream(j.t + 100.0, j.names, j.q, j.fixed_at_zero)),
             r"joints.csv covers 100\.\d\d-10\d\.\d\d s and imu.csv \d\.\d\d-\d\.\d\d s: they overlap 0 % .* an offset "
             r"of \+100\.00 s between their clocks\?")
    _refused(replace(log, joints=JointStream(j.t + 0.25 * span, j.names, j.q, j.fixed_at_zero)),
             r"the foot flagged in contact is more than 1 cm above .* or are contacts.csv and the kinematics on clocks "
             r"offset by a step\?")
    c = log.contacts
    _refused(replace(log, contacts=replace(c, t=c.t + 100.0)), r"contacts.csv starts at 10\d\.\d\d s, after imu.csv ends")
