"""Walking-log reader and writer: exact round trips and one-line errors naming file, row and column."""
import json
from dataclasses import replace

import numpy as np
import pytest

from drs_smoother.errors import DrsError, LogFormatError
from drs_smoother.streams import FeetStream
from drs_smoother.logs import read_log, write_log
from drs_smoother.sim import SimConfig, simulate, write_simulation


@pytest.fixture(scope="module")
def sim_log():
    log, extra = simulate(SimConfig(duration_s=2.0, seed=4))
    return log, extra


@pytest.fixture()
def log_dir(sim_log, tmp_path):
    log, extra = sim_log
    return write_simulation(log, extra, tmp_path / "log")


def _assert_same(a, b):
    for name in ("imu", "contacts", "surface", "joints", "feet", "foot_velocity", "groundtruth", "groundtruth_feet"):
        sa, sb = getattr(a, name), getattr(b, name)
        assert (sa is None) == (sb is None), name
        if sa is None:
            continue
        for fa, fb in zip(vars(sa).values(), vars(sb).values()):
            if isinstance(fa, np.ndarray):
                np.testing.assert_array_equal(fa, fb, err_msg=name)
            else:
                assert fa == fb, name


def test_round_trip_is_exact(sim_log, log_dir, tmp_path):
    log, _ = sim_log
    back = read_log(log_dir)
    _assert_same(log, back)
    assert back.metadata.noise == log.metadata.noise
    assert back.metadata.extra == json.loads(json.dumps(log.metadata.extra))
    # write the read log elsewhere and read again: identical
    again = read_log(write_log(back, tmp_path / "again"))
    _assert_same(back, again)
    assert (tmp_path / "again" / "digit_like.urdf").is_file()


def test_feet_csv_log_without_robot(sim_log, tmp_path):
    log, _ = sim_log
    robot = log.robot_model()
    p, R = robot.sole_poses_batch(log.joints.q)
    from drs_smoother.lie import rotation_to_quat_wxyz
    feet = FeetStream(log.joints.t, p, rotation_to_quat_wxyz(R))
    no_robot = replace(log, joints=None, feet=feet, metadata=replace(log.metadata, robot=None), _robot=None)
    back = read_log(write_log(no_robot, tmp_path / "feet"))
    assert back.foot_names == ("left", "right") and back.joints is None
    np.testing.assert_array_equal(back.feet.p_base_sole, p)
    # position-only feet.csv is valid too
    no_quat = replace(no_robot, feet=FeetStream(feet.t, p, None))
    back2 = read_log(write_log(no_quat, tmp_path / "feet2"))
    assert back2.feet.quat_base_sole_wxyz is None
    # a quaternion without its qw columns is not read as position-only: the missing column is named
    d = tmp_path / "feet"
    rows = [line.split(",") for line in (d / "feet.csv").read_text().splitlines()]
    keep = [k for k, c in enumerate(rows[0]) if not c.endswith("_qw")]
    (d / "feet.csv").write_text("\n".join(",".join(r[k] for k in keep) for r in rows) + "\n")
    with pytest.raises(LogFormatError, match=r"feet\.csv: column 'left_qw': missing column"):
        read_log(d)
    # a foot's single empty cell is named itself (not one of its filled columns)
    write_log(no_robot, tmp_path / "feet3")
    _edit_cell(tmp_path / "feet3" / "feet.csv", 100, "left_qx", "")
    with pytest.raises(LogFormatError, match=r"row 101 \(line 102\), column 'left_qx': empty while foot 'left'"):
        read_log(tmp_path / "feet3")


