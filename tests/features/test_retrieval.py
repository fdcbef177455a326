"""Tests for raybundle.features.retrieval: the k-means codebook, VLAD and the retrieval pairs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.cluster.vq import kmeans2
from scipy.optimize import linear_sum_assignment

from raybundle.features.pairs import sequential_pairs
from raybundle.features.retrieval import (
    RetrievalOptions,
    retrieval_pairs,
    retrieval_sequential_pairs,
    similar_images,
    train_codebook,
    vlad_descriptors,
)


def _unit(x: np.ndarray) -> np.ndarray:
    return (x / np.linalg.norm(x, axis=1, keepdims=True)).astype(np.float32)


def _centre_error(found: np.ndarray, truth: np.ndarray) -> float:
    """Largest distance between matched centres, after the best one-to-one matching."""
    cost = np.linalg.norm(found[:, None, :] - truth[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].max())


def test_codebook_finds_the_clusters_as_scipy_does():
    rng = np.random.default_rng(3)
    centres = _unit(rng.normal(size=(8, 128)))
    images = [_unit(centres[rng.integers(8, size=400)] + 0.02 * rng.normal(size=(400, 128))) for _ in range(5)]
    words = train_codebook(images, RetrievalOptions(num_words=8, training_sample=2000))
    assert words.shape == (8, 128) and words.dtype == np.float32
    assert _centre_error(words, centres) < 0.05
    theirs, _ = kmeans2(np.concatenate(images).astype(np.float64), 8, minit="++", seed=1)
    assert _centre_error(words, theirs) < 0.05
    again = train_codebook(images, RetrievalOptions(num_words=8, training_sample=2000))
    assert np.array_equal(words, again)  # deterministic for a seed


def _scenes(num_scenes=6, per_scene=3, seed=0):
    """Images that see one of several scenes: each a random subset of its scene's descriptors plus noise."""
    rng = np.random.default_rng(seed)
    vocab = _unit(rng.normal(size=(40, 128)))
    images, labels = [], []
    for s in range(num_scenes):
        # Each scene: descriptors near a scene-specific mixture of the vocabulary's words.
        scene = _unit(vocab[rng.choice(40, size=300, p=rng.dirichlet(0.3 * np.ones(40)))]
                      + 0.05 * rng.normal(size=(300, 128)))
        for _ in range(per_scene):
            keep = rng.choice(300, size=200, replace=False)
            images.append(_unit(scene[keep] + 0.02 * rng.normal(size=(200, 128))))
            labels.append(s)
    return images, np.array(labels)


def test_vlad_rows_are_unit_and_similar_images_are_the_same_scene():
    images, labels = _scenes()
    words = train_codebook(images, RetrievalOptions(num_words=16))
    v = vlad_descriptors(images, words)
    assert v.shape == (len(images), 16 * 128)
    assert np.linalg.norm(v, axis=1) == pytest.approx(1.0, abs=1e-5)
    for depth in (0, 1):
        nb = similar_images(v, 2, expansion_depth=depth)
        assert nb.shape == (len(images), 2)
        assert np.all(labels[nb] == labels[:, None])  # each image's two neighbours are its scene-mates
        assert not np.any(nb == np.arange(len(images))[:, None])


def test_retrieval_pairs_are_the_same_scene_pairs():
    images, labels = _scenes()
    pairs = retrieval_pairs(images, RetrievalOptions(num_neighbors=2, num_words=16))
    expected = {(i, j) for i in range(len(images)) for j in range(i + 1, len(images)) if labels[i] == labels[j]}
    assert {tuple(p) for p in pairs.tolist()} == expected
    assert pairs.dtype == np.int64 and np.all(pairs[:, 0] < pairs[:, 1])


def test_retrieval_sequential_adds_the_sequence():
    images, _ = _scenes()
    pairs = retrieval_sequential_pairs(images, 1, RetrievalOptions(num_neighbors=2, num_words=16))
    found = {tuple(p) for p in pairs.tolist()}
    assert {tuple(p) for p in sequential_pairs(len(images), 1).tolist()} <= found
    assert {tuple(p) for p in retrieval_pairs(images, RetrievalOptions(num_neighbors=2, num_words=16))} <= found
    assert len(np.unique(pairs, axis=0)) == len(pairs)


def test_small_sets_and_bad_options():
    one = [np.eye(128, dtype=np.float32)[:5]]
    assert retrieval_pairs(one).shape == (0, 2)
    two = [*one, np.eye(128, dtype=np.float32)[3:9]]
    assert retrieval_pairs(two).tolist() == [[0, 1]]
    for bad in ({"num_neighbors": 0}, {"num_words": 1.5}, {"expansion_depth": -1}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            RetrievalOptions(**bad).check()
    with pytest.raises(ValueError, match="no descriptors"):
        train_codebook([np.zeros((0, 128), np.float32)])


@pytest.mark.extended
def test_retrieval_keeps_the_verified_pairs_of_a_real_ring(test_data):
    """templeSparseRing (16 photos around an object): K = 6 of 15 keeps ≥ 95 % of exhaustive's verified pairs."""
    from raybundle.features.extract import extract_features
    from raybundle.features.pairs import exhaustive_pairs
    from raybundle.features.verify import match_images

    paths = sorted(str(p) for p in (test_data / "middlebury_templeSparseRing").glob("*.png"))
    features = extract_features(paths, num_workers=2)
    cameras = [im.camera_prior(1.2) for im in features.images]
    exhaustive = match_images(features, exhaustive_pairs(len(paths)), cameras=cameras, num_threads=2)
    pairs = retrieval_pairs([im.keypoints.descriptors for im in features.images],
                            RetrievalOptions(num_neighbors=6))
    assert len(pairs) < len(exhaustive_pairs(len(paths)))
    kept = set(exhaustive.pairs) & {tuple(p) for p in pairs.tolist()}
    assert len(kept) >= 0.95 * len(exhaustive.pairs)
