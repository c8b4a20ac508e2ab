"""drs-smoother: thin subcommands that parse, call the library and print (the README's command table).

One module per command (cmd_NAME), the parser (parser.py), the flags they share (args.py) and the
flags of `filter`, `smooth`, `replay` and `tune` as the library's settings (estimation.py: the
pipeline itself is drs_smoother.pipeline); `main` maps the
package's errors to one line and an exit status."""
from __future__ import annotations

import os
import signal
import sys
import threading

from ..errors import DrsError, SettingError
from ..messages import clear
from .parser import build_parser


FLAG_OF = {                     # errors.SettingError's settings -> the flags that set them
    "FilterConfig.contacts": "--contacts", "FilterConfig.variant": "--variant", "variant": "--variant",
    "SimConfig.duration_s": "--duration", "SimConfig.scenario": "--scenario", "SimConfig.belt_speed_m_s": "--belt-speed",
    "SimConfig.slips": "--slip", "SimConfig.false_contacts": "--false-contacts",
    "StudyConfig.estimators": "--estimators", "StudyConfig.trials": "--trials", "StudyConfig.peer_trials": "--peer-trials", "replay.estimator": "--estimator",
    "replay.speed": "--speed", "smooth_fixed_lag.estimates": "--estimates", "settle_s": "--settle", "align": "--align",
    "init": "--init", "noise": "--noise", "scheduler": "--scheduler", "output": "-o", "tum": "--tum",
    "rerun": "--rerun", "smoother": "--mode", "covariances": "--no-cov", "SmootherConfig.flat_feet": "--flat-feet", "FilterConfig.flat_feet": "--flat-feet",
    "FilterConfig.contact_gate_reanchor": "--contact-gate-reanchor", "FilterConfig.touchdown_speed_m_s": "--touchdown-speed",
    "FilterConfig.contact_probability": "--contact-probability",
    # settings of the contact probability the command line leaves at their defaults (the log gives the thresholds)
    "FilterConfig.contact_prior": "--contact-probability", "FilterConfig.contact_force_on_n": "--contact-probability",
}


class Terminated(BaseException):
    """SIGTERM, raised where the command is, so that what it was writing is removed as after Ctrl-C."""


def _terminate(signum, frame):
    raise Terminated


_interrupted = False


def _interrupt(signum, frame):
    """Ctrl-C: KeyboardInterrupt, as Python's own handler, remembered: a C extension that is loading (gtsam)
    turns it into an ImportError ('initialization failed'), which is then an interrupt too."""
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


# a first run (numba's cache without the core) of `filter` or `smooth` on a log of at most this many IMU rows
# interprets the core (about 10 s at 500 Hz: some 5 ms per IMU row with both bias models, against 1.5-2 minutes
# of compiling) while warmup.py compiles it in the background
INTERPRET_MAX_IMU_ROWS = 5000


def _interpret_first_run(argv: list[str]) -> None:
    """The core interpreted for this process when it is not compiled yet and the log is short (above);
    DRS_SMOOTHER_INTERPRET=never keeps the compile in the foreground. Decided from argv before the parser is
    built (building it imports the compiled modules): the log is the first argument naming a folder with an
    imu.csv."""
    if not argv or argv[0] not in ("filter", "smooth") or os.environ.get("DRS_SMOOTHER_INTERPRET") == "never":
        return
    imu = next((os.path.join(a, "imu.csv") for a in argv[1:] if os.path.isfile(os.path.join(a, "imu.csv"))), None)
    if imu is None:
        return                  # the command says what is wrong with the log
    rows = 0
    try:
        with open(imu, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):      # counted until the log is long
                rows += chunk.count(b"\n")
                if rows > INTERPRET_MAX_IMU_ROWS:
                    return
    except OSError:
        return
    from .. import numba_cache
    if not numba_cache.core_is_cached() and numba_cache.interpret_uncompiled():
        from .. import warmup
        warmup.start()


def main(argv: list[str] | None = None, first_run: bool = False) -> int:
    """The command line (argv: sys.argv[1:] when None). first_run: the console script's process, which may
    interpret the core on a fresh install (_interpret_first_run); never for a call inside a program."""
    global _interrupted
    _interrupted = False
    if first_run:
        _interpret_first_run(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    clear()
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if in_main else None
    previous_int = signal.signal(signal.SIGINT, _interrupt) if in_main else None
    try:
        code = args.func(args)
        sys.stdout.flush()          # a reader gone away (`| head`) is found here, not at exit
        return code
    except DrsError as exc:
        text = exc.named(FLAG_OF.get(exc.setting, exc.setting)) if isinstance(exc, SettingError) else str(exc)
        print(f"drs-smoother {args.command}: error: {text}", file=sys.stderr)
        return 1
    except BrokenPipeError:     # the reader of stdout went away (`| head`): nothing to say to it
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())   # (Python's own flush at exit too)
        return 1
    except OSError as exc:      # a full disk, a folder without write permission: that file is left as it was
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"drs-smoother {args.command}: error: {where}{exc.strerror or exc} (that file left as it was)",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("drs-smoother: interrupted", file=sys.stderr)
        return 130
    except ImportError:
        if not _interrupted:
            raise
        print("drs-smoother: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("drs-smoother: terminated", file=sys.stderr)
        return 143
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, previous)
            signal.signal(signal.SIGINT, previous_int)
