"""drs-smoother: thin subcommands that parse, call the library and print (../shared/design/cli.md)."""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from .errors import DrsError


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the flag and the problem), exit code 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive(kind):
    def parse(text):
        v = kind(text)
        if v <= 0:
            raise argparse.ArgumentTypeError(f"must be positive, got {text}")
        return v
    return parse


def _nonnegative(text):
    v = float(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return v


def _sim_config(args):
    from .sim import SimConfig
    from .sim.sensors import SensorConfig
    sens = SensorConfig(imu_hz=args.imu_rate, joints_hz=args.imu_rate, contacts_hz=args.imu_rate,
                        jitter_s=args.jitter, contact_delay_s=args.contact_delay)
    if args.imu_bias:
        sens = replace(sens, gyro_bias=1e-4, accel_bias=1e-3, initial_gyro_bias=0.005, initial_accel_bias=0.05)
    if args.noise_free:
        sens = replace(sens, gyro=0.0, accel=0.0, encoder=0.0, foot_velocity=0.0, surface_orientation=0.0,
                       gyro_bias=0.0, accel_bias=0.0, initial_gyro_bias=0.0, initial_accel_bias=0.0)
    return SimConfig(scenario=args.scenario, duration_s=args.duration, seed=args.seed,
                     belt_speed_m_s=args.belt_speed, sensors=sens)


def _add_sim_flags(p):
    from .sim.surface import SCENARIOS
    p.add_argument("--scenario", default="rocking-treadmill", choices=list(SCENARIOS),
                   help="surface motion (default: rocking-treadmill, pitch 3 deg sin(1.5 pi t))")
    p.add_argument("--duration", type=_positive(float), default=30.0, help="log length in s (default 30)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--belt-speed", type=float, default=None, help="treadmill belt speed in m/s (default 0.4)")
    p.add_argument("--imu-rate", type=_positive(float), default=500.0, help="IMU, encoder and contact rate in Hz (default 500)")
    p.add_argument("--jitter", type=_nonnegative, default=2e-4, help="time-stamp jitter std in s of non-IMU streams (default 2e-4)")
    p.add_argument("--contact-delay", type=_nonnegative, default=0.0, help="contact detection delay in s (default 0)")
    p.add_argument("--imu-bias", action="store_true", help="add IMU biases with a random walk")
    p.add_argument("--noise-free", action="store_true", help="no sensor noise at all (for checks)")


def cmd_simulate(args) -> int:
    from .logs import read_log
    from .progress import Progress
    from .sim import simulate, write_simulation
    progress = Progress("simulate")
    log, extra = simulate(_sim_config(args), progress=progress)
    out = write_simulation(log, extra, args.out)
    read_log(out)  # the written log must read back
    progress.done(f": {args.scenario}, {args.duration:g} s, seed {args.seed} -> {out}")
    return 0


def cmd_demo(args) -> int:
    from .demo import run_demo
    run_demo(Path(args.out))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="drs-smoother", description="State estimation for bipedal walking on dynamic rigid surfaces.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("simulate", help="write a simulated walking log with ground truth",
                       description="Simulate a biped walking on a moving rigid surface and write a walking log "
                                   "(log-format.md) with ground truth.")
    p.add_argument("out", metavar="OUT", help="output log folder")
    _add_sim_flags(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("demo", help="the main job: simulate the seed's rocking treadmill and evaluate",
                       description="Simulate the seed's rocking-treadmill walk, run the estimators, print the "
                                   "comparison and write the results.")
    p.add_argument("--out", default="demo_out", help="output folder (default: demo_out)")
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except DrsError as exc:
        print(f"drs-smoother {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("drs-smoother: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
