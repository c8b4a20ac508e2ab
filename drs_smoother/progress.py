"""Progress on stderr: one rewritten line on a terminal, a few plain lines otherwise."""
from __future__ import annotations

import sys
import time


class Progress:
    """Call with (stage, fraction in [0, 1]); `done()` closes the line. Stages longer than 30 s
    also show the time left (and, off a terminal, a line every 10 %)."""

    def __init__(self, label: str, stream=None):
        self.label = label
        self.stream = stream or sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()
        self.t0 = time.perf_counter()
        self._last = (None, -1)
        self._stage_t0 = self.t0

    def __call__(self, stage: str, fraction: float) -> None:
        pct = int(100 * fraction)
        if stage != self._last[0]:
            self._stage_t0 = time.perf_counter()
        elapsed = time.perf_counter() - self._stage_t0
        eta = f", about {elapsed * (1 - fraction) / fraction:.0f} s left" if 0.02 <= fraction < 1 and elapsed > 30 else ""
        if self.tty:
            self.stream.write(f"\r{self.label}: {stage} {pct:3d}%{eta}    ")
        elif stage != self._last[0] or pct // 25 > self._last[1] // 25 or (eta and pct // 10 > self._last[1] // 10):
            self.stream.write(f"{self.label}: {stage} {pct}%{eta}\n")
        self._last = (stage, pct)
        self.stream.flush()

    def done(self, message: str = "") -> None:
        dt = time.perf_counter() - self.t0
        self.stream.write(("\r" if self.tty else "") + f"{self.label}: done in {dt:.1f} s{message}\n")
        self.stream.flush()
