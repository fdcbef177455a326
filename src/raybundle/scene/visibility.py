"""Which images see each point of a cloud, stored compressed by rows (CSR): the dense stage's ``fused.ply.vis``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array

__all__ = ["PointVisibility"]


@dataclass(eq=False)
class PointVisibility:
    """The images that see each of N points.

    offsets (N + 1,) int64: point i is seen by ``image_indices[offsets[i]:offsets[i + 1]]``; offsets[0] = 0,
        non-decreasing.
    image_indices (K,) int64: non-negative indices of images (into the caller's list of cameras).
    Raises ValueError for bad shapes, decreasing offsets or negative indices.
    """

    offsets: np.ndarray
    image_indices: np.ndarray

    def __post_init__(self) -> None:
        self.offsets = as_array("offsets", self.offsets, (None,), dtype=np.int64)
        self.image_indices = as_array("image_indices", self.image_indices, (None,), dtype=np.int64)
        if len(self.offsets) == 0 or self.offsets[0] != 0 or np.any(np.diff(self.offsets) < 0):
            raise ValueError("offsets must start at 0 and never decrease")
        if self.offsets[-1] != len(self.image_indices):
            raise ValueError(
                f"offsets end at {int(self.offsets[-1])}, but there are {len(self.image_indices)} image indices"
            )
        if self.image_indices.size and self.image_indices.min() < 0:
            raise ValueError("image indices must be non-negative")

    @classmethod
    def from_lists(cls, lists: Sequence[Sequence[int]]) -> PointVisibility:
        """From one list of image indices per point."""
        counts = np.array([len(x) for x in lists], dtype=np.int64)
        flat = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists]) if len(lists) else np.zeros(0, np.int64)
        return cls(np.concatenate([[0], np.cumsum(counts)]), flat)

    def __len__(self) -> int:
        return int(len(self.offsets) - 1)

    def counts(self) -> np.ndarray:
        """(N,) how many images see each point."""
        return np.diff(self.offsets)

    def point_of_entry(self) -> np.ndarray:
        """(K,) the point that each entry of ``image_indices`` belongs to."""
        return np.repeat(np.arange(len(self), dtype=np.int64), self.counts())

    def __getitem__(self, i: int) -> np.ndarray:
        return self.image_indices[self.offsets[i] : self.offsets[i + 1]]
