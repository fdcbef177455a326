"""Feature tracks: chains of keypoints that the verified pairwise matches link across images.

The matches are joined by union–find (Snavely, Seitz & Szeliski, "Photo Tourism", SIGGRAPH 2006, §4.1), pairs with
the most matches first. A union that would put two keypoints of one image into one track is refused: one 3D point
cannot project to two places in one photograph, and a single wrong match would otherwise chain unrelated tracks
into a giant inconsistent one (the consistency check of track builders such as OpenMVG's and Theia's). Each
refused union is counted as a conflict.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from raybundle._validation import as_array
from raybundle.scene.tracks import Tracks
from raybundle.sfm._union_find import UnionFind


def build_tracks(num_keypoints, matches: Mapping[tuple[int, int], np.ndarray]) -> Tracks:
    """Tracks from pairwise matches.

    num_keypoints (I,) int: keypoints per image. matches: {(i, j): (K, 2) int} keypoint index pairs between
    images i ≠ j (row k links keypoint matches[k, 0] of i with matches[k, 1] of j). Raises ValueError for an
    image or keypoint index out of range or a pair of an image with itself.
    """
    counts = as_array("num_keypoints", num_keypoints, (None,), dtype=np.int64)
    if np.any(counts < 0):
        raise ValueError("num_keypoints must be non-negative")
    offsets = np.concatenate([[0], np.cumsum(counts)])
    total = int(offsets[-1])
    image_of = np.repeat(np.arange(len(counts)), counts)
    sources, targets = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    # The pairs with most matches (the most reliable) are joined first.
    for (i, j), m in sorted(matches.items(), key=lambda item: -len(item[1])):
        if not (0 <= i < len(counts) and 0 <= j < len(counts)) or i == j:
            raise ValueError(f"matches has pair {(i, j)}: images must be distinct and in [0, {len(counts)})")
        m = as_array(f"matches[{(i, j)}]", m, (None, 2), dtype=np.int64)
        for side, img in ((0, i), (1, j)):
            if m.size and (m[:, side].min() < 0 or m[:, side].max() >= counts[img]):
                raise ValueError(f"matches[{(i, j)}] has a keypoint index outside image {img}'s {counts[img]}")
        sources.append(offsets[i] + m[:, 0])
        targets.append(offsets[j] + m[:, 1])
    src, dst = np.concatenate(sources), np.concatenate(targets)
    parent, num_conflicts = _consistent_union_find(src, dst, image_of, total)
    root = _roots(parent)
    matched = np.zeros(total, dtype=bool)
    matched[src] = True
    matched[dst] = True
    node = np.flatnonzero(matched)
    comp = root[node]
    order = np.lexsort((image_of[node], comp))
    node, comp = node[order], comp[order]
    if node.size:  # components of a single keypoint (all their unions refused) are no track
        change = np.flatnonzero(np.concatenate([[True], comp[1:] != comp[:-1], [True]]))
        size = np.diff(change)
        keep = np.repeat(size >= 2, size)
        node, comp = node[keep], comp[keep]
    _, track_index = np.unique(comp, return_inverse=True)
    track_of = np.full(total, -1, dtype=np.int64)
    track_of[node] = track_index
    starts = np.flatnonzero(np.concatenate([[True], comp[1:] != comp[:-1]])) if node.size else np.zeros(0, np.int64)
    starts = np.concatenate([starts, [node.size]]).astype(np.int64)
    images = image_of[node]
    return Tracks(offsets, track_of, starts, images, node - offsets[images], num_conflicts)


def _consistent_union_find(src: np.ndarray, dst: np.ndarray, image_of: np.ndarray, total: int):
    """Union–find over the edges (src, dst) in order, refusing unions whose components share an image.

    Returns (parent (K,), number of refused unions). Components keep the set of their images, merged smaller
    into larger, so the cost is O(E·α + K·log K).
    """
    sets = UnionFind(total)
    parent, find = sets.parent, sets.find
    images: dict[int, set[int]] = {}
    refused = 0
    for a, b in zip(src.tolist(), dst.tolist(), strict=True):
        ra, rb = find(a), find(b)
        if ra == rb:
            continue
        ia = images.get(ra) or {int(image_of[ra])}
        ib = images.get(rb) or {int(image_of[rb])}
        if not ia.isdisjoint(ib):
            refused += 1
            continue
        if len(ia) < len(ib):
            ra, rb, ia, ib = rb, ra, ib, ia
        parent[rb] = ra
        ia |= ib
        images[ra] = ia
        images.pop(rb, None)
    return np.asarray(parent, dtype=np.int64), refused


def _roots(parent: np.ndarray) -> np.ndarray:
    """The root of every node, by pointer jumping (vectorised)."""
    root = parent.copy()
    while True:
        nxt = root[root]
        if np.array_equal(nxt, root):
            return root
        root = nxt
