"""A small text progress bar on standard error, for per-image work (no dependency beyond the standard library).

On a terminal it redraws one line (``label [#####     ] 12/40  3.1 s``); otherwise (a log file, a CI job) it
prints a line at every further 10 % so that logs stay short.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress"]

_WIDTH = 30


class Progress:
    """A progress bar for ``total`` steps: call it as ``progress(done, total=None)`` (the signature the stage
    functions call), or ``progress.advance(n)``; use it as a context manager to end the line.

    label: the text before the bar. enabled: False prints nothing. stream: default ``sys.stderr``.
    """

    def __init__(self, total: int, label: str = "", enabled: bool = True, stream: TextIO | None = None) -> None:
        if int(total) < 0:
            raise ValueError(f"total must be >= 0, got {total}")
        self.total = int(total)
        self.label = label
        self.enabled = bool(enabled)
        self.stream = sys.stderr if stream is None else stream
        self.done = 0
        self._start = time.perf_counter()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_decile = -1
        self._closed = False

    def __call__(self, done: int, total: int | None = None) -> None:
        if total is not None:
            self.total = int(total)
        self.done = int(done)
        self._draw()

    def advance(self, n: int = 1) -> None:
        self(self.done + n)

    def close(self) -> None:
        """End the bar's line (terminal) or print the final count when it was not printed yet (log)."""
        if self._closed:
            return
        self._closed = True
        if not self.enabled:
            return
        if self._tty:
            self.stream.write("\n")
        elif self._last_decile < 10:
            self.stream.write(self._line() + "\n")
        self.stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _line(self) -> str:
        frac = self.done / self.total if self.total else 1.0
        filled = round(_WIDTH * min(frac, 1.0))
        head = f"{self.label} " if self.label else ""
        return (f"{head}[{'#' * filled}{' ' * (_WIDTH - filled)}] {self.done}/{self.total}"
                f"  {time.perf_counter() - self._start:.1f} s")

    def _draw(self) -> None:
        if not self.enabled or self._closed:
            return
        if self._tty:
            self.stream.write("\r" + self._line())
            self.stream.flush()
            return
        decile = int(10 * self.done / self.total) if self.total else 10
        if decile > self._last_decile:
            self._last_decile = decile
            self.stream.write(self._line() + "\n")
            self.stream.flush()
