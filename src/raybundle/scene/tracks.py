"""Feature tracks: the keypoints of several images that see one scene point, in compressed form.

``raybundle.sfm.tracks.build_tracks`` builds them from the verified pairwise matches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Tracks"]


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
