"""Tests for raybundle._resources.peak_rss_mb."""

from __future__ import annotations

import resource
import subprocess
import sys

import numpy as np

from raybundle._resources import peak_rss_mb


def test_peak_grows_with_an_allocation_and_counts_finished_workers():
    before = peak_rss_mb()
    block = np.ones(40 * 2**20 // 8)  # 40 MiB, touched
    after = peak_rss_mb()
    assert after["process"] >= before["process"] + 35
    assert after["process"] == round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    del block
    # A child that peaks at ~60 MiB shows under "workers" once it has finished.
    subprocess.run([sys.executable, "-c", "b = bytearray(60 * 2**20); b[::4096] = b'x' * len(b[::4096])"], check=True)
    assert peak_rss_mb()["workers"] >= 60
