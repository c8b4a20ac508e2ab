"""simulate(): a kinematically exact walking log on a moving rigid surface.

Truth is analytic at every stream's own time stamps: surface pose and twist
(sim/surface.py), base motion relative to the surface (sim/gait.py), their
composition in world (sim/motion.py). The IMU reads the body angular rate
R_wb^T w_wb and the specific force R_wb^T (a_wb - g) from the analytic
derivatives; joint angles come from inverse kinematics on the URDF, so
forward kinematics reproduces the sole poses; sensors add noise
(sim/sensors.py).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import DrsError, SettingError
from ..lie import rotation_to_quat_wxyz, so3_exp
from ..streams import ContactStream, FootImuSpec, FootImuStream, FootVelocityStream, FramesStream, GroundTruth, GroundTruthFeet, ImuStream, JointStream, Metadata, RobotSpec, SurfaceStream, WalkingLog
from ..tables import write_table
from ..robot import RobotModel
from .gait import FEET, Gait
from .motion import MotionState, compose, point_velocity
from .camera import CameraConfig, CameraFrames, MarkerRenderer, camera_poses_in_surface, marker_layout
from .sensors import FootImuConfig, SensorConfig, bias_random_walk, sample_times, white
from .false_contacts import FalseContactConfig
from .slips import SlipConfig
from .surface import Surface, make_surface

DATA_DIR = Path(__file__).resolve().parents[2] / "data"
DEFAULT_URDF = DATA_DIR / "digit_like.urdf"
DEFAULT_FEET = {"left": "left_sole", "right": "right_sole"}


@dataclass(frozen=True)
class SimConfig:
    """Everything that defines a simulated log (with its random seed, it is reproducible)."""

    scenario: str = "rocking-treadmill"
    duration_s: float = 30.0
    seed: int = 0
    belt_speed_m_s: float | None = None     # treadmill only; None = the scenario's default
    gait: Gait = field(default_factory=Gait)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    urdf: Path = DEFAULT_URDF
    imu_frame: str = "imu"
    feet: dict = field(default_factory=lambda: dict(DEFAULT_FEET))
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    camera: CameraConfig | None = None      # render the head camera's marker frames
    foot_imu: FootImuConfig | None = None   # write foot_imu.csv (an IMU on each foot)
    foot_velocity_csv: bool = True          # write the measured v~d (False: the camera replaces it)
    heading_deg: float = 0.0                # the surface (and the walk on it) turned about the world's vertical
    slips: SlipConfig | None = None         # stance feet sliding on the surface (slips.py), flags up throughout
    false_contacts: FalseContactConfig | None = None   # flags raised in swing, dropped in stance (false_contacts.py)
    # the IMU mounted rotated and offset from the URDF's imu_frame: (roll, pitch, yaw deg, x, y, z m) of a new frame
    # fixed to it (written into a copy of the URDF, named in metadata.json); None: the IMU is imu_frame itself
    imu_mount: tuple[float, float, float, float, float, float] | None = None


@dataclass
class Truth:
    """Analytic truth at given times: surface and base motion in world, soles in surface coordinates."""

    surface: MotionState
    base: MotionState
    soles_surface: np.ndarray   # (N, 2, 3)
    in_contact: np.ndarray      # (N, 2)


def evaluate_truth(surface: Surface, gait: Gait, t: np.ndarray, slips: list | None = None) -> Truth:
    """Surface and base (IMU) motion in world and sole positions at times t (displaced by slips, slips.py)."""
    s = surface.motion.state(t)
    base = compose(s, gait.base_motion(surface.belt_velocity_surface).state(t))
    soles = gait.sole_positions(t, surface.belt_velocity_surface)
    if slips:
        from .slips import slip_offsets
        soles = soles + slip_offsets(slips, gait, t)
    return Truth(s, base, soles, gait.in_contact(t))


def world_soles(truth: Truth) -> np.ndarray:
    """(N, 2, 3) world sole positions."""
    return truth.surface.p[:, None, :] + np.einsum("nij,nfj->nfi", truth.surface.R, truth.soles_surface)


def contact_point_velocity(surface: Surface, truth: Truth) -> np.ndarray:
    """(N, 2, 3) world velocity of the surface material point under each sole (projected onto z_s = 0)."""
    r = truth.soles_surface.copy()
    r[..., 2] = 0.0
    u = np.broadcast_to(surface.belt_velocity_surface, r.shape[:1] + (3,))
    return np.stack([point_velocity(truth.surface, r[:, f], u) for f in range(r.shape[1])], axis=1)


def _initial_guess(robot: RobotModel) -> np.ndarray:
    """Knees bent forward, by joint name where the names say so (zeros otherwise)."""
    q = np.zeros(robot.nq)
    for i, n in enumerate(robot.joint_names):
        if "knee" in n:
            q[i] = 0.8
        elif "hip_pitch" in n or "ankle_pitch" in n:
            q[i] = -0.4
    return q


def solve_joint_angles(robot: RobotModel, truth: Truth, progress: Callable[[float], None] | None = None) -> np.ndarray:
    """(N, nq) joint angles putting the soles at their true IMU-frame poses (IK warm-started along time)."""
    R_wb, p_wb = truth.base.R, truth.base.p
    p_soles = world_soles(truth)
    R_bw = np.swapaxes(R_wb, -1, -2)
    p_imu_sole = np.einsum("nij,nfj->nfi", R_bw, p_soles - p_wb[:, None, :])
    R_imu_sole = R_bw @ truth.surface.R   # soles parallel to the surface
    Q = np.empty((len(p_wb), robot.nq))
    q_prev2 = q_prev = _initial_guess(robot)
    step = max(1, len(Q) // 50)
    for n in range(len(Q)):
        guess = 2 * q_prev - q_prev2 if n >= 2 else q_prev
        Q[n] = robot.inverse_kinematics(p_imu_sole[n], np.stack([R_imu_sole[n]] * 2), guess)
        q_prev2, q_prev = q_prev, Q[n]
        if progress and n % step == 0:
            progress(n / len(Q))
    return Q


def scenario_surface(config: SimConfig) -> Surface:
    """The scenario's surface, turned by config.heading_deg about the world's vertical."""
    surface = make_surface(config.scenario, config.belt_speed_m_s)
    if config.heading_deg:
        surface = replace(surface, motion=replace(surface.motion, heading_rad=float(np.radians(config.heading_deg))))
    return surface


def simulate(config: SimConfig, progress: Callable[[str, float], None] | None = None) -> tuple[WalkingLog, dict]:
    """Simulate a walking log; returns the log and extra truth tables (biases) for writing beside it."""
    if config.duration_s <= 0:
        raise SettingError("SimConfig.duration_s", f"must be positive, got {config.duration_s}")
    rng = np.random.default_rng(config.seed)
    surface = scenario_surface(config)
    gait = config.gait
    sc = config.sensors
    robot = RobotModel(config.urdf, config.imu_frame, config.feet)
    g = np.asarray(config.gravity, dtype=float)
    T = config.duration_s
    o_imu, o_joint, o_contact, o_fv, o_surf = sc.offsets_s
    slips = []
    if config.slips is not None:
        if config.foot_imu is not None:
            raise SettingError("SimConfig.slips", "not with foot IMUs (their motion does not slide yet)")
        from .slips import draw_slips
        slips = draw_slips(config.slips, gait, T, np.random.default_rng([config.seed, 7]))

    # IMU: analytic body rate and specific force (of the mounted frame), plus noise and bias.
    t_imu = sample_times(T, sc.imu_hz, o_imu, 0.0, rng)
    tr = evaluate_truth(surface, gait, t_imu)
    imu_motion = mounted(tr.base, config.imu_mount)
    R_bw = np.swapaxes(imu_motion.R, -1, -2)
    gyro_true = np.einsum("nij,nj->ni", R_bw, imu_motion.w)
    accel_true = np.einsum("nij,nj->ni", R_bw, imu_motion.a - g)
    bg = bias_random_walk(rng, t_imu, sc.gyro_bias, sc.initial_gyro_bias)
    ba = bias_random_walk(rng, t_imu, sc.accel_bias, sc.initial_accel_bias)
    imu = ImuStream(t_imu, gyro_true + bg + white(rng, (len(t_imu), 3), sc.gyro * np.sqrt(sc.imu_hz)),
                    accel_true + ba + white(rng, (len(t_imu), 3), sc.accel * np.sqrt(sc.imu_hz)))

    # Joints by inverse kinematics at the encoder clock.
    t_joint = sample_times(T, sc.joints_hz, o_joint, sc.jitter_s, rng)
    tr_j = evaluate_truth(surface, gait, t_joint, slips)
    Q = solve_joint_angles(robot, tr_j, (lambda f: progress("inverse kinematics", f)) if progress else None)
    joints = JointStream(t_joint, tuple(robot.joint_names), Q + white(rng, Q.shape, sc.encoder))

    # Contact flags, optionally detected late.
    t_contact = sample_times(T, sc.contacts_hz, o_contact, sc.jitter_s, rng)
    flags = gait.in_contact(np.maximum(t_contact - sc.contact_delay_s, 0.0))
    false_events = None
    if config.false_contacts is not None:
        from .false_contacts import apply_false_contacts, draw_false_contacts
        false_events = draw_false_contacts(config.false_contacts, gait, T, np.random.default_rng([config.seed, 11]))
        flags = apply_false_contacts(false_events, t_contact, flags)
    contacts = ContactStream(t_contact, flags)

    # Surface pose and twist from its motion-monitoring system.
    t_surf = sample_times(T, sc.surface_hz, o_surf, sc.jitter_s, rng)
    ss = surface.motion.state(t_surf)
    R_noisy = so3_exp(white(rng, (len(t_surf), 3), sc.surface_orientation)) @ ss.R
    surf = SurfaceStream(t_surf, ss.p, rotation_to_quat_wxyz(R_noisy), ss.v, ss.w)

    # Contact-point velocity (the filter's v~d) at the camera clock.
    t_fv = sample_times(T, sc.foot_velocity_hz, o_fv, sc.jitter_s, rng)
    v_fv = contact_point_velocity(surface, evaluate_truth(surface, gait, t_fv, slips))
    foot_velocity = FootVelocityStream(t_fv, v_fv + white(rng, v_fv.shape, sc.foot_velocity))

    # Ground truth (motion capture) at its own clock.
    t_gt = t_imu if sc.groundtruth_hz == sc.imu_hz else sample_times(T, sc.groundtruth_hz, 0.0, 0.0, rng)
    tr_gt = evaluate_truth(surface, gait, t_gt, slips) if slips or t_gt is not t_imu else tr
    gt_imu = mounted(tr_gt.base, config.imu_mount)
    gt = GroundTruth(t_gt, gt_imu.p, rotation_to_quat_wxyz(gt_imu.R), gt_imu.v)
    gt_feet = GroundTruthFeet(t_gt, world_soles(tr_gt))

    foot_imu, foot_imu_spec = None, None
    if config.foot_imu is not None:
        fi = config.foot_imu
        t_fi = sample_times(T, fi.rate_hz, fi.offset_s, 0.0, rng)
        frames_fi = dict(fi.frames)
        gyro_f, accel_f = foot_imu_readings(surface, gait, robot, config.feet, frames_fi, t_fi, g)
        foot_imu = FootImuStream(t_fi, gyro_f + white(rng, gyro_f.shape, fi.gyro * np.sqrt(fi.rate_hz)),
                                 accel_f + white(rng, accel_f.shape, fi.accel * np.sqrt(fi.rate_hz)))
        foot_imu_spec = FootImuSpec(frames_fi, fi.gyro, fi.accel)

    frames, camera_meta, marker_meta = None, None, None
    extra = {}
    if config.camera is not None:
        frames = _camera_frames(config, surface, robot, rng)
        camera_meta, marker_meta = frames.camera_meta, frames.marker_meta
        extra["frames"] = frames
    noise = sc.noise_metadata()
    if not config.foot_velocity_csv:
        foot_velocity = None
        noise.pop("foot_velocity")

    urdf, imu_frame = Path(config.urdf).resolve(), config.imu_frame
    if config.imu_mount is not None:
        urdf, imu_frame = mounted_urdf(urdf, config.imu_frame, config.imu_mount)
    meta = Metadata(
        foot_names=FEET,
        robot=RobotSpec(urdf, imu_frame, dict(config.feet), foot_imu_spec),
        gravity=g, noise=noise, camera=camera_meta, markers=marker_meta,
        extra={"belt_velocity_surface": surface.belt_velocity_surface.tolist(),
               "simulation": {"scenario": config.scenario, "duration_s": T, "seed": config.seed,
                              "heading_deg": config.heading_deg, "imu_mount": config.imu_mount,
                              "belt_velocity_surface": surface.belt_velocity_surface.tolist(),
                              "gait": asdict(gait), "sensors": asdict(sc),
                              "camera": None if config.camera is None else asdict(config.camera),
                              "foot_imu": None if config.foot_imu is None else asdict(config.foot_imu),
                              "slips": None if config.slips is None else asdict(config.slips),
                              "false_contacts": None if config.false_contacts is None else
                              asdict(config.false_contacts)}})
    log = WalkingLog(metadata=meta, imu=imu, contacts=contacts, surface=surf, joints=joints,
                     foot_velocity=foot_velocity, foot_imu=foot_imu, groundtruth=gt, groundtruth_feet=gt_feet,
                     frames=None if frames is None else FramesStream(frames.t, frames.files))
    if sc.gyro_bias > 0 or sc.accel_bias > 0 or sc.initial_gyro_bias > 0 or sc.initial_accel_bias > 0:
        extra["groundtruth_bias.csv"] = (["bgx", "bgy", "bgz", "bax", "bay", "baz"], t_imu, np.hstack([bg, ba]))
    if slips:
        from .slips import slips_table
        extra["groundtruth_slips.csv"] = slips_table(slips)
    if false_events is not None:
        extra["groundtruth_false_contacts.csv"] = (["t_end", "foot", "raised"], false_events[:, 0], false_events[:, 1:])
    log._robot = robot if config.imu_mount is None else RobotModel(urdf, imu_frame, config.feet)
    return log, extra


MOUNTED_IMU_FRAME = "imu_mounted"


def mounted(base: MotionState, mount) -> MotionState:
    """The motion of a frame fixed to `base` at mount (roll, pitch, yaw deg, x, y, z m; None: base itself)."""
    if mount is None:
        return base
    n = len(base.p)
    zero = np.zeros((n, 3))
    R_m = rpy_matrix(np.radians(mount[:3]))
    fixed = MotionState(np.broadcast_to(R_m, (n, 3, 3)).copy(), np.broadcast_to(np.asarray(mount[3:], float), (n, 3)).copy(),
                        zero, zero, zero, zero)
    return compose(base, fixed)


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF's rpy: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    return so3_exp(np.array([0.0, 0.0, y])) @ so3_exp(np.array([0.0, p, 0.0])) @ so3_exp(np.array([r, 0.0, 0.0]))


def mounted_urdf(urdf: Path, imu_frame: str, mount) -> tuple[Path, str]:
    """A copy of the URDF with a frame MOUNTED_IMU_FRAME fixed to imu_frame at mount (in a cache folder of the
    system's temporary directory, named by its content), and that frame's name."""
    import hashlib
    import tempfile
    text = urdf.read_text()
    rpy = " ".join(f"{math.radians(a):.12g}" for a in mount[:3])
    xyz = " ".join(f"{float(x):.12g}" for x in mount[3:])
    joint = (f'  <joint name="{MOUNTED_IMU_FRAME}_joint" type="fixed"><parent link="{imu_frame}"/>'
             f'<child link="{MOUNTED_IMU_FRAME}"/><origin xyz="{xyz}" rpy="{rpy}"/></joint>\n'
             f'  <link name="{MOUNTED_IMU_FRAME}"/>\n')
    if "</robot>" not in text:
        raise DrsError(f"{urdf}: no </robot> tag to add the mounted IMU frame before")
    out_text = text.replace("</robot>", joint + "</robot>", 1)
    folder = Path(tempfile.gettempdir()) / "drs_smoother_urdf" / hashlib.sha256(out_text.encode()).hexdigest()[:16]
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / f"{urdf.stem}_imu_mounted.urdf"
    if not out.is_file():                 # written whole (another process may read it at once)
        import os
        part = out.with_suffix(f".{os.getpid()}.part")
        part.write_text(out_text)
        os.replace(part, out)
    return out, MOUNTED_IMU_FRAME


def foot_imu_motion(surface: Surface, gait: Gait, robot: RobotModel, feet: dict, imu_frames: dict,
                    t: np.ndarray) -> list[MotionState]:
    """World motion of each foot's IMU frame (FEET order): the sole's motion on the surface (parallel to
    it) composed onto the surface's, then the IMU's fixed mount on the foot's link from the URDF."""
    s = surface.motion.state(t)
    p, v, a = gait.sole_motion(t, surface.belt_velocity_surface)
    n = len(t)
    eye, zero = np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), np.zeros((n, 3))
    out = []
    for f, foot in enumerate(FEET):
        mounts = []
        for q in (np.zeros(robot.nq), np.full(robot.nq, 0.3)):
            R_is, p_is = robot.frame_pose_in_imu(feet[foot], q)
            R_ii, p_ii = robot.frame_pose_in_imu(imu_frames[foot], q)
            mounts.append((R_is.T @ R_ii, R_is.T @ (p_ii - p_is)))
        (R_m, p_m), (R_m2, p_m2) = mounts
        if not (np.allclose(R_m, R_m2, atol=1e-9) and np.allclose(p_m, p_m2, atol=1e-9)):
            raise DrsError(f"foot IMU frame '{imu_frames[foot]}' does not move with the sole '{feet[foot]}' "
                           "(it must be fixed to the foot's link)")
        sole = MotionState(eye, p[:, f], zero, v[:, f], zero, a[:, f])
        mount = MotionState(np.broadcast_to(R_m, (n, 3, 3)).copy(), np.broadcast_to(p_m, (n, 3)).copy(),
                            zero, zero, zero, zero)
        out.append(compose(compose(s, sole), mount))
    return out


