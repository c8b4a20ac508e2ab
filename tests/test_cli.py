"""The command line, command by command: the flags users rely on change the written files and
the printed figures as their help says. Short logs (1-2.5 s) are simulated once per module; every
command runs in-process through drs_smoother.cli.main, except one run of the installed script."""
from __future__ import annotations

import csv
import filecmp
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drs_smoother.cli import main
from cli_helpers import fail_line, run_fail
from drs_smoother.estimates import read_estimate_csv
from drs_smoother.logs import read_log

IMU_HZ = 500.0
DURATION = 2.5          # s, of the main log the estimators run on
STREAM_FILES = ("imu.csv", "joints.csv", "contacts.csv", "surface.csv", "foot_velocity.csv", "groundtruth.csv")
BIAS_COLUMNS = ["bgx", "bgy", "bgz", "bax", "bay", "baz"]


# --------------------------------------------------------------------------- helpers

def run(capsys, *args) -> tuple[str, str]:
    """main(args) must succeed; its stdout and stderr."""
    capsys.readouterr()
    assert main([str(a) for a in args]) == 0
    out = capsys.readouterr()
    return out.out, out.err


def help_text(capsys, *cmd) -> str:
    """`drs-smoother CMD --help` must exit 0; its stdout."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main([*cmd, "--help"])
    assert exc.value.code == 0
    return capsys.readouterr().out


def header(path: Path) -> list[str]:
    return Path(path).read_text().split("\n", 1)[0].split(",")


def table(path: Path) -> dict[str, np.ndarray]:
    """A CSV by column name, read with numpy (independent of the project's readers)."""
    names = header(path)
    a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: a[:, i] for i, n in enumerate(names)}


def rmse_v_after(est_csv: Path, log, settle_s: float) -> float:
    """Velocity RMSE (norm of the 3-D error) after settle_s, computed here from the two CSV files."""
    e, g = table(est_csv), table(log.folder / "groundtruth.csv")
    assert np.array_equal(e["t"], g["t"])          # the filter estimates at every IMU = ground-truth stamp
    dv = np.stack([e[c] - g[c] for c in ("vx", "vy", "vz")], axis=1)
    after = e["t"] >= e["t"][0] + settle_s
    return float(np.sqrt(np.mean(np.sum(dv[after] ** 2, axis=1))))


