"""Tests for raybundle.features.match: against cv2.BFMatcher on real SIFT descriptors, and edge cases."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from raybundle.features import _match_kernels as kern
from raybundle.features.detect import FeatureOptions, detect_features, normalize_descriptors
from raybundle.features.match import (
    _PREFILTER_MIN_SIZE_ONE_PAIR,
    MatchOptions,
    PreparedDescriptors,
    descriptor_basis,
    match_descriptors,
    match_prepared,
)
from raybundle.io.images import read_image


@pytest.fixture(scope="module")
def descriptors(repo_data) -> tuple[np.ndarray, np.ndarray]:
    folder = repo_data / "unityhall"
    opts = FeatureOptions(max_num_features=2000)
    return tuple(detect_features(read_image(folder / f"{k}.png"), opts).descriptors for k in (1, 2))


def _opencv(d1, d2, ratio: float, mutual: bool) -> set[tuple[int, int]]:
    """Ratio test on cv2.BFMatcher.knnMatch(k=2), and OpenCV's own nearest neighbours backwards for the check."""
    bf = cv2.BFMatcher(cv2.NORM_L2)
    fwd = {m[0].queryIdx: m[0].trainIdx for m in bf.knnMatch(d1, d2, k=2)
           if len(m) == 2 and m[0].distance < ratio * m[1].distance}
    if mutual:
        back = {m.queryIdx: m.trainIdx for m in bf.match(d2, d1)}
        fwd = {i: j for i, j in fwd.items() if back.get(j) == i}
    return set(fwd.items())


@pytest.mark.parametrize("mutual", [False, True])
@pytest.mark.parametrize("ratio", [0.7, 0.8, 0.9])
def test_agrees_with_opencv_bfmatcher(descriptors, ratio, mutual):
    d1, d2 = descriptors
    ours = match_descriptors(d1, d2, MatchOptions(ratio=ratio, mutual=mutual))
    ref = _opencv(d1, d2, ratio, mutual)
    got = set(map(tuple, ours.tolist()))
    assert len(ref) > 250
    assert len(got & ref) >= 0.99 * len(got | ref)  # measured: identical sets


def test_general_descriptors_agree_with_opencv(descriptors):
    """Descriptors that are not unit vectors take the ‖a‖² + ‖b‖² − 2ab path: raw-SIFT-like scale 512."""
    d1, d2 = (d * 512 for d in descriptors)
    ours = set(map(tuple, match_descriptors(d1, d2, MatchOptions(ratio=0.8, mutual=True)).tolist()))
    ref = _opencv(d1, d2, 0.8, True)
    assert len(ours & ref) >= 0.99 * len(ours | ref)


def test_output_shape_order_and_uniqueness(descriptors):
    d1, d2 = descriptors
    m = match_descriptors(d1, d2)
    assert m.ndim == 2 and m.shape[1] == 2 and m.dtype == np.int64
    assert np.all(np.diff(m[:, 0]) > 0)  # sorted by i, i unique
    assert len(np.unique(m[:, 1])) == len(m)  # mutual: j unique
    assert m[:, 0].max() < len(d1) and m[:, 1].max() < len(d2)
    # Mutual: i is j's nearest neighbour in d1 too (the ratio test is one-way, from d1 to d2, as in OpenCV-style
    # ratio + cross-check; matching d2 to d1 may therefore give a slightly different set).
    d = 2.0 - 2.0 * d1.astype(np.float64) @ d2.T.astype(np.float64)
    np.testing.assert_array_equal(d[:, m[:, 1]].argmin(axis=0), m[:, 0])
    np.testing.assert_array_equal(d[m[:, 0]].argmin(axis=1), m[:, 1])


def test_block_size_does_not_change_the_result(descriptors):
    d1, d2 = descriptors[0][:500], descriptors[1]
    ref = match_descriptors(d1, d2)
    for block in (1, 7, 333, 5000):
        np.testing.assert_array_equal(match_descriptors(d1, d2, MatchOptions(block_size=block)), ref)