def foot_imu_readings(surface: Surface, gait: Gait, robot: RobotModel, feet: dict, imu_frames: dict,
                      t: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(gyro, specific force), each (N, F, 3), of each foot IMU in its own frame (noise-free)."""
    gyro, accel = [], []
    for m in foot_imu_motion(surface, gait, robot, feet, imu_frames, t):
        R_t = np.swapaxes(m.R, -1, -2)
        gyro.append(np.einsum("nij,nj->ni", R_t, m.w))
        accel.append(np.einsum("nij,nj->ni", R_t, m.a - g))
    return np.stack(gyro, axis=1), np.stack(accel, axis=1)


def _camera_frames(config: SimConfig, surface: Surface, robot: RobotModel, rng) -> CameraFrames:
    """The camera clock, the marker layout ahead of the robot and the lazy frame renderer."""
    cam = config.camera
    T = config.duration_s
    t_cam = sample_times(T, cam.rate_hz, cam.offset_s, config.sensors.jitter_s, rng)
    tr = evaluate_truth(surface, config.gait, np.linspace(0.0, T, max(2, int(T * 10))))
    base_x = np.einsum("nji,nj->ni", tr.surface.R, tr.base.p - tr.surface.p)[:, 0]
    markers = marker_layout(cam, base_x)
    model = cam.camera_model()
    R_bc, p_bc = robot.frame_pose_in_imu(cam.frame, np.zeros(robot.nq))

    def pose_at(times):
        tr_t = evaluate_truth(surface, config.gait, times)
        return camera_poses_in_surface(tr_t.base.R, tr_t.base.p, tr_t.surface.R, tr_t.surface.p, R_bc, p_bc)

    frames = CameraFrames(MarkerRenderer(model, markers, cam), t_cam, pose_at, config.seed)
    frames.camera_meta, frames.marker_meta = model.to_metadata(), markers.to_metadata()
    return frames


def write_simulation(log: WalkingLog, extra: dict, folder: str | Path,
                     progress: Callable[[str, float], None] | None = None) -> Path:
    """Write a simulated log, its extra truth tables and its rendered camera frames (PNG)."""
    import cv2

    from ..logs import write_log
    folder = Path(write_log(log, folder))
    for name, item in extra.items():
        if name == "frames":
            (folder / "frames").mkdir(exist_ok=True)
            step = max(1, len(item) // 40)
            for i, file in enumerate(item.files):
                if not cv2.imwrite(str(folder / file), item[i]):
                    raise DrsError(f"{folder / file}: could not write the frame")
                if progress and i % step == 0:
                    progress("rendering frames", i / len(item))
        else:
            header, t, data = item
            write_table(folder / name, header, t, data)
    return folder