def transitions(t: np.ndarray, flags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Times where a 0/1 column rises and falls."""
    d = np.diff(flags.astype(int))
    return t[1:][d > 0], t[1:][d < 0]


def support_switch_times(est_csv: Path) -> np.ndarray:
    """Times where the support contact point d (dx, dy, dz) jumps by more than 5 cm (a support switch)."""
    e = table(est_csv)
    d = np.stack([e["dx"], e["dy"], e["dz"]], axis=1)
    jump = np.flatnonzero(np.linalg.norm(np.diff(d, axis=0), axis=1) > 0.05) + 1
    t = e["t"][jump]
    return t[t > 0.05]                               # not the placement at the first sample


# --------------------------------------------------------------------------- shared logs

@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Short logs, simulated once through the CLI: main (rocking treadmill, DURATION, the one the
    estimators run on), bias (2 s, --imu-bias) and camera (2 s, 10 Hz frames, no foot_velocity.csv)."""
    root = tmp_path_factory.mktemp("cli_logs")
    specs = {"main": ["--duration", str(DURATION), "--seed", "1"],
             "bias": ["--duration", "2", "--seed", "1", "--imu-bias"],
             "camera": ["--duration", "2", "--seed", "2", "--camera", "--camera-rate", "10"]}
    for name, flags in specs.items():
        assert main(["simulate", str(root / name), *flags]) == 0
    return {name: read_log(root / name) for name in specs} | {"root": root}


@pytest.fixture(scope="module")
def filtered(logs):
    """The default filter run on the main log (with --tum): the baseline the flag tests compare with."""
    out = logs["root"] / "est_default.csv"
    assert main(["filter", str(logs["main"].folder), "-o", str(out), "--tum"]) == 0
    return out


# --------------------------------------------------------------------------- --help

HELP_FLAGS = {
    ("simulate",): ["OUT", "--scenario", "--duration", "--seed", "--belt-speed", "--imu-rate", "--jitter",
                    "--contact-delay", "--imu-bias", "--noise-free", "--camera", "--keep-foot-velocity",
                    "--camera-rate", "--exposure", "--pixel-noise", "rocking-treadmill", "flat", "ship"],
    ("detect",): ["LOG", "aruco.csv"],
    ("filter",): ["LOG", "--output", "--variant", "--tum", "--debounce", "--contacts", "--bias", "--no-bias", "--noise",
                  "proposed", "position-only", "static-contact"],
    ("smooth",): ["LOG", "--output", "--mode", "batch", "fixed-lag", "--lag", "--keyframe-rate", "--variant",
                  "--debounce", "--contacts", "--no-cov", "--cov-every", "--tum", "--no-bias"],
    ("replay",): ["LOG", "--estimator", "--speed", "--deadline", "--tolerance", "--lag", "--keyframe-rate",
                  "--variant", "--debounce", "--contacts", "--json"],
    ("import",): ["FORMAT", "gtsam-legged", "rosbag"],
    ("import", "gtsam-legged"): ["SRC", "OUT", "--body-p-imu", "--noise"],
    ("import", "rosbag"): ["BAG", "OUT", "--topics", "--imu", "--joints", "--contacts", "--groundtruth", "--surface",
                           "--urdf", "--imu-frame", "--feet", "--belt-velocity", "--stamp", "--noise"],
    ("evaluate",): ["LOG", "EST.csv", "--json", "--settle", "--align"],
    ("study",): ["--trials", "--scenario", "--duration", "--seed", "--out", "--estimators", "--workers",
                 "--scheduler", "--yaw-deg", "--roll-pitch-deg", "--velocity", "--position", "--lag", "--settle"],
    ("demo",): ["--out", "--duration"],
    ("report",): ["LOG", "EST.csv", "--output", "--settle", "--title"],
    ("tune",): ["LOG", "--variant", "--contacts", "--debounce", "--no-bias", "--no-check", "--json", "--write"],
}
COMMANDS = ["simulate", "detect", "filter", "smooth", "replay", "import", "evaluate", "tune", "report", "study",
            "demo"]


@pytest.mark.parametrize("cmd", list(HELP_FLAGS), ids=" ".join)
def test_subcommand_help_names_its_flags(cmd, capsys):
    text = help_text(capsys, *cmd)
    assert text.startswith(f"usage: drs-smoother {' '.join(cmd)} ")
    # whole tokens: --bias is not found inside --no-bias, nor --imu inside --imu-frame
    missing = [f for f in HELP_FLAGS[cmd] if not re.search(rf"(?<![\w-]){re.escape(f)}(?![\w-])", text)]
    assert not missing, f"{' '.join(cmd)} --help does not name {missing}"


def test_top_level_help_lists_every_command(capsys):
    text = help_text(capsys)
    listed = re.findall(r"^    (\S+)\s", text, flags=re.M)
    assert listed == COMMANDS


def test_installed_console_script_help():
    script = Path(sys.executable).parent / "drs-smoother"
    assert script.is_file(), f"the console script is not installed beside {sys.executable}"
    r = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: drs-smoother")
    assert "{" + ",".join(COMMANDS) + "}" in r.stdout


# --------------------------------------------------------------------------- simulate

def test_simulate_scenarios_and_duration(tmp_path, capsys):
    _, err = run(capsys, "simulate", tmp_path / "flat", "--scenario", "flat", "--duration", "1.5")
    assert "flat, 1.5 s, seed 0" in err
    run(capsys, "simulate", tmp_path / "ship", "--scenario", "ship", "--duration", "1.5")
    flat, ship = read_log(tmp_path / "flat"), read_log(tmp_path / "ship")
    for log in (flat, ship):
        assert log.imu.t[0] == 0.0 and 1.5 - 1 / IMU_HZ - 1e-9 <= log.imu.t[-1] <= 1.5
        assert len(log.imu.t) == int(1.5 * IMU_HZ) + 1
        assert log.groundtruth.t[-1] <= 1.5 and log.surface.t[-1] <= 1.5
    meta = {n: json.loads((tmp_path / n / "metadata.json").read_text()) for n in ("flat", "ship")}
    assert meta["flat"]["simulation"]["scenario"] == "flat" and meta["ship"]["simulation"]["scenario"] == "ship"
    assert meta["flat"]["belt_velocity_surface"] == meta["ship"]["belt_velocity_surface"] == [0.0, 0.0, 0.0]
    # the flat floor stands still at the origin; the deck heaves and rolls
    s = flat.surface
    assert np.all(s.p_world_surface == 0) and np.all(s.v_world_surface == 0) and np.all(s.w_world_surface == 0)
    assert np.allclose(np.abs(s.quat_world_surface_wxyz[:, 0]), 1.0, atol=1e-5)   # noise 0.0005 rad only
    s = ship.surface
    assert np.ptp(s.p_world_surface[:, 2]) > 0.1                                   # heave 0.3 m
    assert np.max(np.abs(s.w_world_surface)) > 0.02
    assert np.min(np.abs(s.quat_world_surface_wxyz[:, 0])) < 0.9995                # tilted by >= 3.6 deg


def test_simulate_seed_reproducible(tmp_path, capsys):
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        run(capsys, "simulate", tmp_path / name, "--scenario", "flat", "--duration", "1", "--seed", seed)
    for f in STREAM_FILES + ("metadata.json",):
        assert filecmp.cmp(tmp_path / "a" / f, tmp_path / "b" / f, shallow=False), f
    for f in ("imu.csv", "joints.csv", "contacts.csv", "foot_velocity.csv"):
        assert not filecmp.cmp(tmp_path / "a" / f, tmp_path / "c" / f, shallow=False), f
    # the truth does not depend on the seed (ground truth at the unjittered IMU clock)
    assert filecmp.cmp(tmp_path / "a" / "groundtruth.csv", tmp_path / "c" / "groundtruth.csv", shallow=False)
    assert json.loads((tmp_path / "c" / "metadata.json").read_text())["simulation"]["seed"] == 6


def test_simulate_belt_speed(logs, tmp_path, capsys):
    run(capsys, "simulate", tmp_path / "fast", "--duration", "2", "--seed", "1", "--belt-speed", "0.8")
    fast, default = read_log(tmp_path / "fast"), logs["main"]
    assert fast.metadata.extra["belt_velocity_surface"] == [-0.8, 0.0, 0.0]
    assert default.metadata.extra["belt_velocity_surface"] == [-0.4, 0.0, 0.0]
    # the surface point under a sole moves with the belt (pitch 3 deg: cos ~ 1, rocking terms average out)
    assert np.mean(fast.foot_velocity.v_world[..., 0]) == pytest.approx(-0.8, abs=0.02)
    assert np.mean(default.foot_velocity.v_world[..., 0]) == pytest.approx(-0.4, abs=0.02)
    # the gait walks at 0.4 m/s on the belt: in place at the default speed, carried back at 0.8 m/s
    assert np.mean(default.groundtruth.v_world_base[:, 0]) == pytest.approx(0.0, abs=0.02)
    assert np.mean(fast.groundtruth.v_world_base[:, 0]) == pytest.approx(-0.4, abs=0.02)


def test_simulate_imu_rate_and_jitter(logs, tmp_path, capsys):
    run(capsys, "simulate", tmp_path / "slow", "--duration", "1", "--imu-rate", "100", "--jitter", "0")
    run(capsys, "simulate", tmp_path / "shaky", "--duration", "1", "--jitter", "5e-4")
    slow, shaky = read_log(tmp_path / "slow"), read_log(tmp_path / "shaky")
    assert len(slow.imu.t) == 101 and np.allclose(np.diff(slow.imu.t), 0.01, rtol=0, atol=1e-12)
    for s in (slow.joints, slow.contacts):            # --imu-rate sets encoders and contacts too; no jitter
        assert np.allclose(np.diff(s.t), 0.01, rtol=0, atol=1e-12)
    assert np.median(np.diff(slow.surface.t)) == pytest.approx(1 / 200.0)   # the surface keeps its own rate
    # jitter moves the stamps of every stream but the IMU: the spacing spreads by ~ sqrt(2) jitter
    # (each stamp clipped to 40 % of the 2 ms period)
    assert np.ptp(np.diff(shaky.imu.t)) < 1e-12
    for s in (shaky.joints, shaky.contacts, shaky.surface):
        assert 0.6 * np.sqrt(2) * 5e-4 < np.std(np.diff(s.t)) < 1.1 * np.sqrt(2) * 5e-4
    default = np.std(np.diff(logs["main"].contacts.t))   # default jitter 2e-4
    assert 0.8 * np.sqrt(2) * 2e-4 < default < 1.2 * np.sqrt(2) * 2e-4


def test_simulate_contact_delay(tmp_path, capsys):
    common = ["--scenario", "flat", "--duration", "2", "--jitter", "0"]
    run(capsys, "simulate", tmp_path / "now", *common)
    run(capsys, "simulate", tmp_path / "late", *common, "--contact-delay", "0.05")
    now, late = read_log(tmp_path / "now").contacts, read_log(tmp_path / "late").contacts
    assert np.array_equal(now.t, late.t)
    for f in range(now.in_contact.shape[1]):
        for a, b in zip(transitions(now.t, now.in_contact[:, f]), transitions(late.t, late.in_contact[:, f])):
            assert len(a) == len(b) >= 1
            np.testing.assert_allclose(b - a, 0.05, atol=1 / IMU_HZ + 1e-9)


def test_simulate_imu_bias(logs):
    bias, plain = logs["bias"], logs["main"]
    assert bias.metadata.noise["gyro_bias"] == 1e-4 and bias.metadata.noise["accel_bias"] == 1e-3
    assert "gyro_bias" not in plain.metadata.noise and "accel_bias" not in plain.metadata.noise
    assert not (plain.folder / "groundtruth_bias.csv").exists()
    gb = table(bias.folder / "groundtruth_bias.csv")
    assert list(gb) == ["t"] + BIAS_COLUMNS
    assert np.array_equal(gb["t"], bias.imu.t)
    b = np.stack([gb[c] for c in BIAS_COLUMNS], axis=1)
    assert np.all(np.abs(b[0]) > 0)                                   # initial biases drawn (std 0.005, 0.05)
    assert np.all(np.abs(b[0]) < [0.03] * 3 + [0.3] * 3)
    assert np.all(np.ptp(b, axis=0) > 0)                              # and a random walk after


def test_simulate_noise_free(logs, tmp_path, capsys):
    for seed in (1, 2):
        run(capsys, "simulate", tmp_path / f"s{seed}", "--scenario", "flat", "--duration", "1", "--noise-free",
            "--jitter", "0", "--seed", seed)
    # no noise and no jitter: nothing random is left, the seed changes nothing
    for f in STREAM_FILES:
        assert filecmp.cmp(tmp_path / "s1" / f, tmp_path / "s2" / f, shallow=False), f
    log = read_log(tmp_path / "s1")
    assert log.metadata.noise and all(v == 0.0 for v in log.metadata.noise.values())
    assert np.all(log.foot_velocity.v_world == 0.0)                   # a static floor, measured exactly
    assert np.std(logs["main"].foot_velocity.v_world[..., 2]) > 0.01  # noisy by default (0.02 m/s)


def test_simulate_camera_rate_and_foot_velocity(logs, tmp_path, capsys):
    cam = logs["camera"]
    assert cam.foot_velocity is None and not (cam.folder / "foot_velocity.csv").exists()
    assert "foot_velocity" not in cam.metadata.noise                  # the camera replaces it
    assert len(cam.frames.t) == 20 and np.median(np.diff(cam.frames.t)) == pytest.approx(0.1, abs=1e-3)
    import cv2
    w, h = cam.metadata.camera["width"], cam.metadata.camera["height"]
    for f in cam.frames.files[::5]:
        img = cv2.imread(str(cam.folder / f), cv2.IMREAD_UNCHANGED)
        assert img is not None and img.shape[:2] == (h, w)
    _, err = run(capsys, "simulate", tmp_path / "keep", "--duration", "1", "--seed", "3", "--camera",
                 "--camera-rate", "5", "--keep-foot-velocity")
    assert "5 camera frames" in err
    keep = read_log(tmp_path / "keep")
    assert len(keep.frames.t) == 5 and np.median(np.diff(keep.frames.t)) == pytest.approx(0.2, abs=1e-3)
    assert keep.foot_velocity is not None and len(keep.foot_velocity.t) == 30   # its 30 Hz clock
    assert len(list((tmp_path / "keep" / "frames").glob("*.png"))) == 5


def test_simulate_exposure_blurs_the_frames(tmp_path, capsys):
    import cv2
    common = ["--duration", "1", "--seed", "3", "--camera", "--camera-rate", "5"]
    run(capsys, "simulate", tmp_path / "sharp", *common)
    run(capsys, "simulate", tmp_path / "blur", *common, "--exposure", "0.03")
    sharp, blur = read_log(tmp_path / "sharp"), read_log(tmp_path / "blur")
    assert np.array_equal(sharp.frames.t, blur.frames.t)
    assert sharp.metadata.extra["simulation"]["camera"]["exposure_s"] == 0.0
    assert blur.metadata.extra["simulation"]["camera"]["exposure_s"] == 0.03

    def sharpness(log, i):
        img = cv2.imread(str(log.folder / log.frames.files[i]), cv2.IMREAD_GRAYSCALE).astype(float)
        return cv2.Laplacian(img, cv2.CV_64F).var()

    for i in (1, 2, 3):          # the walking robot's camera moves during a 30 ms exposure
        assert sharpness(blur, i) < 0.7 * sharpness(sharp, i)


# --------------------------------------------------------------------------- detect

def test_detect_writes_aruco_csv(logs, capsys):
    cam = logs["camera"]
    _, err = run(capsys, "detect", cam.folder)
    assert f"-> {cam.folder / 'aruco.csv'}" in err
    assert "camera pose in 20 of 20 frames" in err
    found = re.search(r"base pose std ([0-9.]+) deg, ([0-9.]+) cm", err)
    assert 0 < float(found.group(1)) < 0.5 and 0 < float(found.group(2)) < 2.0   # the simulator's 2 grey-level noise
    aruco = read_log(cam.folder).aruco
    assert header(cam.folder / "aruco.csv") == ["t", "id", "u0", "v0", "u1", "v1", "u2", "v2", "u3", "v3"]
    assert set(aruco.ids) <= {int(k) for k in cam.metadata.markers["poses"]}
    assert set(np.unique(aruco.t)) == set(cam.frames.t)           # markers in every frame, at its stamp
    assert len(aruco.t) >= 2 * len(cam.frames.t)
    w, h = cam.metadata.camera["width"], cam.metadata.camera["height"]
    u, v = aruco.corners_px[..., 0], aruco.corners_px[..., 1]
    assert np.all((u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1))
    # every quadrilateral is a marker seen from above: tens of pixels wide, not degenerate
    x, y = u, v
    area = 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1))
    assert np.all(area > 200)
    # the estimators then take the camera's base poses as measurements
    out = logs["root"] / "est_camera.csv"
    _, err = run(capsys, "filter", cam.folder, "-o", out)
    assert "camera base pose measured in 20 of 20 frames" in err
    assert rmse_v_after(out, cam, 1.2) < 0.06


