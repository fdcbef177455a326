"""Resource use of this process and its workers, for the reports (no heavy imports: ``raybundle ba`` loads it)."""

from __future__ import annotations

import sys

__all__ = ["peak_rss_mb"]


def peak_rss_mb() -> dict[str, float | None]:
    """Peak resident memory so far, in MiB: ``process`` (this process) and ``workers`` (the largest of its finished
    child processes, the feature and matching workers). None where the platform has no ``resource`` module."""
    try:
        import resource
    except ImportError:  # Windows
        return {"process": None, "workers": None}
    # ru_maxrss is in KiB on Linux and in bytes on macOS.
    unit = 1.0 / 1024 if sys.platform != "darwin" else 1.0 / 2**20
    return {
        "process": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * unit, 1),
        "workers": round(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * unit, 1),
    }
