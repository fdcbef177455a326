"""Retrieval pairs: match each image with the images that look most like it, not with every image.

Each image gets one global descriptor, VLAD (Jégou et al., "Aggregating local descriptors into a compact image
representation", CVPR 2010) over the RootSIFT descriptors the pipeline already has: a k-means codebook of
``num_words`` visual words is trained on a sample of the collection's own descriptors; each descriptor adds its
residual to its nearest word; each word's residual sum is L2-normalised (intra-normalisation, Arandjelović &
Zisserman, "All about VLAD", CVPR 2013), the whole is signed-square-rooted and L2-normalised. Similarity is the
dot product. Each image's ``num_neighbors`` most similar images are then re-ranked by average query expansion
(Chum et al., "Total recall", ICCV 2007): the query becomes the normalised mean of itself and its top
``expansion_depth`` results, and is asked again. The pairs are the union of every image's neighbours, i < j.

Cost: training is a few Lloyd iterations on at most ``training_sample`` descriptors; describing an image is one
(N, 128) × (128, W) product; the similarity is (I, D) × (D, I), which stays small up to tens of thousands of images
(for 100k images it would be done in blocks of rows, see docs/SCALING.md). The descriptors of one image at a
time are needed, so ``vlad_descriptors`` takes any iterable of arrays (e.g. read one by one from the workspace).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from raybundle._validation import is_int as _is_int

__all__ = [
    "RetrievalOptions",
    "retrieval_pairs",
    "retrieval_sequential_pairs",
    "similar_images",
    "train_codebook",
    "vlad_descriptors",
]

# Rows of descriptors per product in the nearest-word assignment (bounds the (rows, W) distance block).
_ASSIGN_BLOCK = 65536


@dataclass(frozen=True)
class RetrievalOptions:
    """How retrieval chooses pairs.

    num_neighbors: K, the most similar images each image is matched with (20). num_words: visual words of the
    codebook (64; the VLAD descriptor has 128 × this many dimensions). training_sample: descriptors sampled from
    the whole collection to train the codebook (20 000). kmeans_iterations: Lloyd iterations (20).
    expansion_depth: results averaged into the query for the second search (average query expansion; 0: none;
    default 3). seed: of the training sample and the k-means++ start.
    """

    num_neighbors: int = 20
    num_words: int = 64
    training_sample: int = 20_000
    kmeans_iterations: int = 20
    expansion_depth: int = 3
    seed: int = 0

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        for name, lower in (("num_neighbors", 1), ("num_words", 1), ("training_sample", 1),
                            ("kmeans_iterations", 1), ("expansion_depth", 0), ("seed", 0)):
            value = getattr(self, name)
            if not (_is_int(value) and value >= lower):
                raise ValueError(f"{name} must be an integer >= {lower}, got {value!r}")


def _nearest_words(x: np.ndarray, words: np.ndarray, words_sq: np.ndarray) -> np.ndarray:
    """Index of the nearest word (W, 128) of each row of x (N, 128) float32, by blocks of rows."""
    out = np.empty(len(x), dtype=np.int64)
    for s in range(0, len(x), _ASSIGN_BLOCK):
        block = x[s:s + _ASSIGN_BLOCK]
        # ‖x − w‖² = ‖x‖² + ‖w‖² − 2 x·w; ‖x‖² is the same for every word of a row.
        out[s:s + len(block)] = np.argmin(words_sq[None, :] - 2.0 * (block @ words.T), axis=1)
    return out


def _word_sums(label: np.ndarray, x: np.ndarray, num_words: int) -> np.ndarray:
    """Σ of the rows of x (N, 128) per word label (N,) -> (W, 128), x's dtype (a sparse product: ``np.add.at`` is
    tens of times slower)."""
    from scipy.sparse import csr_matrix

    onehot = csr_matrix((np.ones(len(label), x.dtype), (label, np.arange(len(label)))), shape=(num_words, len(label)))
    return np.asarray(onehot @ x)


def train_codebook(descriptors: Sequence[np.ndarray], options: RetrievalOptions | None = None) -> np.ndarray:
    """A k-means codebook of the collection's descriptors: per-image arrays (N_i, 128) -> words (W, 128) float32.

    The same number of descriptors is sampled from each image (so that no image dominates), in total at most
    ``options.training_sample``; k-means++ start, then ``kmeans_iterations`` Lloyd iterations; an empty word is
    moved to the sample farthest from its word. Fewer samples than words gives fewer words. Deterministic for a
    seed. Raises ValueError when there are no descriptors.
    """
    opts = options or RetrievalOptions()
    opts.check()
    rng = np.random.default_rng(opts.seed)
    nonempty = [d for d in descriptors if len(d)]
    if not nonempty:
        raise ValueError("no descriptors to train a codebook on")
    per_image = max(1, opts.training_sample // len(nonempty))
    sample = np.concatenate([np.asarray(d, np.float32)[rng.choice(len(d), min(per_image, len(d)), replace=False)]
                             for d in nonempty])
    k = min(opts.num_words, len(sample))
    # k-means++ (Arthur & Vassilvitskii 2007): each next word drawn with probability ∝ squared distance.
    words = np.empty((k, sample.shape[1]), np.float32)
    words[0] = sample[rng.integers(len(sample))]
    sample_sq = np.einsum("ij,ij->i", sample, sample)
    d2 = np.maximum(sample_sq - 2.0 * sample @ words[0] + words[0] @ words[0], 0.0)
    for w in range(1, k):
        total = float(d2.sum())
        pick = rng.choice(len(sample), p=d2 / total) if total > 0 else rng.integers(len(sample))
        words[w] = sample[pick]
        d2 = np.minimum(d2, np.maximum(sample_sq - 2.0 * sample @ words[w] + words[w] @ words[w], 0.0))
    for _ in range(opts.kmeans_iterations):
        label = _nearest_words(sample, words, np.einsum("ij,ij->i", words, words))
        counts = np.bincount(label, minlength=k)
        sums = _word_sums(label, sample, k)
        new = words.copy()
        filled = counts > 0
        new[filled] = (sums[filled] / counts[filled, None]).astype(np.float32)
        if not filled.all():  # an empty word restarts at the sample worst served by its word
            err = np.einsum("ij,ij->i", sample - words[label], sample - words[label])
            for w, s in zip(np.flatnonzero(~filled), np.argsort(-err), strict=False):
                new[w] = sample[s]
        if np.array_equal(new, words):
            break
        words = new
    return words


def vlad_descriptors(descriptors: Iterable[np.ndarray], words: np.ndarray) -> np.ndarray:
    """Intra-normalised, signed-square-rooted, L2-normalised VLAD of each image: iterable of (N_i, 128) arrays and
    the codebook (W, 128) -> (I, W·128) float32, unit rows (a zero row for an image without descriptors). One
    image's descriptors are used at a time."""
    words = np.asarray(words, np.float32)
    words_sq = np.einsum("ij,ij->i", words, words)
    rows = []
    for d in descriptors:
        d = np.asarray(d, np.float32)
        v = np.zeros_like(words)
        if len(d):
            label = _nearest_words(d, words, words_sq)
            v = _word_sums(label, d, len(words))
            v -= np.bincount(label, minlength=len(words))[:, None].astype(np.float32) * words
            norms = np.linalg.norm(v, axis=1, keepdims=True)
            v = np.divide(v, norms, out=np.zeros_like(v), where=norms > 0)
        v = np.sign(v) * np.sqrt(np.abs(v))
        n = np.linalg.norm(v)
        rows.append((v / n if n > 0 else v).ravel())
    return np.stack(rows) if rows else np.zeros((0, words.size), np.float32)