# --------------------------------------------------------------------------- filter

def test_filter_default_estimate_and_tum(logs, filtered):
    log = logs["main"]
    names = header(filtered)
    assert names[:11] == ["t", "px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz"]
    # a bias-free log: the default keeps the bias-free model (bias_choice), so no bias columns
    assert not set(BIAS_COLUMNS) & set(names)
    side = json.loads(filtered.with_suffix(".json").read_text())
    assert any("no bias states: the bias model's innovation log-likelihood" in m for m in side["messages"])
    est = read_estimate_csv(filtered)
    assert np.array_equal(est.t, log.imu.t)
    assert rmse_v_after(filtered, log, 1.5) < 0.06
    tum = np.loadtxt(filtered.with_suffix(".tum"))
    assert tum.shape == (len(est.t), 8)
    np.testing.assert_allclose(tum[:, 0], est.t, atol=1e-9)
    np.testing.assert_allclose(tum[:, 1:4], est.p_world_base, atol=1e-8)
    np.testing.assert_allclose(tum[:, 4:8], est.quat_world_base_wxyz[:, [1, 2, 3, 0]], atol=1e-8)


def test_filter_variants(logs, filtered, capsys):
    log = logs["main"]
    rmse = {"proposed": rmse_v_after(filtered, log, 1.5)}
    for variant in ("position-only", "static-contact"):
        out = logs["root"] / f"est_{variant}.csv"
        _, err = run(capsys, "filter", log.folder, "-o", out, "--variant", variant)
        assert f"filter ({variant}, contacts: support)" in err
        assert len(read_estimate_csv(out).t) == len(log.imu.t)
        rmse[variant] = rmse_v_after(out, log, 1.5)
    # static footholds on a 0.4 m/s belt: the velocity is off by about the belt speed
    assert rmse["proposed"] < 0.06 and rmse["proposed"] < rmse["position-only"] < rmse["static-contact"], rmse
    assert 0.3 < rmse["static-contact"] < 0.5, rmse