def test_max_distance(descriptors):
    d1, d2 = descriptors
    m = match_descriptors(d1, d2, MatchOptions(max_distance=0.4))
    dist = np.linalg.norm(d1[m[:, 0]] - d2[m[:, 1]], axis=1)
    assert len(m) > 0 and np.all(dist <= 0.4 + 1e-6)
    unlimited = match_descriptors(d1, d2)
    assert set(map(tuple, m.tolist())) <= set(map(tuple, unlimited.tolist()))
    assert len(m) < len(unlimited)


def _unit(rng, n: int) -> np.ndarray:
    return normalize_descriptors(rng.random((n, 128)).astype(np.float32), root_sift=False)


def test_edge_cases():
    rng = np.random.default_rng(0)
    a = _unit(rng, 5)
    empty = np.zeros((0, 128), np.float32)
    for x, y in ((empty, a), (a, empty), (empty, empty)):
        m = match_descriptors(x, y)
        assert m.shape == (0, 2) and m.dtype == np.int64
    # One candidate: no second neighbour, the ratio test passes; the mutual check keeps the closest query only.
    one = a[2:3] + 0.01
    one /= np.linalg.norm(one)
    np.testing.assert_array_equal(match_descriptors(a, one), [[2, 0]])
    assert len(match_descriptors(a, one, MatchOptions(mutual=False))) == 5
    np.testing.assert_array_equal(match_descriptors(a[3:4], a), [[0, 3]])


def test_duplicates():
    rng = np.random.default_rng(1)
    a = _unit(rng, 6)
    # A duplicated target is ambiguous: the ratio test rejects it (as OpenCV's knnMatch + ratio does).
    b = np.vstack([a, a[4:5]])
    m = match_descriptors(a, b, MatchOptions(mutual=False))
    assert 4 not in m[:, 0]
    assert set(map(tuple, m.tolist())) == {(i, i) for i in range(6) if i != 4}
    # A duplicated query: without the mutual check both rows match; with it only the first one.
    q = np.vstack([a, a[1:2]])
    m = match_descriptors(q, a, MatchOptions(mutual=False))
    assert {(1, 1), (6, 1)} <= set(map(tuple, m.tolist()))
    m = match_descriptors(q, a, MatchOptions(mutual=True))
    assert (1, 1) in set(map(tuple, m.tolist())) and 6 not in m[:, 0]


def test_ratio_one_keeps_every_nearest_neighbour():
    rng = np.random.default_rng(2)
    a, b = _unit(rng, 40), _unit(rng, 30)
    m = match_descriptors(a, b, MatchOptions(ratio=1.0, mutual=False))
    d = np.linalg.norm(a[:, None] - b[None], axis=2)
    np.testing.assert_array_equal(m, np.column_stack([np.arange(40), d.argmin(axis=1)]))


def test_bad_input():
    rng = np.random.default_rng(3)
    a = _unit(rng, 4)
    with pytest.raises(ValueError, match="descriptor length"):
        match_descriptors(a, a[:, :64])
    with pytest.raises(ValueError, match="d1"):
        match_descriptors(a[0], a)
    bad = a.copy()
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        match_descriptors(a, bad)
    with pytest.raises(TypeError):
        match_descriptors(a, a, {"ratio": 0.8})
    for opts in (dict(ratio=0), dict(ratio=1.5), dict(mutual="yes"), dict(max_distance=-1), dict(block_size=0),
                 dict(block_size=2.0), dict(prefilter_dim=-1), dict(prefilter_dim=2.0), dict(prefilter_candidates=0)):
        with pytest.raises(ValueError):
            MatchOptions(**opts).check()


# --- The projected prefilter: the brute-force matches, found faster --------------------------------------------

SAMPLE = Path(__file__).resolve().parents[2] / "data" / "unityhall"


@pytest.fixture(scope="module")
def sample_descriptors() -> tuple[np.ndarray, np.ndarray]:
    """RootSIFT of two Unity Hall photographs at the default options (~3000 keypoints each: large enough for
    the prefilter to run)."""
    return tuple(detect_features(read_image(SAMPLE / f"{k}.png")).descriptors for k in (1, 2))


def _pairs(m: np.ndarray) -> set[tuple[int, int]]:
    return set(map(tuple, m.tolist()))


