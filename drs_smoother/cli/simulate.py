"""`drs-smoother simulate`."""
from __future__ import annotations

from dataclasses import replace

from ..errors import DrsError
from .args import imu_mount


def _sim_config(args):
    from ..sim import SimConfig
    from ..sim.sensors import SensorConfig
    sens = SensorConfig(imu_hz=args.imu_rate, joints_hz=args.imu_rate, contacts_hz=args.imu_rate,
                        jitter_s=args.jitter, contact_delay_s=args.contact_delay)
    if args.imu_bias:
        sens = replace(sens, gyro_bias=1e-4, accel_bias=1e-3, initial_gyro_bias=0.005, initial_accel_bias=0.05)
    if args.noise_free:
        sens = replace(sens, gyro=0.0, accel=0.0, encoder=0.0, foot_velocity=0.0, surface_orientation=0.0,
                       gyro_bias=0.0, accel_bias=0.0, initial_gyro_bias=0.0, initial_accel_bias=0.0)
    return SimConfig(scenario=args.scenario, duration_s=args.duration, seed=args.seed,
                     belt_speed_m_s=args.belt_speed, sensors=sens, heading_deg=args.heading,
                     imu_mount=imu_mount(args.imu_mount))


def _cm_range(text: str) -> tuple[float, float]:
    """--slip-distance MIN,MAX (cm) -> (min, max) in m."""
    try:
        lo, hi = (float(x) for x in text.split(","))
        if not (0 < lo <= hi < 1e3):
            raise ValueError
    except ValueError:
        raise DrsError(f"--slip-distance: expected MIN,MAX in cm with 0 < MIN <= MAX, got '{text}'") from None
    return lo / 100.0, hi / 100.0


def cmd_simulate(args) -> int:
    from ..logs import read_log
    from ..progress import Progress
    from ..sim import simulate, write_simulation
    from ..logs import prepare_log_folder
    progress = Progress("simulate")
    config = _sim_config(args)
    prepare_log_folder(args.out, args.force)
    if args.camera:
        from ..sim.camera import CameraConfig
        config = replace(config, camera=CameraConfig(rate_hz=args.camera_rate, exposure_s=args.exposure,
                                                     pixel_noise=args.pixel_noise),
                         foot_velocity_csv=args.keep_foot_velocity)
    elif args.keep_foot_velocity:
        raise DrsError("--keep-foot-velocity: only with --camera")
    if args.foot_imu:
        from ..sim.sensors import FootImuConfig
        config = replace(config, foot_imu=FootImuConfig(rate_hz=args.foot_imu_rate))
    if args.false_contacts:
        from ..sim import FalseContactConfig
        config = replace(config, false_contacts=FalseContactConfig(args.false_contacts))
    if args.slip:
        from ..sim import SlipConfig
        config = replace(config, slips=SlipConfig(args.slip, _cm_range(args.slip_distance), args.slip_duration))
    log, extra = simulate(config, progress=progress)
    out = write_simulation(log, extra, args.out, progress=progress)
    read_log(out)  # the written log must read back
    cam = f", {len(log.frames.t)} camera frames (run `drs-smoother detect {out}` next)" if args.camera else ""
    progress.done(f": {args.scenario}, {args.duration:g} s, seed {args.seed}{cam} -> {out}")
    return 0