def test_filter_contacts_all(logs, capsys):
    log = logs["main"]
    out = logs["root"] / "est_all.csv"
    _, err = run(capsys, "filter", log.folder, "-o", out, "--contacts", "all")
    assert "filter (proposed, contacts: all)" in err
    m = re.search(r"(\d+) touchdowns, (\d+) lift-offs, up to (\d+) contact columns", err)
    assert m, err
    c = log.contacts
    rises = sum(len(transitions(c.t, c.in_contact[:, f])[0]) for f in range(2))
    falls = sum(len(transitions(c.t, c.in_contact[:, f])[1]) for f in range(2))
    assert int(m.group(1)) == int(c.in_contact[0].sum()) + rises     # feet down at the start count
    assert int(m.group(2)) == falls and int(m.group(3)) == 2          # double support: both columns
    assert len(read_estimate_csv(out).t) == len(log.imu.t)
    assert rmse_v_after(out, log, 1.5) < 0.06


def test_filter_debounce_delays_the_support_switch(logs, filtered, capsys):
    out = logs["root"] / "est_debounce.csv"
    run(capsys, "filter", logs["main"].folder, "-o", out, "--debounce", "0.1")
    base, slow = support_switch_times(filtered), support_switch_times(out)   # default --debounce 0.02
    assert len(base) == len(slow) >= 4
    np.testing.assert_allclose(slow - base, 0.08, atol=0.005)


def test_filter_bias_flags(logs, capsys):
    main_log, bias_log, root = logs["main"], logs["bias"], logs["root"]
    run(capsys, "filter", main_log.folder, "-o", root / "b_on.csv", "--bias")       # a bias-free log, --bias
    run(capsys, "filter", bias_log.folder, "-o", root / "b_default.csv", "--bias")  # bias noise in metadata
    run(capsys, "filter", bias_log.folder, "-o", root / "b_off.csv", "--no-bias")
    std_bias = [f"std_{c}" for c in BIAS_COLUMNS]
    for name in ("b_on", "b_default"):
        cols = header(root / f"{name}.csv")
        assert set(BIAS_COLUMNS + std_bias) <= set(cols), name
        est = read_estimate_csv(root / f"{name}.csv")
        assert np.all(est.bias[0] == 0) and np.all(np.isfinite(est.bias))
        assert np.all(np.ptp(est.bias, axis=0) > 0)                 # estimated, not carried
        assert np.all(est.std["bax"] > 0) and est.std["bgx"][-1] < est.std["bgx"][0]
    assert not set(BIAS_COLUMNS + std_bias) & set(header(root / "b_off.csv"))
    run(capsys, "smooth", main_log.folder, "-o", root / "s_off.csv", "--no-bias", "--no-cov")
    run(capsys, "smooth", main_log.folder, "-o", root / "s_on.csv", "--no-cov", "--bias")
    assert not set(BIAS_COLUMNS) & set(header(root / "s_off.csv")) and set(BIAS_COLUMNS) <= set(header(root / "s_on.csv"))
    assert len(read_estimate_csv(root / "b_off.csv").t) == len(bias_log.imu.t)


