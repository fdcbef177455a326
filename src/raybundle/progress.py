"""Progress bars for per-image and per-pair work, drawn by tqdm.

The stages report progress through a plain callable, ``progress(done, total)``, so that they depend on no
progress library; ``Progress`` adapts that call to a tqdm bar. On a terminal tqdm redraws one line; when the stream
is not a terminal (a log file, a CI job) the bar is redrawn only when the count has moved by a tenth of the total,
so that logs stay short.
"""

from __future__ import annotations

import sys
from typing import TextIO

from tqdm import tqdm

__all__ = ["Progress"]


class Progress:
    """A progress bar for ``total`` steps: call it as ``progress(done, total=None)`` (the signature the stage
    functions call), or ``progress.advance(n)``; use it as a context manager to end the line.

    label: the text before the bar. enabled: False prints nothing. stream: default ``sys.stderr``.
    """

    def __init__(self, total: int, label: str = "", enabled: bool = True, stream: TextIO | None = None) -> None:
        if int(total) < 0:
            raise ValueError(f"total must be >= 0, got {total}")
        stream = sys.stderr if stream is None else stream
        tty = bool(getattr(stream, "isatty", lambda: False)())
        total = int(total)
        # Off a terminal, tqdm's time-based refresh would redraw at every update; miniters at a tenth of the total
        # (and no time limit) redraws about ten times instead.
        self._bar = tqdm(total=total, desc=label or None, file=stream, disable=not enabled, leave=True,
                         dynamic_ncols=tty, ascii=not tty, mininterval=0.1 if tty else 0.0,
                         miniters=None if tty else max(1, total // 10), smoothing=0.3)
        self._closed = False

    @property
    def total(self) -> int:
        return int(self._bar.total or 0)

    @property
    def done(self) -> int:
        return int(self._bar.n)

    def __call__(self, done: int, total: int | None = None) -> None:
        if self._closed:
            return
        if total is not None and int(total) != self._bar.total:
            self._bar.total = int(total)
        self._bar.update(int(done) - self._bar.n)

    def advance(self, n: int = 1) -> None:
        self(self.done + n)

    def close(self) -> None:
        """End the bar's line, printing the final count."""
        if not self._closed:
            self._closed = True
            self._bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
