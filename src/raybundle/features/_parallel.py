"""The process pools of the feature stages: "spawn" start method, one thread per worker."""

from __future__ import annotations

import multiprocessing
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


def init_worker() -> None:
    """One thread per worker process (a pool's or a Dask worker's): the pool already keeps the cores busy."""
    cv2.setNumThreads(1)
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:
        pass