# --------------------------------------------------------------------------- smooth

def _std_columns(path):
    return [c for c in header(path) if c.startswith("std_")]


def test_smooth_batch(logs, capsys):
    log, root = logs["main"], logs["root"]
    _, err = run(capsys, "smooth", log.folder, "-o", root / "batch.csv")
    est = read_estimate_csv(root / "batch.csv")
    n = int(re.search(r": (\d+) keyframes", err).group(1))
    assert n == len(est.t) and "Levenberg-Marquardt iterations" in err
    # keyframes at 50 Hz (the first kinematics sample one period after the previous: a little less)
    assert 0.9 * 50 * DURATION <= n <= 50 * DURATION + 1
    assert np.median(np.diff(est.t)) == pytest.approx(0.02, rel=0.1)
    stds = _std_columns(root / "batch.csv")
    assert {"std_rx", "std_vx", "std_px", "std_dx"} <= set(stds)
    S = np.stack([est.std[c[4:]] for c in stds], axis=1)
    assert np.all(np.isfinite(S)) and np.all(S > 0)
    # velocity against the ground truth at the keyframes (interpolated): accurate over the whole log
    g = log.groundtruth
    v_true = np.stack([np.interp(est.t, g.t, g.v_world_base[:, k]) for k in range(3)], axis=1)
    assert np.sqrt(np.mean(np.sum((est.v_world_base - v_true) ** 2, axis=1))) < 0.05


def test_smooth_batch_keyframe_rate_no_cov_tum(logs, capsys):
    log, root = logs["main"], logs["root"]
    out = root / "batch20.csv"
    _, err = run(capsys, "smooth", log.folder, "-o", out, "--keyframe-rate", "20", "--no-cov", "--tum")
    est = read_estimate_csv(out)
    assert 0.9 * 20 * DURATION <= len(est.t) <= 20 * DURATION + 1
    assert np.median(np.diff(est.t)) == pytest.approx(0.05, rel=0.1)
    assert _std_columns(out) == [] and est.std is None
    assert "covariances 0.0 s" in err
    tum = np.loadtxt(out.with_suffix(".tum"))
    assert tum.shape == (len(est.t), 8)
    np.testing.assert_allclose(tum[:, 1:4], est.p_world_base, atol=1e-8)
    assert f"TUM -> {out.with_suffix('.tum')}" in err


def test_smooth_fixed_lag_lag_and_cov_every(logs, capsys):
    log, root = logs["main"], logs["root"]
    out = root / "fixed_lag.csv"
    _, err = run(capsys, "smooth", log.folder, "-o", out, "--mode", "fixed-lag", "--lag", "0.5",
                 "--cov-every", "5", "--tum")
    assert "smooth (fixed-lag)" in err and "lag 0.5 s" in err and "iterations per update" in err
    est = read_estimate_csv(out)
    n = len(est.t)
    assert n == int(re.search(r": (\d+) keyframes", err).group(1))
    assert 0.9 * 50 * DURATION <= n <= 50 * DURATION + 1                        # fixed-lag default: 50 Hz keyframes
    assert np.all(np.isfinite(est.std["vx"])) and np.all(est.std["vx"] > 0)
    # a marginal covariance at every 5th keyframe, held between
    changes = np.count_nonzero(np.diff(est.std["vx"]))
    assert (n - 1) // 5 - 1 <= changes <= (n - 1) // 5 + 1, (n, changes)
    assert len(np.loadtxt(out.with_suffix(".tum"))) == n
    # the lagged output: the same keyframes, each as it left the window (smoothed: not the online values)
    lagged = root / "fixed_lag_lagged.csv"
    run(capsys, "smooth", log.folder, "-o", lagged, "--mode", "fixed-lag", "--lag", "0.5", "--estimates", "lagged",
        "--no-cov")
    lag = read_estimate_csv(lagged)
    np.testing.assert_array_equal(lag.t, est.t)
    assert np.abs(lag.v_world_base - est.v_world_base).max() > 1e-6


# --------------------------------------------------------------------------- replay

def _replay(capsys, log, *flags) -> dict:
    out, _ = run(capsys, "replay", log.folder, "--speed", "0", "--json", *flags)
    return json.loads(out)


def _n_measurements(log) -> int:
    return sum(len(s.t) for s in (log.imu, log.joints, log.contacts, log.surface, log.foot_velocity))


def test_replay_filter_json(logs, capsys):
    log = logs["main"]
    rep = _replay(capsys, log, "--deadline", "1000", "--tolerance", "0.005")
    assert rep["estimator"] == "filter" and rep["speed"] == 0 and rep["deadline_s"] == 1000.0
    assert rep["log_s"] == pytest.approx(DURATION, abs=0.01) and rep["late_rejected"] == 0
    streams = rep["streams"]
    assert set(streams) == {"imu", "kinematics", "contacts", "surface", "foot_velocity", "all"}
    assert all(s["misses"] == 0 for s in streams.values())        # nothing takes 1000 s
    per_stream = sum(s["n"] for k, s in streams.items() if k != "all")
    assert per_stream == streams["all"]["n"] and per_stream + rep["warmup_n"] == _n_measurements(log)
    assert 0.9 < rep["warmup_s"] < 1.5                             # the 1 s initialisation window
    a = streams["all"]
    assert 0 < a["mean"] <= a["max"] and 0 < a["p99"] <= a["max"] < 1.0   # (one stall of a shared host: mean > p99)


def test_replay_tiny_deadline_reports_misses(logs, capsys):
    rep = _replay(capsys, logs["bias"], "--deadline", "1e-9")
    assert rep["deadline_s"] == 1e-9
    assert rep["streams"]["all"]["n"] > 0 and rep["streams"]["all"]["misses"] == rep["streams"]["all"]["n"]


