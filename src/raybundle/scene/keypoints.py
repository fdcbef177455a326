"""The features of one image: keypoint positions, scales, orientations and SIFT descriptors."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array

__all__ = ["Keypoints"]


@dataclass(eq=False)
class Keypoints:
    """The features of one image.

    xy (N, 2) float64: keypoint positions in pixels, OpenCV's convention (centre of the top-left pixel at (0, 0)).
    scale (N,) float64: the keypoint's Gaussian scale σ in pixels (OpenCV's ``KeyPoint.size`` / 2).
    orientation (N,) float64: the dominant gradient direction in radians, in [0, 2π), measured from the +x axis
        towards +y (image y points down); 0 for upright features.
    descriptors (N, 128) float32: unit-L2-norm SIFT, or RootSIFT (see ``FeatureOptions.root_sift``).
    Rows are sorted by decreasing detector response.
    """

    xy: np.ndarray
    scale: np.ndarray
    orientation: np.ndarray
    descriptors: np.ndarray

    def __post_init__(self) -> None:
        self.xy = as_array("xy", self.xy, (None, 2))
        n = len(self.xy)
        self.scale = as_array("scale", self.scale, (n,))
        self.orientation = as_array("orientation", self.orientation, (n,))
        self.descriptors = as_array("descriptors", self.descriptors, (n, 128), dtype=np.float32)

    def __len__(self) -> int:
        return int(self.xy.shape[0])

    @classmethod
    def empty(cls) -> Keypoints:
        return cls(np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros((0, 128), np.float32))