def test_prefilter_agrees_with_opencv_brute_force(sample_descriptors):
    """cv2.BFMatcher knnMatch(k=2) + ratio + cross-check is the reference; the prefilter must run here."""
    d1, d2 = sample_descriptors
    assert min(len(d1), len(d2)) >= _PREFILTER_MIN_SIZE_ONE_PAIR
    ours = _pairs(match_descriptors(d1, d2))
    ref = _opencv(d1, d2, 0.8, True)
    assert len(ref) > 300
    assert len(ours & ref) >= 0.99 * len(ref) and len(ours & ref) >= 0.99 * len(ours)


@pytest.mark.parametrize("opts", [dict(), dict(ratio=0.6), dict(ratio=0.95), dict(ratio=1.0), dict(mutual=False),
                                  dict(ratio=1.0, mutual=False), dict(max_distance=0.5)])
def test_prefilter_equals_brute_force(sample_descriptors, opts):
    d1, d2 = sample_descriptors
    exact = match_descriptors(d1, d2, MatchOptions(prefilter_dim=0, **opts))
    np.testing.assert_array_equal(match_descriptors(d1, d2, MatchOptions(**opts)), exact)


@pytest.mark.parametrize("dim, candidates", [(4, 1), (8, 2), (64, 3), (32, 30)])
def test_weak_bounds_fall_back_to_exact_search(sample_descriptors, dim, candidates):
    """Few dimensions or candidates leave most rows and matches to the exact fallbacks (and with 4 dimensions the
    projected ranges hold too many pairs, so the brute-force fallback runs); the matches stay the same."""
    d1, d2 = sample_descriptors
    exact = match_descriptors(d1, d2, MatchOptions(prefilter_dim=0))
    got = match_descriptors(d1, d2, MatchOptions(prefilter_dim=dim, prefilter_candidates=candidates))
    np.testing.assert_array_equal(got, exact)


def test_prefilter_on_unnormalised_descriptors(sample_descriptors):
    """Raw-SIFT-like scale 512: the rounding allowance scales with the norms."""
    d1, d2 = (d * 512 for d in sample_descriptors)
    np.testing.assert_array_equal(match_descriptors(d1, d2), match_descriptors(d1, d2, MatchOptions(prefilter_dim=0)))


def test_prefilter_with_duplicates(sample_descriptors):
    """Repeated rows on both sides. The prefilter breaks exact ties towards the lower row (its exact distances are
    per pair in float64); the brute-force product may not (BLAS can round two equal rows of a block differently),
    so the two agree up to such ties."""
    d1, d2 = sample_descriptors
    n = len(d1)
    a = np.vstack([d1, d1[:200]])
    b = np.vstack([d2[:1500], d1[100:300], d2[1500:]])
    got, exact = _pairs(match_descriptors(a, b)), _pairs(match_descriptors(a, b, MatchOptions(prefilter_dim=0)))
    same_row = {(i % n, j) for i, j in exact}  # a copy winning the tie is the same match
    assert len(got & same_row) >= 0.99 * max(len(got), len(exact))
    assert {(100 + t, 1500 + t) for t in range(200)} <= got  # copied rows match their copies...
    assert all(i < n for i, _ in got)  # ...and a repeated query never wins the tie


def test_prepared_sets_share_a_basis(sample_descriptors):
    d1, d2 = sample_descriptors
    basis = descriptor_basis([d1, d2])
    assert basis.shape == (128, 32) and basis.dtype == np.float32
    np.testing.assert_allclose(basis.T @ basis, np.eye(32), atol=1e-5)
    p1, p2 = PreparedDescriptors.of(d1, basis), PreparedDescriptors.of(d2, basis)
    np.testing.assert_array_equal(match_prepared(p1, p2, MatchOptions()), match_descriptors(d1, d2))
    # Projected distances never exceed the true ones (the bound everything rests on).
    exact = np.sum((d1[:50, None] - d2[None, :400]) ** 2, axis=2)
    proj = np.sum((p1.proj[:50, None] - p2.proj[None, :400]) ** 2, axis=2)
    assert np.all(proj <= exact + 1e-5) and np.mean(proj) > 0.5 * np.mean(exact)
    assert descriptor_basis([d1], MatchOptions(prefilter_dim=0)) is None
    assert descriptor_basis([d1[:, :16]]) is None  # no fewer dimensions to project on


