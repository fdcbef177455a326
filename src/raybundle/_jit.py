"""Kernels compiled twice: serially, and with ``parallel=True`` for numba's threads; each call picks one.

A ``parallel=True`` kernel compiles two to three times slower than the same kernel without it (its prange loops
are outlined into a gufunc and lowered again), and on one thread it gains nothing. The incremental mapper runs
numba on one thread (its adjustments are small), so it should not pay for the parallel code, while a large
bundle adjustment on several cores wants it. ``threaded_kernel`` therefore makes two dispatchers of one function,
and a call runs ``.serial`` when numba's thread count is 1, ``.parallel`` otherwise. Each is compiled (or
loaded from numba's cache) the first time it is called, so a process only pays for the flavour it uses.

The body must give the same result whichever way its prange loops are split: the two flavours are then
bit-identical. Scratch arrays belong at the top of a prange iteration over chunks of work, never per item: the
serial flavour would allocate them once per item (numba hoists allocations out of parallel loops only).
"""

from __future__ import annotations

import functools
import types

import numba as nb

from raybundle._threads import current_numba_threads


def _renamed(func, suffix: str):
    """A copy of ``func`` named ``<name>_<suffix>``: numba names a function's cache files after its qualified
    name, so the two flavours keep separate caches."""
    twin = types.FunctionType(func.__code__, func.__globals__, f"{func.__name__}_{suffix}", func.__defaults__,
                              func.__closure__)
    twin.__qualname__ = f"{func.__qualname__}_{suffix}"
    twin.__doc__ = func.__doc__
    return twin


class ThreadedKernel:
    """The serial and the parallel dispatcher of one kernel; calling it runs the one for the current thread count."""

    def __init__(self, func, **options) -> None:
        self.serial = nb.njit(cache=True, **options)(_renamed(func, "serial"))
        self.parallel = nb.njit(cache=True, parallel=True, **options)(_renamed(func, "parallel"))
        functools.update_wrapper(self, func)

    def __call__(self, *args):
        if current_numba_threads() == 1:
            return self.serial(*args)
        return self.parallel(*args)


def threaded_kernel(func=None, **options):
    """Decorator: ``ThreadedKernel(func, **options)`` (options as for ``numba.njit``; ``cache=True`` always)."""
    if func is None:
        return lambda f: ThreadedKernel(f, **options)
    return ThreadedKernel(func, **options)