def similar_images(vlad: np.ndarray, num_neighbors: int, expansion_depth: int = 3) -> np.ndarray:
    """The ``num_neighbors`` most similar other images of each image, most similar first: vlad (I, D) unit rows ->
    (I, min(K, I − 1)) int64. With expansion_depth > 0 the second search uses average query expansion (the query
    and its top ``expansion_depth`` first results, averaged and normalised)."""
    vlad = np.asarray(vlad, np.float32)
    n = len(vlad)
    k = min(int(num_neighbors), max(n - 1, 0))
    if k == 0:
        return np.zeros((n, 0), np.int64)
    sim = vlad @ vlad.T
    np.fill_diagonal(sim, -np.inf)
    if expansion_depth > 0:
        depth = min(int(expansion_depth), n - 1)
        top = np.argsort(-sim, axis=1, kind="stable")[:, :depth]
        query = vlad + vlad[top].sum(axis=1)
        query /= np.maximum(np.linalg.norm(query, axis=1, keepdims=True), 1e-12)
        sim = query @ vlad.T
        np.fill_diagonal(sim, -np.inf)
    return np.argsort(-sim, axis=1, kind="stable")[:, :k].astype(np.int64)


def _pairs_of_neighbours(neighbours: np.ndarray) -> np.ndarray:
    """The union of (i, neighbours[i, :]) as sorted unique rows (i, j), i < j."""
    n, k = neighbours.shape
    if n == 0 or k == 0:
        return np.zeros((0, 2), np.int64)
    pairs = np.column_stack([np.repeat(np.arange(n), k), neighbours.ravel()])
    return np.unique(np.sort(pairs, axis=1), axis=0).astype(np.int64)


def retrieval_pairs(descriptors: Sequence[np.ndarray], options: RetrievalOptions | None = None) -> np.ndarray:
    """Pairs of each image with its ``options.num_neighbors`` most similar images (VLAD with query expansion):
    per-image descriptors (N_i, 128) -> (P, 2) int64 rows (i, j), i < j, sorted; P ≤ I·K. Two images give their
    one pair; fewer give none."""
    opts = options or RetrievalOptions()
    opts.check()
    if len(descriptors) < 2:
        return np.zeros((0, 2), np.int64)
    vlad = vlad_descriptors(descriptors, train_codebook(descriptors, opts))
    return _pairs_of_neighbours(similar_images(vlad, opts.num_neighbors, opts.expansion_depth))


def retrieval_sequential_pairs(descriptors: Sequence[np.ndarray], overlap: int = 10,
                               options: RetrievalOptions | None = None) -> np.ndarray:
    """For video: the sequential pairs (each image with its next ``overlap``) and the retrieval pairs, which
    close the loops that the sequence alone misses. (P, 2) int64, i < j, sorted and unique."""
    from raybundle.features.pairs import sequential_pairs

    both = np.concatenate([sequential_pairs(len(descriptors), overlap), retrieval_pairs(descriptors, options)])
    return np.unique(both, axis=0).astype(np.int64) if len(both) else np.zeros((0, 2), np.int64)
