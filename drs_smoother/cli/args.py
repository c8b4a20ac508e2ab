"""Flag types (one-line errors) and the flags several commands share."""
from __future__ import annotations

import argparse
import math

from ..errors import DrsError


def _number(kind, text):
    """A finite number of the given kind, written plainly (no '1_000': Python's int and float accept it)."""
    from ..tables import plain_number_text
    try:
        if not plain_number_text(text):
            raise ValueError
        v = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return v


def _finite(text):
    return _number(float, text)


def natural(text):
    v = _number(int, text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return v


def positive(kind):
    def parse(text):
        v = _number(kind, text)
        if v <= 0:
            raise argparse.ArgumentTypeError(f"must be positive, got {text}")
        return v
    return parse


def nonnegative(text):
    v = _number(float, text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return v


def imu_mount(text: str | None):
    """--imu-mount R,P,Y[,X,Y,Z] (deg, m) -> a 6-tuple, or None."""
    if text is None:
        return None
    parts = text.split(",")
    try:
        if len(parts) not in (3, 6):
            raise ValueError
        values = [_finite(x) for x in parts]
    except (ValueError, argparse.ArgumentTypeError):
        raise DrsError(f"--imu-mount: expected ROLL,PITCH,YAW[,X,Y,Z] (deg, m), got '{text}'") from None
    return tuple(values + [0.0] * (6 - len(values)))


def align_value(text: str):
    """evaluate --align: auto, an alignment.KINDS name, or (the earlier form) a time in s."""
    from ..alignment import KINDS
    if text in KINDS + ("auto",):
        return text
    try:
        return nonnegative(text)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"one of auto, {', '.join(KINDS)}, or a time in s ({exc})") from None


def demo_duration(text):
    """The demo's table gives RMSE after 5 s: a log must be longer than that."""
    v = _number(float, text)
    if v <= 5.0:
        raise argparse.ArgumentTypeError(f"must be longer than the table's 5 s settling time, got {text}")
    return v


def add_sim_flags(p):
    from ..sim.surface import SCENARIOS
    p.add_argument("--scenario", default="rocking-treadmill", choices=list(SCENARIOS),
                   help="surface motion (default: rocking-treadmill, pitch 3 deg sin(1.5 pi t))")
    p.add_argument("--duration", type=positive(float), default=30.0, help="log length in s (default 30)")
    p.add_argument("--seed", type=natural, default=0, help="random seed (default 0)")
    p.add_argument("--belt-speed", type=_finite, default=None, help="treadmill belt speed in m/s (default 0.4)")
    p.add_argument("--imu-rate", type=positive(float), default=500.0, help="IMU, encoder and contact rate in Hz (default 500)")
    p.add_argument("--jitter", type=nonnegative, default=2e-4, help="time-stamp jitter std in s of non-IMU streams (default 2e-4)")
    p.add_argument("--contact-delay", type=nonnegative, default=0.0, help="contact detection delay in s (default 0)")
    p.add_argument("--imu-bias", action="store_true", help="add IMU biases with a random walk")
    p.add_argument("--imu-mount", default=None, metavar="R,P,Y[,X,Y,Z]",
                   help="mount the IMU rotated (roll, pitch, yaw in deg, the URDF's rpy) and offset (m) from the "
                        "URDF's imu frame: a frame imu_mounted added to a copy of the URDF, the log's imu_frame")
    p.add_argument("--heading", type=_finite, default=0.0,
                   help="turn the surface and the walk about the world's vertical by this many degrees (default 0: "
                        "the estimators' start, yaw 0, is then near the truth's)")
    p.add_argument("--noise-free", action="store_true", help="no sensor noise at all (for checks)")


def add_rerun_flag(p) -> None:
    p.add_argument("--rerun", default=None, metavar="OUT.rrd",
                   help="also write a Rerun recording: base, feet, surface, estimated and true trajectories over "
                        "time (needs rerun-sdk: pip install 'drs-smoother[rerun]')")


def _init_spec(text: str) -> str:
    """--init's SPEC: not empty (an empty one was ignored: the run started where it would without it)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("empty (give groundtruth, estimate:EST.csv or yaw=DEG[,x=M,y=M,z=M])")
    return text


def add_init_flag(p) -> None:
    p.add_argument("--init", default=None, metavar="SPEC", type=_init_spec,
                   help="where to start instead of roll/pitch from the accelerometer, yaw 0, v = 0, p = 0: "
                        "groundtruth (groundtruth.csv at the first IMU sample), estimate:EST.csv (that "
                        "estimate's row there, its std columns as the prior), either with @T to start the run "
                        "at T s, or yaw=DEG[,x=M,y=M,z=M]")


def add_contact_flags(p) -> None:
    """--contacts and --debounce: the contact policy of the filter (and of a smoother's graph); --noise;
    --bias / --no-bias."""
    from ..inekf.config import POLICIES
    bias = p.add_mutually_exclusive_group()
    bias.add_argument("--bias", action="store_true",
                      help="estimate the IMU's gyro and accelerometer biases, random walks from metadata.json's "
                           "gyro_bias/accel_bias or 1e-4 rad/s/sqrt(Hz) and 1e-3 m/s^2/sqrt(Hz) (default without "
                           "--bias/--no-bias: the bias-free and the bias filter both run, a still start's biases "
                           "read off, and the model the log's innovation likelihood favours is kept, said in a note; "
                           "with --variant relative: none without --bias)")
    bias.add_argument("--no-bias", action="store_true", help="do not estimate IMU biases (the state of Gao & Gu's DRS filter)")
    p.add_argument("--debounce", type=nonnegative, default=0.02, help="contact debounce time in s (default 0.02)")
    p.add_argument("--noise", default=None, metavar="KEY=VALUE,...",
                   help="override metadata.json's noise entries for this run (keys as there: gyro, accel, "
                        "gyro_bias, accel_bias, encoder, foot_velocity, surface_orientation, ...; densities per "
                        "sqrt(Hz), stds per sample)")
    p.add_argument("--contacts", default=None, choices=POLICIES,
                   help="contact columns: support (Gao & Gu's single-support-foot model: one support foot, a jump "
                        "at a switch; the default with one or two feet) or all (one column per foot on the ground, added at touchdown, "
                        "removed at lift-off; the default with more than two feet)")


def peer_trials(text: str) -> int | None:
    """--peer-trials: a positive count, or 'all' (None)."""
    if text == "all":
        return None
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"a positive number of trials or 'all' expected, got '{text}'")
    return n


def add_robust_contact_flags(p, smoother: bool) -> None:
    """--contact-gate (the filter's, and a smoother's front end's) and, for a smoother, --robust-contacts."""
    p.add_argument("--contact-gate", type=positive(float), default=None, metavar="NIS",
                   help="reject a leg-kinematics position update whose NIS exceeds NIS (a slip or a false contact: "
                        "not applied, counted in the notes; default: off)")
    p.add_argument("--contact-gate-reanchor", type=positive(int), default=1, metavar="N",
                   help="with --contact-gate: after N rejections of a foot in a row (or one with NIS over 40) its "
                        "contact point is re-anchored from the kinematics (default: 1)")
    p.add_argument("--touchdown-speed", type=positive(float), default=None, metavar="M_S",
                   help="a foot whose flag rises while the support foot is down takes support only once its sole "
                        "moves slower than M_S relative to the support sole (e.g. 0.25; default: at once)")
    p.add_argument("--contact-probability", action="store_true",
                   help="the support contact's probability at each kinematics sample, from its sole's speed relative "
                        "to the surface and the foot's force (foot_force.csv), a doubted contact's point given a "
                        "slip's process noise (default: off; docs/model.md)")
    if smoother:
        p.add_argument("--robust-contacts", type=positive(float), default=None, metavar="K",
                       help="the leg-kinematics and foot-motion factors under GTSAM's Huber loss with threshold K "
                            "(whitened standard deviations, e.g. 1.345; default: Gaussian)")
    p.add_argument("--flat-feet", action="store_true",
                   help="the support sole's full orientation held on the surface through each support phase (the "
                        "heading too, which the normal alignment leaves out): " +
                        ("a factor per keyframe in the smoother" if smoother else "the sole's rotation in the "
                         "filter's state, measured by the kinematics") + " (off: it loses on the real iCub walk, "
                        "docs/model.md)")


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the flag and the problem), exit code 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")