def test_replay_fixed_lag_json(logs, capsys):
    log = logs["main"]
    rep = _replay(capsys, log, "--estimator", "fixed-lag", "--deadline", "1000", "--tolerance", "0.005",
                  "--lag", "0.5", "--keyframe-rate", "20")
    assert rep["estimator"] == "fixed-lag" and rep["deadline_s"] == 1000.0
    assert rep["keyframe_period_s"] == pytest.approx(1 / 20)
    k = rep["keyframes"]
    assert 0.9 * 20 * DURATION <= k["n"] <= 20 * DURATION + 1                  # keyframes over the whole log
    assert 0 < k["mean"] <= k["max"]
    assert all(s["misses"] == 0 for s in rep["streams"].values())
    assert sum(s["n"] for n, s in rep["streams"].items() if n != "all") + rep["warmup_n"] == _n_measurements(log)


# --------------------------------------------------------------------------- evaluate

def _evaluate(capsys, log, est, *flags) -> dict:
    out, _ = run(capsys, "evaluate", log.folder, est, "--json", *flags)
    return json.loads(out)


def test_evaluate_settle_and_align(logs, filtered, capsys):
    log = logs["main"]
    early = _evaluate(capsys, log, filtered, "--settle", "0.5", "--align", "0")
    late = _evaluate(capsys, log, filtered, "--settle", "2", "--align", "0")
    aligned = _evaluate(capsys, log, filtered, "--settle", "2", "--align", "1.5")
    assert early["settle_s"] == 0.5 and late["settle_s"] == 2.0
    assert early["rmse_v_m_s"] == pytest.approx(rmse_v_after(filtered, log, 0.5), rel=1e-9)
    assert late["rmse_v_m_s"] == pytest.approx(rmse_v_after(filtered, log, 2.0), rel=1e-9)
    assert late["rmse_v_m_s"] != pytest.approx(early["rmse_v_m_s"], rel=0.05)
    assert early["rmse_v_all_m_s"] == late["rmse_v_all_m_s"] == pytest.approx(rmse_v_after(filtered, log, 0.0))
    # drift: |dp(end) - dp(align)|, dp = p_est - p_true
    e, g = table(filtered), table(log.folder / "groundtruth.csv")
    dp = np.stack([e[c] - g[c] for c in ("px", "py", "pz")], axis=1)
    k = np.searchsorted(e["t"], e["t"][0] + 1.5)
    assert late["final_position_drift_m"] == pytest.approx(np.linalg.norm(dp[-1] - dp[0]), rel=1e-9)
    assert aligned["final_position_drift_m"] == pytest.approx(np.linalg.norm(dp[-1] - dp[k]), rel=1e-9)
    assert aligned["final_position_drift_m"] != pytest.approx(late["final_position_drift_m"], rel=0.05)
    # the vertical part of it, signed (height drift: what false contacts and slips show first)
    assert late["final_height_error_m"] == pytest.approx(dp[-1, 2] - dp[0, 2], rel=1e-9, abs=1e-12)
    assert aligned["final_height_error_m"] == pytest.approx(dp[-1, 2] - dp[k, 2], rel=1e-9, abs=1e-12)
    assert aligned["rmse_v_m_s"] == late["rmse_v_m_s"]               # --align moves the drift only
    assert late["mean_nees_6dof"] is not None and 1 < late["mean_nees_6dof"] < 20   # std columns used
    # the table prints the same figures
    out, _ = run(capsys, "evaluate", log.folder, filtered, "--settle", "2")
    assert "settled after 2 s" in out
    assert re.search(rf"velocity RMSE after settling\s+{late['rmse_v_m_s']:.4f} m/s", out)


# --------------------------------------------------------------------------- study, demo

