"""The notes and warnings a command prints on stderr, kept in order for the estimate's sidecar
(and so for `report`): what a run said about its data is part of its result."""
from __future__ import annotations

import sys

_said: list[str] = []


def note(text: str) -> None:
    """'note: TEXT' on stderr: something the run did that the user should know (a default, a fault handled)."""
    _say("note", text)


def warning(text: str) -> None:
    """'warning: TEXT' on stderr: the figures may mean less than they seem to."""
    _say("warning", text)


def said() -> list[str]:
    """Every line said since the last clear(), oldest first."""
    return list(_said)


def clear() -> None:
    _said.clear()


def _say(kind: str, text: str) -> None:
    line = f"{kind}: {text}"
    print(line, file=sys.stderr)
    _said.append(line)
