"""Resource use of this process and its workers, for the reports (no heavy imports: ``raybundle ba`` loads it).

``peak_rss_mb`` is the high-water mark since the process started. ``stage_peak`` measures one stretch of work (a
pipeline stage): on Linux the kernel keeps the process's high-water mark (``VmHWM`` in /proc/self/status) and lets
a process reset it (writing "5" to /proc/self/clear_refs, Linux ≥ 4.0), so each stage gets its own peak; elsewhere,
or where the reset is refused, it falls back to the mark since start (an upper bound). Worker processes are
measured apart: ``ru_maxrss`` of the children that have ended (the largest one).
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

try:
    import resource
except ImportError:  # Windows
    resource = None

__all__ = ["StagePeak", "available_memory_mb", "children_peak_rss_mb", "peak_rss_mb", "stage_peak"]

_STATUS = "/proc/self/status"
_CLEAR_REFS = "/proc/self/clear_refs"


def _maxrss_mb(who: int) -> float | None:
    if resource is None:
        return None
    # ru_maxrss is in KiB on Linux and in bytes on macOS.
    value = resource.getrusage(who).ru_maxrss
    return round(value / (1024.0 * 1024.0) if sys.platform == "darwin" else value / 1024.0, 1)


def peak_rss_mb() -> dict[str, float | None]:
    """Peak resident memory so far, in MiB: ``process`` (this process) and ``workers`` (the largest of its finished
    child processes, the feature and matching workers). None where the platform has no ``resource`` module."""
    if resource is None:
        return {"process": None, "workers": None}
    return {"process": _maxrss_mb(resource.RUSAGE_SELF), "workers": _maxrss_mb(resource.RUSAGE_CHILDREN)}


def available_memory_mb() -> float | None:
    """Memory this process may still take, in MiB: ``RAYBUNDLE_MEMORY_MB`` when set, else the kernel's estimate
    of what can be allocated without swapping (``MemAvailable`` in /proc/meminfo); None where neither is known."""
    import os

    text = os.environ.get("RAYBUNDLE_MEMORY_MB", "").strip()
    if text:
        try:
            return float(text)
        except ValueError:
            pass
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        return None
    return None


def children_peak_rss_mb() -> float | None:
    """The largest peak resident memory of the child processes that have ended (MiB; 0 when none)."""
    return _maxrss_mb(resource.RUSAGE_CHILDREN) if resource is not None else None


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


class StagePeak:
    """The peak of one stage: ``mb`` (MiB) once the block has ended; ``exact`` False when it is the process's
    high-water mark since start instead (no reset available)."""

    def __init__(self) -> None:
        self.mb: float | None = None
        self.exact = False

    def as_dict(self) -> dict[str, float | bool | None]:
        """What the reports write for a stage: this process's peak during it (``process``, MiB), the largest
        finished worker's (``workers``), and whether ``process`` is the stage's own peak (``stage_only``)."""
        return {"process": self.mb, "workers": children_peak_rss_mb(), "stage_only": self.exact}


@contextlib.contextmanager
def stage_peak() -> Iterator[StagePeak]:
    """``with stage_peak() as peak:`` measures the resident-memory peak of the block into ``peak.mb``."""
    peak = StagePeak()
    peak.exact = _reset_hwm()
    try:
        yield peak
    finally:
        hwm = _hwm_kb() if peak.exact else None
        if hwm is not None:
            peak.mb = round(hwm / 1024.0, 1)
        else:
            peak.mb = _maxrss_mb(resource.RUSAGE_SELF) if resource is not None else None
        peak.exact = hwm is not None
