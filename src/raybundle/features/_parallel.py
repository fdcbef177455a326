"""The process pools of the feature stages: "spawn" start method, one thread per worker, and a ceiling on each
worker's memory."""

from __future__ import annotations

import logging
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

import cv2
import numpy as np


def check_num_workers(num_workers, name: str = "num_workers") -> int:
    """num_workers as an int; ValueError (naming it ``name``) unless it is an integer >= 1."""
    if not (isinstance(num_workers, int | np.integer) and not isinstance(num_workers, bool) and num_workers >= 1):
        raise ValueError(f"{name} must be an integer >= 1, got {num_workers!r}")
    return int(num_workers)


def process_pool(num_workers: int) -> ProcessPoolExecutor:
    """A pool of ``num_workers`` processes. "spawn", because OpenCV's and OpenBLAS's thread pools do not survive a
    fork of a process that has used them; callers must import this module under ``if __name__ == "__main__"``."""
    return ProcessPoolExecutor(max_workers=num_workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=init_worker)


log = logging.getLogger(__name__)

# Each worker process may allocate this much (RLIMIT_DATA: heap and private mappings), so that one image the pixel
# limit lets through, or two workers at once, cannot take the machine's memory: an allocation above it fails in
# that worker (MemoryError, or OpenCV's "Insufficient memory"), and that image is skipped by name. SIFT on a
# 3200-pixel image (the default max_image_size, upsampled for the first octave) peaks near 2 GB.
# RAYBUNDLE_WORKER_MEMORY_MB overrides it; 0 removes it.
DEFAULT_WORKER_MEMORY_MB = 4096


def worker_memory_mb() -> int | None:
    """The memory ceiling of a worker process in MB: ``RAYBUNDLE_WORKER_MEMORY_MB`` or 4096; None for none."""
    text = os.environ.get("RAYBUNDLE_WORKER_MEMORY_MB", "")
    try:
        mb = int(float(text)) if text.strip() else DEFAULT_WORKER_MEMORY_MB
    except ValueError:
        log.warning("RAYBUNDLE_WORKER_MEMORY_MB=%r is not a number; using %d MB", text, DEFAULT_WORKER_MEMORY_MB)
        mb = DEFAULT_WORKER_MEMORY_MB
    return mb if mb > 0 else None


def cap_memory(mb: int | None) -> None:
    """Limit this process's data segment (RLIMIT_DATA) to ``mb`` MB, within the hard limit; None leaves it."""
    try:
        import resource
    except ImportError:  # not on Windows
        return
    if mb is None:
        return
    hard = resource.getrlimit(resource.RLIMIT_DATA)[1]
    limit = mb << 20
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_DATA, (limit, hard))


def init_worker() -> None:
    """One thread per worker process (a pool's or a Dask worker's): the pool already keeps the cores busy; and
    the worker's memory ceiling (``worker_memory_mb``)."""
    cap_memory(worker_memory_mb())
    cv2.setNumThreads(1)
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:
        pass
