"""Peak resident memory of a stretch of work (a pipeline stage), for the reports.

On Linux the kernel keeps the process's high-water mark (``VmHWM`` in /proc/self/status) and lets a process reset
it (writing "5" to /proc/self/clear_refs, Linux ≥ 4.0), so each stage gets its own peak. Elsewhere, or where the
reset is refused, the peak is ``ru_maxrss``, the high-water mark since the process started (an upper bound). Worker
processes are measured apart: ``ru_maxrss`` of the children that have ended (the largest one).
"""

from __future__ import annotations

import contextlib
import resource
import sys
from collections.abc import Iterator

__all__ = ["StagePeak", "children_peak_rss_mb", "stage_peak"]

_STATUS = "/proc/self/status"
_CLEAR_REFS = "/proc/self/clear_refs"


def _hwm_kb() -> int | None:
    try:
        with open(_STATUS, encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def _reset_hwm() -> bool:
    try:
        with open(_CLEAR_REFS, "w", encoding="ascii") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _maxrss_mb(who: int) -> float:
    # ru_maxrss is in KiB on Linux, bytes on macOS.
    value = resource.getrusage(who).ru_maxrss
    return value / (1024.0 * 1024.0) if sys.platform == "darwin" else value / 1024.0


class StagePeak:
    """The peak of one stage: ``mb`` (MiB) once the block has ended; ``exact`` False when it is the process's
    high-water mark since start instead (no reset available)."""

    def __init__(self) -> None:
        self.mb: float = float("nan")
        self.exact = False


@contextlib.contextmanager
def stage_peak() -> Iterator[StagePeak]:
    """``with stage_peak() as peak:`` measures the resident-memory peak of the block into ``peak.mb``."""
    peak = StagePeak()
    peak.exact = _reset_hwm()
    try:
        yield peak
    finally:
        hwm = _hwm_kb() if peak.exact else None
        peak.mb = hwm / 1024.0 if hwm is not None else _maxrss_mb(resource.RUSAGE_SELF)
        peak.exact = hwm is not None


def children_peak_rss_mb() -> float:
    """The largest peak resident memory of the child processes that have ended (MiB; 0 when none)."""
    return _maxrss_mb(resource.RUSAGE_CHILDREN)
