"""Tests for raybundle.features.pairs: exhaustive and sequential pair lists."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from raybundle.features.pairs import PAIR_GENERATORS, exhaustive_pairs, sequential_pairs


@pytest.mark.parametrize("n", [0, 1, 2, 5, 30])
def test_exhaustive(n):
    p = exhaustive_pairs(n)
    assert p.shape == (n * (n - 1) // 2, 2) and p.dtype == np.int64
    assert [tuple(r) for r in p.tolist()] == list(itertools.combinations(range(n), 2))


@pytest.mark.parametrize(("n", "overlap"), [(0, 3), (1, 10), (2, 10), (5, 2), (20, 10), (12, 20)])
def test_sequential(n, overlap):
    p = sequential_pairs(n, overlap)
    expected = [(i, i + k) for i in range(n) for k in range(1, overlap + 1) if i + k < n]
    assert p.shape == (len(expected), 2) and p.dtype == np.int64
    assert [tuple(r) for r in p.tolist()] == expected
    assert len(p) == sum(max(n - k, 0) for k in range(1, overlap + 1))


def test_sequential_default_overlap_and_registry():
    assert len(sequential_pairs(20)) == 145  # 19 + 18 + ... + 10
    assert PAIR_GENERATORS["exhaustive"] is exhaustive_pairs
    assert PAIR_GENERATORS["sequential"] is sequential_pairs


def test_bad_input():
    for bad in (-1, 2.0, True, "3"):
        with pytest.raises(ValueError, match="n must"):
            exhaustive_pairs(bad)
        with pytest.raises(ValueError, match="n must"):
            sequential_pairs(bad)
    for bad in (0, -2, 1.5):
        with pytest.raises(ValueError, match="overlap"):
            sequential_pairs(5, bad)
