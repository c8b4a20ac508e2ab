"""Running the command line inside a test: its exit status and stderr, never a traceback."""
from __future__ import annotations

from drs_smoother.cli import main


def run_fail(capsys, *args) -> tuple[int, str]:
    """The exit code of main(args) (returned, or raised by argparse) and its stderr, which must hold
    no traceback."""
    capsys.readouterr()
    try:
        code = main([str(a) for a in args])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def fail_line(capsys, *args) -> str:
    """main(args) must fail; the last line it printed on stderr."""
    code, err = run_fail(capsys, *args)
    assert code != 0
    return err.strip().splitlines()[-1]