@pytest.mark.parametrize("m", [3, 255, 256, 700])
def test_scan_block_against_numpy(m):
    """Per row the k smallest values and their columns (ties: lower column), per column the two smallest."""
    rng = np.random.default_rng(m)
    G = rng.integers(0, 40, (37, m)).astype(np.float32)  # many exact ties
    pa2 = rng.integers(0, 4, 37).astype(np.float32)
    pb2 = rng.integers(0, 4, m).astype(np.float32)
    k = 5
    top_val, top_idx = np.empty((37, k), np.float32), np.empty((37, k), np.int64)
    c1, c2 = np.full(m, kern.BIG, np.float32), np.full(m, kern.BIG, np.float32)
    kern.scan_block(G, pa2, pb2, top_val, top_idx, c1, c2, True)
    v = (G + pb2) + pa2[:, None]
    order = np.argsort(v, axis=1, kind="stable")[:, :k]
    kk = min(k, m)
    np.testing.assert_array_equal(top_idx[:, :kk], order[:, :kk])
    np.testing.assert_array_equal(top_val[:, :kk], np.take_along_axis(v, order, 1)[:, :kk])
    assert np.all(top_idx[:, kk:] == -1)
    s = np.sort(v, axis=0)
    np.testing.assert_array_equal(c1, s[0])
    np.testing.assert_array_equal(c2, s[1])


@pytest.mark.parametrize("m", [40, 700, 3000])
def test_scan_block_with_more_ties_than_its_buffer(m):
    """Rows where far more than k values tie at the k-th smallest (here every value) take the element-by-element
    search; rows with few ties the buffered one. Both give the k lowest columns among equals."""
    rng = np.random.default_rng(m)
    G = rng.standard_normal((6, m)).astype(np.float32)
    G[0] = 1.0  # all equal: every column ties
    G[1, ::2] = -5.0  # half the columns tie at the minimum
    G[2] = np.round(G[2])  # a handful of distinct values
    zeros_a, zeros_b = np.zeros(6, np.float32), np.zeros(m, np.float32)
    k = 9
    top_val, top_idx = np.empty((6, k), np.float32), np.empty((6, k), np.int64)
    c1, c2 = np.full(m, kern.BIG, np.float32), np.full(m, kern.BIG, np.float32)
    kern.scan_block(G, zeros_a, zeros_b, top_val, top_idx, c1, c2, False)
    order = np.argsort(G, axis=1, kind="stable")[:, :k]
    np.testing.assert_array_equal(top_idx, order)
    np.testing.assert_array_equal(top_val, np.take_along_axis(G, order, 1))
    assert np.all(c1 == kern.BIG)  # columns untouched without track_columns


def test_nearest_two_against_a_sort():
    """Per query the nearest target (ties: lower target) and the two smallest distances, from pairs in query
    order; queries without pairs untouched."""
    rng = np.random.default_rng(7)
    q = np.sort(rng.choice(np.r_[0:5, 6:40], 400))  # query 5 has no pair
    t = np.concatenate([np.sort(rng.choice(1000, np.count_nonzero(q == r), replace=False)) for r in np.unique(q)])
    d = rng.integers(0, 6, len(q)).astype(np.float64)  # ties
    n = 40
    best, d1, d2, present = np.full(n, -7), np.full(n, -1.0), np.full(n, -1.0), np.zeros(n, bool)
    kern.nearest_two(q, t, d, best, d1, d2, present)
    assert not present[5] and best[5] == -7 and d1[5] == -1.0
    for r in np.unique(q):
        sel = q == r
        order = np.lexsort((t[sel], d[sel]))
        assert present[r] and best[r] == t[sel][order[0]] and d1[r] == d[sel][order[0]]
        assert d2[r] == (d[sel][order[1]] if sel.sum() > 1 else np.inf)
