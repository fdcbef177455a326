"""Tests for raybundle.robust._batch_kernels against the numpy expressions they replace."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.robust._batch_kernels import lowest_msac_cost, rows_with_repeats, smallest_keys, stack_solutions


@pytest.mark.parametrize("num_data, size", [(5, 5), (7, 4), (50, 7), (64, 5)])
def test_smallest_keys_are_the_first_columns_of_argsort(num_data, size):
    keys = np.random.default_rng(num_data).random((300, num_data))
    out = np.empty((300, size), dtype=np.intp)
    smallest_keys(keys, size, out)
    np.testing.assert_array_equal(out, np.argsort(keys, axis=1, kind="stable")[:, :size])


def test_smallest_keys_break_ties_by_the_lower_column():
    keys = np.array([[0.5, 0.1, 0.1, 0.0, 0.5]])
    out = np.empty((1, 4), dtype=np.intp)
    smallest_keys(keys, 4, out)
    np.testing.assert_array_equal(out[0], [3, 1, 2, 0])


def test_smallest_keys_with_many_ties_match_stable_argsort():
    # Keys rounded to one decimal: most rows hold equal keys, in and out of the kept ones.
    keys = np.round(np.random.default_rng(3).random((500, 33)), 1)
    out = np.empty((500, 7), dtype=np.intp)
    smallest_keys(keys, 7, out)
    np.testing.assert_array_equal(out, np.argsort(keys, axis=1, kind="stable")[:, :7])


@pytest.mark.parametrize("population", [3, 8, 40])
def test_rows_with_repeats_matches_the_sorted_test(population):
    samples = np.random.default_rng(population).integers(0, population, size=(400, 7))
    ordered = np.sort(samples, axis=1)
    expected = np.flatnonzero(np.any(ordered[:, 1:] == ordered[:, :-1], axis=1))
    assert 0 < expected.size < 400 or population == 3
    np.testing.assert_array_equal(rows_with_repeats(samples), expected)
    assert rows_with_repeats(np.arange(14).reshape(2, 7)).size == 0


def test_stack_solutions_keeps_the_counted_finite_ones_in_sample_order():
    rng = np.random.default_rng(1)
    out = rng.normal(size=(40, 3, 3, 3))
    counts = rng.integers(0, 4, 40)
    out[5, 0, 1, 2] = np.nan
    out[9, 2, 0, 0] = np.inf
    counts[5], counts[9] = 2, 3
    models, owner = stack_solutions(out, counts)
    mask = np.arange(3) < counts[:, None]
    expected, expected_owner = out[mask], np.nonzero(mask)[0]
    finite = np.isfinite(expected).all(axis=(1, 2))
    np.testing.assert_array_equal(models, expected[finite])
    np.testing.assert_array_equal(owner, expected_owner[finite])
    assert 5 in owner and 9 in owner  # the samples keep their finite solutions
    assert len(owner) == int(counts.sum()) - 2


def test_stack_solutions_of_degenerate_samples_is_empty():
    models, owner = stack_solutions(np.zeros((4, 10, 3, 3)), np.zeros(4, dtype=np.int64))
    assert models.shape == (0, 3, 3) and owner.shape == (0,)


def test_lowest_msac_cost_matches_numpy_and_counts_nan_as_an_outlier():
    rng = np.random.default_rng(2)
    sq = rng.exponential(2.0, (30, 200))
    sq[4, ::3] = np.nan
    sq[7, :] = np.inf
    t2 = 1.5
    costs = np.fmin(sq, t2).sum(axis=1)
    row, cost = lowest_msac_cost(sq, t2)
    assert row == int(np.argmin(costs))
    assert cost == pytest.approx(costs[row], rel=1e-12)
    row4, cost4 = lowest_msac_cost(np.ascontiguousarray(sq[4:5]), t2)
    assert row4 == 0 and cost4 == pytest.approx(costs[4], rel=1e-12)


def test_lowest_msac_cost_takes_the_first_of_equal_rows():
    sq = np.array([[3.0, 0.5], [0.5, 0.1], [0.1, 0.5]])
    assert lowest_msac_cost(sq, 1.0) == (1, 0.6)
