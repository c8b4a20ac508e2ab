"""The `drs-smoother` console script: the command line imported inside a handler of Ctrl-C, so that an
interrupt while its modules load is one line and exit status 130, as it is once a command runs
(cli.main). This module imports nothing of the package at load time."""
import sys


def main() -> int:
    try:
        from .cli import main as run
    except KeyboardInterrupt:
        print("drs-smoother: interrupted", file=sys.stderr)
        return 130
    return run(first_run=True)
