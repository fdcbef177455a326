"""Thread limits for a block of code: numba's thread count and the BLAS thread pools, put back on exit.

Library code that wants fewer (or more) threads for some work uses ``thread_limits`` instead of setting them
outright, so that the caller's settings survive the call. numba's count is per calling thread
(``numba.set_num_threads``), the BLAS limit is process-wide (threadpoolctl).

A block that lowers numba's count for its small kernels may still hold a large piece of work that wants the
caller's threads back (the mappers' global adjustments): ``caller_numba_threads`` gives the count that was in force
when the outermost ``thread_limits`` began.
"""

from __future__ import annotations

import contextlib
import contextvars
import sys
from collections.abc import Iterator

import numba
from numba.np.ufunc import parallel as _numba_parallel
from threadpoolctl import ThreadpoolController

__all__ = ["caller_numba_threads", "current_numba_threads", "thread_limits"]

# numba's thread count when the outermost thread_limits block began; None outside any block.
_CALLER_THREADS: contextvars.ContextVar[int | None] = contextvars.ContextVar("caller_numba_threads", default=None)


# numba's own reader of the calling thread's count, once its threading layer is up. numba.get_num_threads() takes
# a process-wide lock on every call (~30 µs), which a mapper's thousands of small kernel calls pay for nothing;
# None where a numba release moved it, and current_numba_threads() then falls back on the public call.
_COUNT_OF_THREAD = getattr(_numba_parallel, "_get_num_threads", None)


def current_numba_threads() -> int:
    """numba's thread count for the calling thread, as ``numba.get_num_threads()`` gives it, without its lock once
    the threading layer has started."""
    if _COUNT_OF_THREAD is not None and getattr(_numba_parallel, "_is_initialized", False):
        count = _COUNT_OF_THREAD()
        if count > 0:
            return count
    return numba.get_num_threads()


# threadpoolctl finds the BLAS libraries by walking every loaded shared object (~1.5 ms), once per
# threadpool_limits call: a mapper adjusts hundreds of times. The controller is kept and made again only when
# modules were imported since (a new BLAS comes with an extension module: numpy, scipy, torch).
_CONTROLLER: list = [None, -1]


def _blas_controller() -> ThreadpoolController:
    if _CONTROLLER[0] is None or _CONTROLLER[1] != len(sys.modules):
        _CONTROLLER[:] = [ThreadpoolController(), len(sys.modules)]
    return _CONTROLLER[0]


def caller_numba_threads() -> int:
    """numba's thread count before the outermost ``thread_limits`` block that is running (the current count when
    none is)."""
    outer = _CALLER_THREADS.get()
    return current_numba_threads() if outer is None else outer


@contextlib.contextmanager
def thread_limits(numba_threads: int | None = None, blas_threads: int | None = None) -> Iterator[None]:
    """Run the block with numba's thread count set to ``numba_threads`` (capped at ``NUMBA_NUM_THREADS``) and the
    BLAS pools limited to ``blas_threads``; None leaves that setting alone. Both are restored on exit, also when the
    block raises. ValueError for a count below 1.
    """
    for name, value in (("numba_threads", numba_threads), ("blas_threads", blas_threads)):
        if value is not None and value < 1:
            raise ValueError(f"{name} must be >= 1, got {value}")
    previous = current_numba_threads()
    token = _CALLER_THREADS.set(previous) if _CALLER_THREADS.get() is None else None
    with contextlib.ExitStack() as stack:
        if token is not None:
            stack.callback(_CALLER_THREADS.reset, token)
        if blas_threads is not None:
            stack.enter_context(_blas_controller().limit(limits=blas_threads, user_api="blas"))
        try:
            if numba_threads is not None:
                numba.set_num_threads(min(numba_threads, numba.config.NUMBA_NUM_THREADS))
            yield
        finally:
            numba.set_num_threads(previous)
