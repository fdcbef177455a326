"""Block sampling and scoring for ``ransac`` with a ``BatchEstimator``: B minimal samples drawn, solved and scored
per call, so that Python's per-sample overhead (one ``estimate`` and one ``residuals`` call per sample, ~45 µs)
is paid once per block instead.

The scoring is the same MSAC cost as the per-sample path (Torr & Zisserman 2000), Σ min(e², t²) over the data,
taken for all models of the block at once; only the block's best model leaves this module.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from raybundle._validation import as_array
from raybundle.robust import _batch_kernels

# The most samples drawn, solved and scored together. Blocks double from FIRST_BLOCK_SIZE (each is at most the
# samples drawn so far), so that data with few outliers, which need only a handful of samples, do not pay for a
# full block, while hopeless pairs that run to thousands of samples pay the per-call overhead (~150 µs of numpy
# calls around the kernels) a few dozen times instead of hundreds: on 200 lego pairs, blocks of 256 rather than 32
# cut verification from 60 to 39 ms a pair. The adaptive stop then overshoots by at most one block, never more
# than the samples drawn before it.
BLOCK_SIZE = 256
FIRST_BLOCK_SIZE = 8
# A block's residuals are (models × N) float64 with up to 10 models a sample (the 5-point solver): samples × N is
# kept below this (≤ 40 MiB at 10 models a sample), so large data sets get smaller blocks.
_BLOCK_RESIDUALS = 2 ** 19
# Populations up to this size draw samples by ranking random keys (exactly without replacement, O(B·N log N));
# larger ones draw with replacement and redraw the rows that repeat an index, which become rare as N grows.
_SMALL_POPULATION = 64


def is_batch_estimator(estimator: Any) -> bool:
    """Whether ``estimator`` has callable ``estimate_batch`` and ``residuals_batch`` (the ``BatchEstimator``
    extension)."""
    return callable(getattr(estimator, "estimate_batch", None)) and callable(
        getattr(estimator, "residuals_batch", None))


def next_block_size(drawn: int, needed: int, num_data: int) -> int:
    """Samples in the next block, after ``drawn`` of the ``needed`` ones, for data of ``num_data`` points."""
    cap = max(FIRST_BLOCK_SIZE, min(BLOCK_SIZE, _BLOCK_RESIDUALS // max(num_data, 1)))
    return max(1, min(cap, needed - drawn, max(FIRST_BLOCK_SIZE, drawn)))


def draw_samples(rng: np.random.Generator, num_data: int, size: int, count: int) -> np.ndarray:
    """``count`` minimal samples (count, size) intp of distinct indices into range(num_data) (num_data ≥ size),
    each uniform over the size-subsets (in random order); reproducible for the state of ``rng``."""
    if num_data <= _SMALL_POPULATION:
        keys = rng.random((count, num_data))
        out = np.empty((count, size), dtype=np.intp)
        _batch_kernels.smallest_keys(keys, size, out)  # the first `size` columns of argsort(keys, axis=1)
        return out
    samples = rng.integers(0, num_data, size=(count, size), dtype=np.intp)
    while True:
        repeats = _batch_kernels.rows_with_repeats(samples)
        if repeats.size == 0:
            return samples
        samples[repeats] = rng.integers(0, num_data, size=(repeats.size, size), dtype=np.intp)


def best_of_block(estimator: Any, samples: np.ndarray, num_data: int,
                  threshold_sq: float) -> tuple[Any, float, np.ndarray] | None:
    """The lowest-cost model of the block: (model, MSAC score, squared errors (N,)), or None when every sample of
    ``samples`` (B, s) was degenerate. Ties go to the earlier model, as in the per-sample path.

    Raises ValueError when ``estimate_batch`` or ``residuals_batch`` returns arrays of inconsistent shapes.
    """
    models, owner = estimator.estimate_batch(samples)
    num_models = len(models)
    owner = as_array("estimator.estimate_batch(samples) owner", owner, (num_models,), dtype=np.intp)
    if num_models == 0:
        return None
    if owner.min() < 0 or owner.max() >= len(samples):
        raise ValueError(f"estimator.estimate_batch returned owners outside [0, {len(samples)})")
    sq = as_array("estimator.residuals_batch(models)", estimator.residuals_batch(models), (num_models, num_data),
                  finite=False)
    k, score = _batch_kernels.lowest_msac_cost(np.ascontiguousarray(sq), float(threshold_sq))
    return np.array(models[k]), score, sq[k]
