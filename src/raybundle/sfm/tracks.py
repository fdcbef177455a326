"""Feature tracks: chains of keypoints that the verified pairwise matches link across images.

The matches form a graph on all keypoints; its connected components (union–find, here by
``scipy.sparse.csgraph.connected_components``) are the tracks (Snavely, Seitz & Szeliski, "Photo Tourism",
SIGGRAPH 2006, §4.1). A component that holds two keypoints of one image is inconsistent — one 3D point cannot
project to two places in one photograph. Like Bundler we resolve it rather than drop the track: per image only the
keypoint with the most matches inside the component stays (ties: the lower index), the others leave the track.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from raybundle._validation import as_array


@dataclass(frozen=True, eq=False)
class Tracks:
    """Tracks over I images, in compressed form.

    offsets (I + 1,): image i's keypoints are global keypoints offsets[i] .. offsets[i + 1] − 1.
    track_of (K,) int: the track of every global keypoint, −1 for none.
    starts (T + 1,), images (M,), keypoints (M,): track t's members are images[starts[t]:starts[t + 1]] with
    their keypoint indices, sorted by image. num_conflicts: keypoints removed to keep one keypoint per image.
    """

    offsets: np.ndarray
    track_of: np.ndarray
    starts: np.ndarray
    images: np.ndarray
    keypoints: np.ndarray
    num_conflicts: int

    @property
    def num_tracks(self) -> int:
        return int(self.starts.shape[0] - 1)

    @property
    def lengths(self) -> np.ndarray:
        """(T,) int: images per track."""
        return np.diff(self.starts)

    def of_image(self, image: int) -> np.ndarray:
        """(N_i,) int: the track of each keypoint of ``image``, −1 for none."""
        if not 0 <= image < self.offsets.shape[0] - 1:
            raise IndexError(f"image {image} out of range [0, {self.offsets.shape[0] - 1})")
        return self.track_of[self.offsets[image]:self.offsets[image + 1]]

    def members(self, track: int) -> tuple[np.ndarray, np.ndarray]:
        """(images (L,), keypoints (L,)) of ``track``."""
        if not 0 <= track < self.num_tracks:
            raise IndexError(f"track {track} out of range [0, {self.num_tracks})")
        s, e = self.starts[track], self.starts[track + 1]
        return self.images[s:e], self.keypoints[s:e]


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
    for (i, j), m in matches.items():
        if not (0 <= i < len(counts) and 0 <= j < len(counts)) or i == j:
            raise ValueError(f"matches has pair {(i, j)}: images must be distinct and in [0, {len(counts)})")
        m = as_array(f"matches[{(i, j)}]", m, (None, 2), dtype=np.int64)
        for side, img in ((0, i), (1, j)):
            if m.size and (m[:, side].min() < 0 or m[:, side].max() >= counts[img]):
                raise ValueError(f"matches[{(i, j)}] has a keypoint index outside image {img}'s {counts[img]}")
        sources.append(offsets[i] + m[:, 0])
        targets.append(offsets[j] + m[:, 1])
    src, dst = np.concatenate(sources), np.concatenate(targets)
    graph = coo_matrix((np.ones(src.size, dtype=np.int8), (src, dst)), shape=(total, total)).tocsr()
    _, component = connected_components(graph, directed=False)
    degree = np.bincount(src, minlength=total) + np.bincount(dst, minlength=total)
    matched = degree > 0

    # One keypoint per (component, image): the most-matched one wins.
    node = np.flatnonzero(matched)
    order = np.lexsort((node, -degree[node], image_of[node], component[node]))
    node = node[order]
    comp, img = component[node], image_of[node]
    first = np.ones(node.size, dtype=bool)
    first[1:] = (comp[1:] != comp[:-1]) | (img[1:] != img[:-1])
    num_conflicts = int(np.count_nonzero(~first))
    node, comp = node[first], comp[first]
    # Components left with a single image are no track.
    if node.size:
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
