"""Generic robust model fitting: MSAC-scored, locally optimised RANSAC over a small ``Estimator`` protocol.

Hypotheses come from random minimal samples (Fischler & Bolles, "Random Sample Consensus", CACM 1981) and are
scored with the truncated quadratic MSAC cost Σ min(e², t²) (Torr & Zisserman, "MLESAC: A New Robust Estimator with
Application to Estimating Image Geometry", CVIU 2000). The number of samples adapts to the best inlier ratio w
found so far, N = log(1 − p) / log(1 − wˢ) (Hartley & Zisserman, 2nd ed., §4.7.1, Alg. 4.5). Every new best model
is locally optimised (LO-RANSAC: Chum, Matas & Kittler, "Locally Optimized RANSAC", DAGM 2003; the LO' variant of
Lebeda, Matas & Chum, "Fixing the Locally Optimized RANSAC", BMVC 2012): a non-minimal re-estimation on its inliers,
a few inner iterations on random inlier subsets of size min(#inliers, 7·s), then the estimator's own refinement.
The winner is re-estimated and refined once more on all its inliers.

The estimator holds its data (correspondences, 2D–3D matches, ...); this module deals only in indices into it.
An estimator that also solves and scores many samples per call (``BatchEstimator``) gets its minimal samples in
blocks (``raybundle.robust._batch``), which removes the per-sample Python overhead; the method is unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from raybundle._validation import as_array, is_int, is_real
from raybundle.robust import _batch, _batch_kernels

Model = Any

# Rounds of re-estimation on all inliers of the winner before its final refinement; each round stops early when the
# MSAC score no longer improves.
_FINAL_ROUNDS = 4
# Inner LO samples hold this many times the minimal sample size (Lebeda et al. 2012, §3).
_LO_SAMPLE_FACTOR = 7


class Estimator(Protocol):
    """What RANSAC needs from a model family; the estimator owns the N data, RANSAC passes indices into them.

    ``min_sample_size``: the size s of a minimal sample. ``estimate(data_indices (K,) int)`` fits models to the
    K ≥ s indexed data (K = s: minimal solver; K > s: non-minimal, e.g. least squares) and returns a sequence of
    0..k models (an empty one for a degenerate sample). ``residuals(model)`` returns the (N,) squared error
    e² ≥ 0 of every datum (e.g. squared Sampson distance, squared reprojection error); NaN or inf counts as an
    outlier. An estimator may also have ``refine``, see ``RefiningEstimator``.
    """

    min_sample_size: int

    def estimate(self, data_indices: np.ndarray) -> Sequence[Model]: ...

    def residuals(self, model: Model) -> np.ndarray: ...


class RefiningEstimator(Estimator, Protocol):
    """An ``Estimator`` with a non-linear refinement, used as the last step of local optimisation.

    ``refine(model, inlier_indices (K,) int)`` returns an improved model, or None to keep ``model``. RANSAC looks it
    up with ``getattr(estimator, "refine", None)`` and skips the step when it is absent.
    """

    def refine(self, model: Model, inlier_indices: np.ndarray) -> Model | None: ...


class BatchEstimator(Estimator, Protocol):
    """An ``Estimator`` that also solves and scores many minimal samples per call; ``ransac`` then samples in blocks.

    ``estimate_batch(samples (B, s) int)`` returns ``(models (M, ...), owner (M,) int)``: the candidate models of
    all B minimal samples stacked in one array (several per sample for multi-solution solvers, none for a
    degenerate one) and the row of ``samples`` each came from. ``residuals_batch(models (M, ...))`` returns the
    (M, N) squared errors of every datum under every model, as ``residuals`` gives them one model at a time. Each
    row ``models[m]`` must be a model that ``residuals``, ``estimate``'s LO fits and ``refine`` accept. ``ransac``
    draws blocks of B samples (8, 8, 16, ... up to 256 and the samples still needed; fewer for large N, see
    ``raybundle.robust._batch``), keeps the best model of the block, runs LO when
    it beats the best so far and recomputes the adaptive sample count after each block; non-minimal fits (LO and
    the final polish) still go through ``estimate``. ``ransac`` looks both methods up with ``getattr`` and uses
    the per-sample path when either is absent.
    """

    def estimate_batch(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def residuals_batch(self, models: np.ndarray) -> np.ndarray: ...


class EstimatorFactory(Protocol):
    """Builds an ``Estimator`` over its data, e.g. ``ESTIMATORS["homography"](points1, points2)``."""

    def __call__(self, *args: Any, **kwargs: Any) -> Estimator: ...


ESTIMATORS: dict[str, EstimatorFactory] = {}


def register_estimator(name: str) -> Callable[[EstimatorFactory], EstimatorFactory]:
    """Class or function decorator that registers an estimator factory in ``ESTIMATORS`` under ``name``."""

    def wrap(factory: EstimatorFactory) -> EstimatorFactory:
        if name in ESTIMATORS and ESTIMATORS[name] is not factory:
            raise ValueError(f"an estimator named {name!r} is already registered")
        ESTIMATORS[name] = factory
        return factory

    return wrap


@dataclass(frozen=True)
class RansacOptions:
    """How ``ransac`` samples, scores and stops.

    max_error: inlier threshold t on the residual e = sqrt(squared error), in the data's units (e.g. pixels);
        required. MSAC truncates each datum's cost at t².
    confidence: probability p of drawing at least one all-inlier sample, which sets the adaptive number of
        iterations; in (0, 1). Default 0.999.
    min_iterations: samples drawn at least, even when the adaptive count is smaller. Default 10.
    max_iterations: samples drawn at most. Default 10000.
    local_optimization: run LO-RANSAC on every new best model. Default True.
    lo_iterations: inner LO iterations, each a non-minimal fit on a random subset of the current inliers of size
        min(#inliers, 7·min_sample_size). Default 10.
    lo_refit: let LO (and the final polish) re-estimate the model non-minimally on inliers. False leaves only the
        estimator's ``refine``, applied to each new best model (or once to the winner without LO): right for models
        whose refined minimal solution beats any linear non-minimal fit and whose refinement is cheap (absolute
        pose: P3P then Levenberg–Marquardt). Default True.
    min_inliers: the fewest inliers a model needs to be of use to the caller. RANSAC then draws no more samples
        than an all-inlier sample at the inlier ratio min_inliers / N needs (at the confidence): if no model with
        that support has appeared by then, with probability ``confidence`` there is none. 0 (default): no bound.
    seed: an int or None (fresh entropy) for ``numpy.random.default_rng``, or a ``numpy.random.Generator`` that is
        drawn from (and so advanced). Default 0: reproducible.
    """

    max_error: float
    confidence: float = 0.999
    min_iterations: int = 10
    max_iterations: int = 10000
    local_optimization: bool = True
    lo_iterations: int = 10
    lo_refit: bool = True
    min_inliers: int = 0
    seed: int | np.random.Generator | None = 0

    def check(self) -> None:
        """Raise ValueError for a value out of range or of the wrong kind."""
        if not (is_real(self.max_error) and math.isfinite(self.max_error) and self.max_error > 0):
            raise ValueError(f"max_error must be positive and finite, got {self.max_error!r}")
        if not (is_real(self.confidence) and 0.0 < self.confidence < 1.0):
            raise ValueError(f"confidence must lie in (0, 1), got {self.confidence!r}")
        for name, low in (("min_iterations", 0), ("max_iterations", 1), ("lo_iterations", 0), ("min_inliers", 0)):
            value = getattr(self, name)
            if not (is_int(value) and value >= low):
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if self.min_iterations > self.max_iterations:
            raise ValueError(
                f"min_iterations ({self.min_iterations}) must not exceed max_iterations ({self.max_iterations})"
            )
        for name in ("local_optimization", "lo_refit"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        seed = self.seed
        if not (seed is None or isinstance(seed, np.random.Generator) or (is_int(seed) and seed >= 0)):
            raise ValueError(f"seed must be None, a non-negative integer or a numpy Generator, got {seed!r}")


@dataclass(frozen=True, eq=False)
class RansacResult:
    """What ``ransac`` found.

    model: the best model, or None when no sample gave one. inlier_mask (N,) bool: data with e ≤ max_error under
    ``model``. num_inliers: its count; inlier_ratio = num_inliers / N (0 for N = 0). score: the MSAC cost
    Σ min(e², t²) of ``model`` (inf without a model); lower is better. iterations: minimal samples drawn.
    success: a model with at least min_sample_size inliers was found. message: why it stopped, in words.
    """

    model: Model | None
    inlier_mask: np.ndarray
    num_inliers: int
    score: float
    iterations: int
    inlier_ratio: float
    success: bool
    message: str


@dataclass(frozen=True, eq=False)
class _Hypothesis:
    model: Model
    score: float
    mask: np.ndarray

    @property
    def num_inliers(self) -> int:
        return int(np.count_nonzero(self.mask))


def required_iterations(
    inlier_ratio: float, sample_size: int, confidence: float, min_iterations: int = 0, max_iterations: int = 10**9
) -> int:
    """Samples needed to draw one all-inlier sample of ``sample_size`` with probability ``confidence``.

    N = ⌈log(1 − p) / log(1 − wˢ)⌉ for inlier ratio w, clamped to [min_iterations, max_iterations].
    """
    if not (is_real(inlier_ratio) and 0.0 <= inlier_ratio <= 1.0):
        raise ValueError(f"inlier_ratio must lie in [0, 1], got {inlier_ratio!r}")
    if not (is_int(sample_size) and sample_size >= 1):
        raise ValueError(f"sample_size must be a positive integer, got {sample_size!r}")
    if not (is_real(confidence) and 0.0 < confidence < 1.0):
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    p_good = float(inlier_ratio) ** int(sample_size)
    if p_good >= 1.0:
        n = 0.0
    elif p_good <= 0.0:
        n = math.inf
    else:
        n = math.ceil(math.log1p(-confidence) / math.log1p(-p_good))
    return int(max(min_iterations, min(max_iterations, n)))


def ransac(estimator: Estimator, num_data: int, options: RansacOptions) -> RansacResult:
    """Robustly fit ``estimator``'s model to its ``num_data`` data (see the module docstring for the method).

    estimator: an ``Estimator`` (optionally with ``refine``, or a ``BatchEstimator``, whose minimal samples are
    drawn, solved and scored in blocks) over N = ``num_data`` data. Returns a ``RansacResult``
    with inlier_mask (N,). Too few data for a minimal sample, or no model from any sample, gives success=False
    with a message, not an error. Raises ValueError for bad options, a negative ``num_data``, a bad
    ``min_sample_size`` or residuals of the wrong shape; TypeError when ``estimator`` or ``options`` is not one.
    """
    if not isinstance(options, RansacOptions):
        raise TypeError(f"options must be a RansacOptions, got {type(options).__name__}")
    options.check()
    if not (is_int(num_data) and num_data >= 0):
        raise ValueError(f"num_data must be a non-negative integer, got {num_data!r}")
    for method in ("estimate", "residuals"):
        if not callable(getattr(estimator, method, None)):
            raise TypeError(f"estimator {type(estimator).__name__} has no {method}() method")
    s = getattr(estimator, "min_sample_size", None)
    if not (is_int(s) and s >= 1):
        raise ValueError(f"estimator.min_sample_size must be a positive integer, got {s!r}")
    num_data, s = int(num_data), int(s)

    if num_data < s:
        return _failure(num_data, 0, f"need at least {s} data for a minimal sample, got {num_data}")

    sample_rng, lo_rng = _generators(options.seed)
    scorer = _Scorer(estimator, num_data, float(options.max_error) ** 2)
    best: _Hypothesis | None = None
    # A model with fewer than min_inliers inliers is a failure anyway: once enough samples were drawn to catch an
    # all-inlier sample at the inlier ratio min_inliers / N, a model that would count cannot have been missed.
    floor = min(options.min_inliers, num_data) / num_data
    needed = required_iterations(floor, s, options.confidence, options.min_iterations, options.max_iterations)
    iterations = 0
    batch = _batch.is_batch_estimator(estimator)
    while iterations < needed:
        if batch:
            count = _batch.next_block_size(iterations, needed, num_data)  # 8, 8, 16, 32, ... (see _batch)
            iterations += count
            improved = scorer.best_of_block(_batch.draw_samples(sample_rng, num_data, s, count), best)
        else:
            iterations += 1
            sample = sample_rng.choice(num_data, size=s, replace=False)
            improved = scorer.best_of(estimator.estimate(sample), best)
        if improved is best:
            continue
        best = improved
        if options.local_optimization:
            best = (_local_optimization(scorer, best, s, options.lo_iterations, lo_rng) if options.lo_refit
                    else scorer.refined(best))
        needed = required_iterations(
            max(best.num_inliers / num_data, floor), s, options.confidence, options.min_iterations,
            options.max_iterations,
        )

    if best is None:
        return _failure(num_data, iterations, f"no model found in {iterations} samples (all were degenerate)")
    if options.lo_refit:
        best = _final_optimization(scorer, best, s)
    elif not options.local_optimization:
        best = scorer.refined(best)  # (with LO on, every new best was refined already)

    k = best.num_inliers
    stop = "the confidence was reached" if iterations < options.max_iterations else "max_iterations was reached"
    if k >= s:
        success, message = True, f"{k} of {num_data} data are inliers ({k / num_data:.1%}); {stop}"
    else:
        success, message = False, f"the best model has {k} inliers, fewer than min_sample_size = {s}; {stop}"
    return RansacResult(
        model=best.model,
        inlier_mask=best.mask,
        num_inliers=k,
        score=best.score,
        iterations=iterations,
        inlier_ratio=k / num_data,
        success=success,
        message=message,
    )


class _Scorer:
    """MSAC scoring of models against the estimator's data, vectorised over the N data."""

    def __init__(self, estimator: Estimator, num_data: int, threshold_sq: float) -> None:
        self.estimator = estimator
        self.num_data = num_data
        self.threshold_sq = threshold_sq

    def best_of(self, models: Sequence[Model] | None, best: _Hypothesis | None) -> _Hypothesis | None:
        """The lowest-cost of ``best`` and ``models``; ``best`` itself (the same object) when none beats it."""
        for model in () if models is None else models:
            sq = as_array("estimator.residuals(model)", self.estimator.residuals(model), (self.num_data,), finite=False)
            # The block path's cost kernel, so that block and single models are scored alike (NaN costs t²).
            score = _batch_kernels.lowest_msac_cost(np.ascontiguousarray(sq)[None], self.threshold_sq)[1]
            if best is None or score < best.score:
                best = _Hypothesis(model, score, sq <= self.threshold_sq)
        return best

    def best_of_block(self, samples: np.ndarray, best: _Hypothesis | None) -> _Hypothesis | None:
        """``best_of`` for the models of a block of minimal samples (B, s) of a ``BatchEstimator``."""
        found = _batch.best_of_block(self.estimator, samples, self.num_data, self.threshold_sq)
        if found is None or (best is not None and not found[1] < best.score):
            return best
        model, score, sq = found
        return _Hypothesis(model, score, sq <= self.threshold_sq)

    def refined(self, best: _Hypothesis) -> _Hypothesis:
        """``best`` after the estimator's optional ``refine`` on its inliers, kept only if the score improves."""
        refine = getattr(self.estimator, "refine", None)
        if refine is None:
            return best
        model = refine(best.model, np.flatnonzero(best.mask))
        return best if model is None else self.best_of([model], best)


def _local_optimization(scorer: _Scorer, best: _Hypothesis, s: int, lo_iterations: int, rng) -> _Hypothesis:
    """LO' of Lebeda et al. 2012: non-minimal fits on all inliers, then on random inlier subsets, then refine."""
    estimator, lo_size = scorer.estimator, _LO_SAMPLE_FACTOR * s
    if best.num_inliers < s:
        return best
    fitted = best.mask
    best = scorer.best_of(estimator.estimate(np.flatnonzero(fitted)), best)
    for _ in range(lo_iterations):
        inliers = np.flatnonzero(best.mask)
        if inliers.size < s:
            break
        if inliers.size <= lo_size:
            # The subset would be every inlier: no randomness left, so fit only an inlier set not yet fitted.
            if np.array_equal(best.mask, fitted):
                break
            fitted, subset = best.mask, inliers
        else:
            subset = rng.choice(inliers, size=lo_size, replace=False)
        best = scorer.best_of(estimator.estimate(subset), best)
    return scorer.refined(best)


def _final_optimization(scorer: _Scorer, best: _Hypothesis, s: int) -> _Hypothesis:
    """Re-estimate on all inliers of the winner while that lowers the score, then refine."""
    for _ in range(_FINAL_ROUNDS):
        inliers = np.flatnonzero(best.mask)
        if inliers.size < s:
            break
        improved = scorer.best_of(scorer.estimator.estimate(inliers), best)
        if improved is best:
            break
        best = improved
    return scorer.refined(best)


def _generators(seed: int | np.random.Generator | None) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent streams for the minimal samples and for LO, so LO does not change which samples are drawn."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    return rng, rng.spawn(1)[0]


def _failure(num_data: int, iterations: int, message: str) -> RansacResult:
    return RansacResult(
        model=None,
        inlier_mask=np.zeros(num_data, dtype=bool),
        num_inliers=0,
        score=math.inf,
        iterations=iterations,
        inlier_ratio=0.0,
        success=False,
        message=message,
    )
