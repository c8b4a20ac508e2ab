"""The package's one exception type: a user-facing, one-line message."""


class DrsError(Exception):
    """Bad input or an impossible request; the CLI prints it as one line and exits 1."""


class LogFormatError(DrsError):
    """A walking log that breaks its format (docs/formats.md); the message names file, row and column."""