def _edit_cell(path, row, col, value):
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[row + 1].split(",")
    cells[header.index(col)] = value
    lines[row + 1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("file,row,col,value,message", [
    ("imu.csv", 4, "gx", "nan", r"imu\.csv: row 5 \(line 6\), column 'gx': not a finite number"),
    ("imu.csv", 7, "az", "inf", r"imu\.csv: row 8 \(line 9\), column 'az': not a finite number"),
    ("imu.csv", 2, "ay", "abc", r"imu\.csv: row 3 \(line 4\), column 'ay': not a number: 'abc'"),
    ("imu.csv", 3, "t", "0.0", r"imu\.csv: row 4 \(line 5\), column 't': time must be strictly increasing"),
    ("surface.csv", 6, "qw", "0.5", r"surface\.csv: row 7 \(line 8\), column 'qw,qx,qy,qz': quaternion norm"),
    ("groundtruth.csv", 1, "qx", "0.3", r"groundtruth\.csv: row 2 \(line 3\), column 'qw,qx,qy,qz': quaternion norm"),
    ("contacts.csv", 9, "left", "2", r"contacts\.csv: row 10 \(line 11\), column 'left': contact flag must be 0 or 1"),
    ("joints.csv", 0, "left_knee", "", r"joints\.csv: row 1 \(line 2\), column 'left_knee': not a number"),
])
def test_bad_cells_are_named(log_dir, file, row, col, value, message):
    _edit_cell(log_dir / file, row, col, value)
    with pytest.raises(LogFormatError, match=message):
        read_log(log_dir)


def _rename_column(path, old, new):
    lines = path.read_text().splitlines()
    lines[0] = ",".join(new if c == old else c for c in lines[0].split(","))
    path.write_text("\n".join(lines) + "\n")


def test_missing_file_and_column(log_dir):
    (log_dir / "surface.csv").unlink()
    with pytest.raises(LogFormatError, match=r"^surface\.csv: required file missing \(only a log with foot_imu"):
        read_log(log_dir)


def test_missing_column(log_dir):
    _rename_column(log_dir / "imu.csv", "gy", "gyro_y")
    with pytest.raises(LogFormatError, match=r"^imu\.csv: column 'gy': missing column$"):
        read_log(log_dir)


def test_missing_joint_column(log_dir):
    _rename_column(log_dir / "joints.csv", "right_ankle_roll", "rar")
    with pytest.raises(LogFormatError, match=r"joints\.csv: column 'right_ankle_roll': missing column"):
        read_log(log_dir)


def test_unknown_foot_names(log_dir):
    _rename_column(log_dir / "contacts.csv", "right", "rigth")
    with pytest.raises(LogFormatError, match=r"contacts\.csv: column 'rigth': unknown foot name 'rigth'"):
        read_log(log_dir)


def test_unknown_foot_in_foot_velocity(log_dir):
    _rename_column(log_dir / "foot_velocity.csv", "left_vx", "middle_vx")
    with pytest.raises(LogFormatError, match=r"foot_velocity\.csv: column 'left_vx': missing column"):
        read_log(log_dir)
    _rename_column(log_dir / "foot_velocity.csv", "middle_vx", "left_vx")
    text = (log_dir / "foot_velocity.csv").read_text().splitlines()
    text = [text[0] + ",tail_vx"] + [line + ",0" for line in text[1:]]
    (log_dir / "foot_velocity.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(LogFormatError, match=r"foot_velocity\.csv: column 'tail_vx': unknown foot name 'tail'"):
        read_log(log_dir)


def test_unknown_extra_columns_and_files_are_ignored(log_dir):
    text = (log_dir / "imu.csv").read_text().splitlines()
    text = [text[0] + ",temperature"] + [line + ",25.0" for line in text[1:]]
    (log_dir / "imu.csv").write_text("\n".join(text) + "\n")
    (log_dir / "notes.txt").write_text("hello")
    assert read_log(log_dir).imu.gyro_base.shape[1] == 3


def test_urdf_frame_not_found(log_dir):
    meta = json.loads((log_dir / "metadata.json").read_text())
    meta["robot"]["feet"]["left"] = "left_toe"
    (log_dir / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(DrsError, match=r"digit_like\.urdf: frame 'left_toe' not found"):
        read_log(log_dir)


def test_metadata_errors(log_dir):
    meta = json.loads((log_dir / "metadata.json").read_text())
    (log_dir / "metadata.json").write_text(json.dumps({**meta, "version": 2}))
    with pytest.raises(LogFormatError, match="unsupported version 2"):
        read_log(log_dir)
    (log_dir / "metadata.json").write_text(json.dumps({**meta, "noise": {"gyro": -1}}))
    with pytest.raises(LogFormatError, match=r"key 'noise.gyro' must be a non-negative number"):
        read_log(log_dir)
    (log_dir / "metadata.json").write_text("{ not json")
    with pytest.raises(LogFormatError, match=r"metadata\.json: line 1, column 3: invalid JSON"):
        read_log(log_dir)


def test_ragged_and_empty_files(log_dir):
    lines = (log_dir / "imu.csv").read_text().splitlines()
    lines[3] = ",".join(lines[3].split(",")[:-1])
    (log_dir / "imu.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(LogFormatError, match=r"imu\.csv: row 3 \(line 4\): 6 fields, the header has 7"):
        read_log(log_dir)
    (log_dir / "imu.csv").write_text("t,gx,gy,gz,ax,ay,az\n")
    with pytest.raises(LogFormatError, match=r"imu\.csv: no data rows"):
        read_log(log_dir)
    (log_dir / "imu.csv").write_text("")
    with pytest.raises(LogFormatError, match=r"imu\.csv: empty file"):
        read_log(log_dir)


def test_nothing_is_reordered(log_dir):
    """Swapped rows are an error, never silently sorted."""
    lines = (log_dir / "contacts.csv").read_text().splitlines()
    lines[5], lines[6] = lines[6], lines[5]
    (log_dir / "contacts.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(LogFormatError, match=r"contacts\.csv: row 6 \(line 7\), column 't': time must be strictly increasing \(t = 0\.008"):
        read_log(log_dir)


def test_missing_log_folder(tmp_path):
    with pytest.raises(LogFormatError, match="log folder not found"):
        read_log(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(LogFormatError, match="metadata.json: required file missing"):
        read_log(tmp_path / "empty")


@pytest.fixture(scope="module")
def foot_imu_log():
    from drs_smoother.sim.sensors import FootImuConfig
    return simulate(SimConfig(scenario="deck", duration_s=1.5, seed=6, foot_imu=FootImuConfig()))


def test_foot_imu_round_trip_and_a_log_without_surface_csv(foot_imu_log, tmp_path):
    """foot_imu.csv and robot.foot_imus read back exactly; with them surface.csv may be left out, and
    the estimators (which need the surface's motion) then refuse in one line."""
    log, extra = foot_imu_log
    folder = write_simulation(log, extra, tmp_path / "log")
    back = read_log(folder)
    _assert_same(log, back)
    for a, b in ((log.foot_imu.gyro, back.foot_imu.gyro), (log.foot_imu.accel, back.foot_imu.accel)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(back.foot_imu.t, log.foot_imu.t)
    assert back.metadata.robot.foot_imus == log.metadata.robot.foot_imus
    assert len(back.foot_imu.t) != len(back.imu.t)                      # its own clock
    (folder / "surface.csv").unlink()
    no_surface = read_log(folder)
    assert no_surface.surface is None and no_surface.foot_imu is not None
    from drs_smoother.cli import main
    assert main(["filter", str(folder), "-o", str(tmp_path / "est.csv")]) != 0
    assert not (tmp_path / "est.csv").exists()


def test_foot_imu_errors_are_named(foot_imu_log, tmp_path, capsys):
    log, extra = foot_imu_log
    folder = write_simulation(log, extra, tmp_path / "log")
    meta = json.loads((folder / "metadata.json").read_text())
    cases = [
        (lambda m: m["robot"].pop("foot_imus"), r"foot_imu\.csv needs 'robot\.foot_imus'"),
        (lambda m: m["robot"]["foot_imus"]["frames"].update(middle="x"), r"unknown foot 'middle'"),
        (lambda m: m["robot"]["foot_imus"]["frames"].pop("right"), r"no IMU frame for foot 'right'"),
        (lambda m: m["robot"]["foot_imus"].update(gyro="fast"), r"'robot\.foot_imus\.gyro' must be a non-negative"),
        (lambda m: m["robot"]["foot_imus"]["frames"].update(left="left_toe_imu"),
         r"'robot\.foot_imus\.frames\.left': frame 'left_toe_imu' not found in digit_like\.urdf"),
        (lambda m: m["robot"]["foot_imus"]["frames"].update(left="left_knee_link"),
         r"frame 'left_knee_link' is not fixed to the link of the sole 'left_sole'"),
    ]
    for edit, message in cases:
        m = json.loads(json.dumps(meta))
        edit(m)
        (folder / "metadata.json").write_text(json.dumps(m))
        with pytest.raises(LogFormatError, match=message):
            read_log(folder)
    (folder / "metadata.json").write_text(json.dumps(meta))
    (folder / "surface.csv").unlink()
    (folder / "foot_imu.csv").unlink()
    with pytest.raises(LogFormatError, match=r"surface\.csv: required file missing \(only a log with foot_imu\.csv"):
        read_log(folder)


def _urdf_with(log_dir, extra: str, imu_parent: str | None = None) -> None:
    """Add links and joints to the log's URDF (and move the IMU onto another link)."""
    path = log_dir / "digit_like.urdf"
    text = path.read_text().replace("</robot>", extra + "\n</robot>")
    if imu_parent is not None:
        text = text.replace('<joint name="imu_joint" type="fixed"><parent link="base_link"/>',
                            f'<joint name="imu_joint" type="fixed"><parent link="{imu_parent}"/>')
    path.write_text(text)


ARM = ('<joint name="left_shoulder" type="revolute"><parent link="base_link"/><child link="left_arm"/>'
       '<origin xyz="0 0.2 0.3"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
       '<link name="left_arm"/>'
       '<joint name="left_elbow" type="revolute"><parent link="left_arm"/><child link="left_forearm"/>'
       '<origin xyz="0 0 -0.3"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
       '<link name="left_forearm"/>')


def test_joints_off_the_imu_sole_chains_may_be_left_out(sim_log, log_dir, tmp_path, capsys):
    """A URDF with more joints than the log records (arms): joints.csv needs only those between the IMU
    frame and the soles; the others are fixed at their URDF zero, and the run says which."""
    from drs_smoother.cli import main
    from drs_smoother.inekf.inputs import kinematics_from_log
    _urdf_with(log_dir, ARM)
    log = read_log(log_dir)
    assert log.joints.fixed_at_zero == ("left_shoulder", "left_elbow")
    assert log.joints.q.shape[1] == len(sim_log[0].joints.names) + 2
    np.testing.assert_array_equal(kinematics_from_log(log, 0.0).p_base_sole,
                                  kinematics_from_log(sim_log[0], 0.0).p_base_sole)
    again = read_log(write_log(log, tmp_path / "again"))           # written as read: the logged joints
    assert again.joints.fixed_at_zero == log.joints.fixed_at_zero
    capsys.readouterr()
    assert main(["filter", str(log_dir), "-o", str(tmp_path / "est.csv")]) == 0
    assert "2 URDF joints not logged, none between the IMU and a sole, taken as fixed at their URDF zero " \
           "(left_shoulder, left_elbow)" in capsys.readouterr().err


def test_a_joint_between_the_imu_and_the_soles_must_be_logged(log_dir):
    torso = ('<joint name="torso_yaw" type="revolute"><parent link="base_link"/><child link="torso"/>'
             '<origin xyz="0 0 0.3"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/>'
             '</joint><link name="torso"/>')
    _urdf_with(log_dir, torso, imu_parent="torso")
    with pytest.raises(LogFormatError, match=r"joints\.csv: column 'torso_yaw': missing column \(joint 'torso_yaw' "
                                             r"is between the IMU frame and a sole\)"):
        read_log(log_dir)
