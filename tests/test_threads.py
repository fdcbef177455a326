"""raybundle._threads.thread_limits: numba's thread count and the BLAS limit hold inside the block only."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import numba
import pytest
from threadpoolctl import threadpool_info

from raybundle._threads import caller_numba_threads, current_numba_threads, thread_limits


def _blas_threads() -> list[int]:
    return [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]


def test_numba_threads_are_set_and_restored_also_on_error():
    before = numba.get_num_threads()
    with thread_limits(numba_threads=1):
        assert numba.get_num_threads() == 1
    assert numba.get_num_threads() == before
    with pytest.raises(RuntimeError), thread_limits(numba_threads=1):
        raise RuntimeError("inside")
    assert numba.get_num_threads() == before
    with thread_limits(numba_threads=10_000):  # capped at the pool's size
        assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS
    with thread_limits():
        assert numba.get_num_threads() == before


def test_blas_limit_is_set_and_restored():
    before = _blas_threads()
    with thread_limits(blas_threads=1):
        assert all(n == 1 for n in _blas_threads())
    assert _blas_threads() == before


def test_bad_counts_are_rejected():
    with pytest.raises(ValueError, match="numba_threads must be >= 1"), thread_limits(numba_threads=0):
        pass
    with pytest.raises(ValueError, match="blas_threads must be >= 1"), thread_limits(blas_threads=0):
        pass


def test_caller_threads_are_those_before_the_outermost_block():
    before = numba.get_num_threads()
    assert caller_numba_threads() == before
    with thread_limits(numba_threads=1):
        with thread_limits(numba_threads=1):
            # What a mapper's large adjustment asks for: the threads its caller had, not the mapper's one.
            assert numba.get_num_threads() == 1 and caller_numba_threads() == before
        assert caller_numba_threads() == before
    with pytest.raises(RuntimeError), thread_limits(numba_threads=1):
        raise RuntimeError("inside")
    assert caller_numba_threads() == before  # outside every block again, after an error too


def test_current_count_is_numbas_in_every_thread():
    before = numba.get_num_threads()
    assert current_numba_threads() == before
    seen = {}

    def other() -> None:  # a fresh thread starts at the pool's size, whatever this thread set
        seen["other"] = (current_numba_threads(), numba.get_num_threads())

    with thread_limits(numba_threads=1):
        assert current_numba_threads() == 1 == numba.get_num_threads()
        worker = threading.Thread(target=other)
        worker.start()
        worker.join()
    assert seen["other"][0] == seen["other"][1]
    assert current_numba_threads() == before


def test_blas_library_loaded_after_a_first_block_is_limited_too():
    # In a fresh interpreter: the first block sees numpy's BLAS only; scipy.linalg then brings its own, which the
    # next block must limit as well (the controller is made again when modules were imported).
    code = (
        "import numpy\n"
        "from threadpoolctl import threadpool_info\n"
        "from raybundle._threads import thread_limits\n"
        "with thread_limits(blas_threads=1): pass\n"
        "import scipy.linalg\n"
        "paths = lambda: {p['filepath'] for p in threadpool_info() if p['user_api'] == 'blas'}\n"
        "with thread_limits(blas_threads=1):\n"
        "    limited = [p['num_threads'] for p in threadpool_info() if p['user_api'] == 'blas']\n"
        "print(len(paths()), limited)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "OPENBLAS_NUM_THREADS": "2"}).stdout.split(maxsplit=1)
    assert int(out[0]) >= 1
    assert out[1].strip() == str([1] * int(out[0]))