def test_study_outputs(tmp_path, capsys):
    out_dir = tmp_path / "study"
    out, err = run(capsys, "study", "--trials", 2, "--duration", 3, "--workers", 1, "--settle", 1,
                   "--estimators", "proposed,static-contact", "--out", out_dir)
    for name in ("results.csv", "results.md", "trials.csv", "study.png", "curves.npz", "report.html"):
        assert (out_dir / name).is_file(), name
        assert f"{out_dir / name}" in out
    assert (out_dir / "study.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "2 trials x 2 estimators" in err
    with open(out_dir / "trials.csv") as fh:
        trials = list(csv.DictReader(fh))
    by = {}
    for r in trials:
        by.setdefault(r["estimator"], []).append(int(r["trial"]))
    assert by == {"proposed": [0, 1], "static-contact": [0, 1]}
    v = {e: [float(r["rmse_v_m_s"]) for r in trials if r["estimator"] == e] for e in by}
    assert max(v["proposed"]) < 0.1 < 0.3 < min(v["static-contact"])   # the belt, again
    with open(out_dir / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["estimator"] for r in rows} == {"proposed", "static-contact"}
    mean_v = {r["estimator"]: float(r["mean"]) for r in rows if r["metric"] == "rmse_v_m_s"}
    assert mean_v["proposed"] == pytest.approx(np.mean(v["proposed"]))
    md = (out_dir / "results.md").read_text()
    assert md.startswith("2 trials, rocking-treadmill, 3 s") and "| DRS InEKF, proposed (Gao & Gu) |" in md
    assert "DRS InEKF, proposed (Gao & Gu)" in out and "static-contact" in out


def test_demo_runs_every_estimator(tmp_path, capsys):
    """`demo --duration 6`: every estimator, the table, the figures (the demo's only test)."""
    out_dir = tmp_path / "demo"
    out, err = run(capsys, "demo", "--out", out_dir, "--duration", 6)
    estimators = ["proposed", "position-only", "static-contact", "fixed-lag", "batch-smoother"]
    for e in estimators:
        assert (out_dir / f"est_{e}.csv").is_file(), e
    assert (out_dir / "errors.png").stat().st_size > 20000 and (out_dir / "errors_drs.png").is_file()
    log = read_log(out_dir / "log")
    assert log.imu.t[-1] == pytest.approx(6.0, abs=1 / IMU_HZ)          # --duration reached run_demo
    assert len(read_estimate_csv(out_dir / "est_proposed.csv").t) == len(log.imu.t)
    lines = out.splitlines()
    head = next(line for line in lines if "proposed" in line and "batch-smoother" in line)
    assert head.split()[:5] == estimators
    row = next(line for line in lines if line.startswith("velocity RMSE after 5 s [m/s]"))
    cells = [float(x) for x in row.split("]", 1)[1].split()]
    assert len(cells) == len(head.split())
    assert cells[0] < 0.1 < 0.3 < cells[2]                                # proposed vs static-contact
    yaw = next(line for line in lines if line.startswith("heading RMSE after 5 s [deg]"))
    cells = [float(x) for x in yaw.split("]", 1)[1].split()]
    assert cells[0] < 5.0 < cells[2]
    # GTSAM's peers ran or their failure is printed
    for peer in ("gtsam-legged-iekf", "gtsam-legged-fls"):
        assert peer in head or f"note: {peer}: failed" in out + err
    assert f"figures: {out_dir / 'errors.png'}" in out
    assert f"report: {out_dir / 'report.html'}" in out
    page = (out_dir / "report.html").read_text()
    for e in estimators:                                  # every estimate on the page, with its sidecar
        assert f"<th>est_{e}</th>" in page and (out_dir / f"est_{e}.json").is_file(), e


# --------------------------------------------------------------------------- bad flags

@pytest.mark.parametrize("args, code, flag, why", [
    (["simulate", "{tmp}/x", "--duration", "-1"], 2, "--duration", "must be positive, got -1"),
    (["simulate", "{tmp}/x", "--jitter", "-0.1"], 2, "--jitter", "must be >= 0"),
    (["simulate", "{tmp}/x", "--scenario", "moon"], 2, "--scenario", "invalid choice: 'moon'"),
    (["simulate", "{tmp}/x", "--scenario", "ship", "--belt-speed", "0.5"], 1, "--belt-speed",
     "scenario 'ship' has no belt"),
    (["simulate", "{tmp}/x", "--keep-foot-velocity"], 1, "--keep-foot-velocity", "only with --camera"),
    (["filter", "{tmp}", "-o", "{tmp}/e.csv", "--variant", "fancy"], 2, "--variant", "invalid choice: 'fancy'"),
    (["filter", "{tmp}", "-o", "{tmp}/e.csv", "--bias", "--no-bias"], 2, "--no-bias", "not allowed with"),
    (["filter", "{tmp}"], 2, "--output", "required"),
    (["smooth", "{tmp}", "-o", "{tmp}/e.csv", "--mode", "online"], 2, "--mode", "invalid choice: 'online'"),
    (["smooth", "{tmp}", "-o", "{tmp}/e.csv", "--cov-every", "0"], 2, "--cov-every", "must be positive"),
    (["replay", "{tmp}", "--speed", "-2"], 2, "--speed", "must be >= 0"),
    (["replay", "{tmp}", "--estimator", "ukf"], 2, "--estimator", "invalid choice: 'ukf'"),
    (["study", "--trials", "0"], 2, "--trials", "must be positive"),
    (["study", "--trials", "1", "--duration", "1", "--settle", "5", "--workers", "1", "--estimators",
      "proposed", "--out", "{tmp}/s"], 1, "--settle", "longer than the estimate"),
    (["demo", "--duration", "4"], 2, "--duration", "longer than the table's 5 s settling time, got 4"),
    (["demo", "--duration", "six"], 2, "--duration", "not a number: 'six'"),
    ([], 2, "command", "required"),
], ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_bad_flags_exit_nonzero_with_one_line(args, code, flag, why, tmp_path, capsys):
    got, err = run_fail(capsys, *[a.format(tmp=tmp_path) for a in args])
    assert got == code
    # one error line naming the flag, last (a command failing at run time may have printed progress before)
    lines = err.splitlines()
    errors = [line for line in lines if ": error: " in line]
    assert len(errors) == 1 and lines[-1] == errors[0] and errors[0].startswith("drs-smoother"), err
    assert flag in errors[0] and why in errors[0], err
    if code == 2:
        assert len(lines) == 1, err                                   # argparse: nothing else at all
    assert not (tmp_path / "x").exists() and not (tmp_path / "s").exists()    # nothing half-written


@pytest.mark.parametrize("flag", ["--duration", "--jitter"])
def test_non_numeric_value_message(flag, tmp_path, capsys):
    code, err = run_fail(capsys, "simulate", tmp_path / "x", flag, "abc")
    assert code == 2 and flag in err
    assert "not a number: 'abc'" in err and "parse" not in err and "_nonnegative" not in err, err


def _log_without_contact(tmp_path, capsys) -> None:
    """A 3 s log at tmp_path/log with every contact flag 0."""
    run(capsys, "simulate", tmp_path / "log", "--duration", "3")
    c = tmp_path / "log" / "contacts.csv"
    rows = c.read_text().splitlines()
    c.write_text("\n".join([rows[0]] + [r.split(",")[0] + ",0" * (len(rows[0].split(",")) - 1) for r in rows[1:]])
                 + "\n")


def test_smooth_a_log_without_any_contact_is_one_line(tmp_path, capsys):
    """Every contact flag 0: the batch graph has nothing that anchors the position (GTSAM's
    'indeterminate linear system' traceback before)."""
    _log_without_contact(tmp_path, capsys)
    code, err = run_fail(capsys, "smooth", tmp_path / "log", "-o", tmp_path / "est.csv")
    assert code != 0 and "no foot is in contact" in err and "Traceback" not in err
    assert [line for line in err.splitlines() if "error" in line] == [err.strip().splitlines()[-1]]
    assert not (tmp_path / "est.csv").exists()


def test_filter_on_a_log_without_any_contact_says_so(tmp_path, capsys):
    _log_without_contact(tmp_path, capsys)
    for mode in ([], ["--mode", "fixed-lag"]):
        cmd = ["filter"] if not mode else ["smooth", *mode]
        _, err = run(capsys, *cmd, tmp_path / "log", "-o", tmp_path / "est.csv")
        assert "no leg-kinematics update at all" in err, cmd


def test_noise_overrides_the_metadata_for_one_run(logs, filtered, tmp_path, capsys):
    """--noise KEY=VALUE,... on filter (and smooth, replay): the run uses it, the sidecar records it,
    and a bad entry is one line naming the flag."""
    import json
    out = tmp_path / "noisy.csv"
    run(capsys, "filter", logs["main"].folder, "-o", out, "--noise", "gyro=0.05,accel=0.4")
    a, b = np.loadtxt(filtered, delimiter=",", skiprows=1), np.loadtxt(out, delimiter=",", skiprows=1)
    assert a.shape == b.shape and np.abs(a[:, 1:4] - b[:, 1:4]).max() > 1e-4
    assert json.loads(out.with_suffix(".json").read_text())["options"]["noise"] == "gyro=0.05,accel=0.4"
    for bad, message in (("gyro=fast", "'gyro=fast' is not key=number"), ("wind=1", "unknown noise key 'wind'"),
                         ("gyro=1_0", "'gyro=1_0' is not key=number"), ("gyro=-1", "'gyro' must be a non-negative")):
        line = fail_line(capsys, "filter", logs["main"].folder, "-o", tmp_path / "x.csv", "--noise", bad)
        assert "--noise" in line and message in line


def test_init_from_another_logs_estimate_is_said(logs, filtered, tmp_path, capsys):
    """--init estimate:EST.csv of another log (its sidecar says which) ran silently from that log's state."""
    out = tmp_path / "other.csv"
    main(["filter", str(logs["bias"].folder), "-o", str(out), "--init", f"estimate:{filtered}"])
    err = capsys.readouterr().err
    assert f"warning: --init estimate:{filtered}: it was made from {logs['main'].folder.resolve()} (filter)" in err, err
    _, err = run(capsys, "filter", logs["main"].folder, "-o", tmp_path / "same.csv", "--init", f"estimate:{filtered}")
    assert "it was made from" not in err


def test_init_from_the_groundtruth_an_estimate_or_a_given_heading(logs, filtered, tmp_path, capsys):
    """--init groundtruth starts converged; estimate:EST.csv takes that estimate's first row; yaw=DEG
    sets the heading; a malformed SPEC is one line."""
    log = logs["main"]
    rows = {}
    for name, spec in (("gt", "groundtruth"), ("est", f"estimate:{filtered}"), ("yaw", "yaw=30,x=1,y=2")):
        out = tmp_path / f"{name}.csv"
        run(capsys, "filter", log.folder, "-o", out, "--init", spec)
        rows[name] = np.loadtxt(out, delimiter=",", skiprows=1)
    gt = log.groundtruth
    np.testing.assert_allclose(rows["gt"][0, 1:4], gt.p_world_base[0], atol=1e-3)
    first = np.loadtxt(filtered, delimiter=",", skiprows=1)[0]
    np.testing.assert_allclose(rows["est"][0, 1:4], first[1:4], atol=1e-3)
    np.testing.assert_allclose(rows["yaw"][0, 1:3], [1.0, 2.0], atol=1e-3)
    assert abs(rmse_v_after(tmp_path / "gt.csv", log, 0.0)) < 0.06          # no transient at all
    # @T: the run starts at T from the truth there (every stream from T; the contacts, the surface and
    # v~d from their last sample before it)
    later = tmp_path / "later.csv"
    run(capsys, "filter", log.folder, "-o", later, "--init", "groundtruth@1.5")
    rows_later = np.loadtxt(later, delimiter=",", skiprows=1)
    assert abs(rows_later[0, 0] - 1.5) < 0.003
    i = np.searchsorted(gt.t, rows_later[0, 0])
    np.testing.assert_allclose(rows_later[0, 1:4], gt.p_world_base[i], atol=2e-3)
    # a smoother's estimate (its first row at the first kinematics sample, after the first IMU sample) seeds
    # the start too; one that starts over 0.05 s after the log does not
    smoothed = tmp_path / "smoothed.csv"
    run(capsys, "smooth", log.folder, "-o", smoothed, "--no-cov")
    first_s = np.loadtxt(smoothed, delimiter=",", skiprows=1)[0]
    assert first_s[0] > log.imu.t[0]
    run(capsys, "filter", log.folder, "-o", tmp_path / "from-smoothed.csv", "--init", f"estimate:{smoothed}")
    np.testing.assert_allclose(np.loadtxt(tmp_path / "from-smoothed.csv", delimiter=",", skiprows=1)[0, 1:4],
                               first_s[1:4], atol=1e-3)
    lines = filtered.read_text().splitlines()
    late = tmp_path / "late.csv"
    late.write_text("\n".join([lines[0]] + [r for r in lines[1:] if float(r.split(",")[0]) > 0.2]) + "\n")
    assert "no sample within 0.05 s of the log's first IMU sample" in fail_line(
        capsys, "filter", log.folder, "-o", tmp_path / "x.csv", "--init", f"estimate:{late}")
    for bad, message in (("yaw=north", "'yaw=north' is not key=number"), ("pitch=3", "expected yaw=DEG"),
                         ("estimate:/nonexistent.csv", "estimate file not found"),
                         ("groundtruth@1e9", "outside imu.csv's span"), ("groundtruth@soon", "after '@'")):
        assert message in fail_line(capsys, "filter", log.folder, "-o", tmp_path / "x.csv", "--init", bad)


class _Said(Exception):
    """Raised by the test's say_if_compiling: the command asked before its work."""


@pytest.mark.parametrize("command", [["replay", "--speed", "0"], ["tune"]])
def test_replay_and_tune_say_when_the_core_compiles_before_their_work(logs, monkeypatch, command):
    """Like filter and smooth, they say (and build: compile_plan) a fresh install's compile before streaming or
    tuning (a compile in the stream would be timed as its latency)."""
    import drs_smoother.pipeline as pipeline

    def said(build=True):
        raise _Said
    monkeypatch.setattr(pipeline, "say_if_compiling", said)
    with pytest.raises(_Said):
        main([command[0], str(logs["bias"].folder), *command[1:]])
