"""Tests for raybundle._resources: peak_rss_mb and stage_peak."""

from __future__ import annotations

import os
import resource
import subprocess
import sys

import numpy as np
import pytest

from raybundle._resources import peak_rss_mb


def _current_rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs Linux's /proc to size the allocation")
def test_peak_grows_with_an_allocation_and_counts_finished_workers():
    before = peak_rss_mb()
    # Earlier tests in this process may have peaked higher than it now holds: allocate past that peak.
    block = np.ones(int((before["process"] - _current_rss_mb() + 40) * 2**20) // 8)  # touched
    after = peak_rss_mb()
    assert after["process"] >= before["process"] + 35
    assert after["process"] == round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    del block
    # A child that peaks at ~60 MiB shows under "workers" once it has finished.
    subprocess.run([sys.executable, "-c", "b = bytearray(60 * 2**20); b[::4096] = b'x' * len(b[::4096])"], check=True)
    assert peak_rss_mb()["workers"] >= 60


def test_stage_peak_measures_each_stage_apart():
    from raybundle._resources import stage_peak

    with stage_peak() as big:
        block = np.ones(80 * 2**20 // 8)  # 80 MiB, touched
        del block
    with stage_peak() as small:
        np.ones(1000).sum()
    assert big.mb >= 75
    if big.exact and small.exact:  # Linux resets the high-water mark per stage
        assert small.mb < big.mb - 50
    else:  # elsewhere each is the peak since start, an upper bound
        assert small.mb >= big.mb
    record = big.as_dict()
    assert set(record) == {"process", "workers", "stage_only"} and record["process"] == big.mb
