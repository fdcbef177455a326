"""Seeded synthetic two-view scenes with ground truth, for the tests and benchmarks of the two-view estimators.

Camera 1 sits at the origin; camera 2 is rotated by a random angle up to ``max_angle_deg`` about a random axis
and has its centre at distance ``baseline``. Points are back-projected from pixels uniform over camera 1's image,
at depths uniform in [4, 10] (or on the tilted plane z = 7 + 0.3·x − 0.2·y for planar scenes), and kept where
camera 2 sees them at a depth above 0.5. Image-2 pixels may fall outside the frame: the algebra does not care.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle.geometry.rotation import rotvec_to_matrix, skew

DEFAULT_K = np.array([[800.0, 0.0, 319.5], [0.0, 800.0, 239.5], [0.0, 0.0, 1.0]])


def _project(K: np.ndarray, X: np.ndarray) -> np.ndarray:
    x = X @ K.T
    return x[:, :2] / x[:, 2:]


def _normalized(K: np.ndarray, x: np.ndarray) -> np.ndarray:
    y = np.hstack([x, np.ones((len(x), 1))]) @ np.linalg.inv(K).T
    return y[:, :2] / y[:, 2:]


@dataclass
class TwoViewScene:
    """Two views of N points: x2 = R·x1 + t (cam2_from_cam1), ‖t‖ = baseline.

    points (N, 3) in the camera-1 frame; x1, x2 (N, 2) pixels (with the noise); K1, K2 (3, 3). E, F: the true
    essential and fundamental matrices; y1, y2 (N, 2): the pixels in normalised camera coordinates.
    """

    R: np.ndarray
    t: np.ndarray
    points: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    K1: np.ndarray
    K2: np.ndarray

    @property
    def E(self) -> np.ndarray:
        return skew(self.t) @ self.R

    @property
    def F(self) -> np.ndarray:
        return np.linalg.inv(self.K2).T @ self.E @ np.linalg.inv(self.K1)

    @property
    def y1(self) -> np.ndarray:
        return _normalized(self.K1, self.x1)

    @property
    def y2(self) -> np.ndarray:
        return _normalized(self.K2, self.x2)


def make_two_view_scene(rng: np.random.Generator, n: int = 100, max_angle_deg: float = 30.0, baseline: float = 1.0,
                        K1: np.ndarray = DEFAULT_K, K2: np.ndarray = DEFAULT_K, noise: float = 0.0,
                        planar: bool = False, image_size: tuple[int, int] = (640, 480)) -> TwoViewScene:
    """A seeded scene (see the module docstring): n points, Gaussian pixel noise of ``noise`` px per coordinate in
    both images."""
    width, height = image_size
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R = rotvec_to_matrix(np.radians(rng.uniform(2.0, max_angle_deg)) * axis)
    c2 = rng.normal(size=3)
    c2 *= baseline / np.linalg.norm(c2)
    t = -R @ c2
    kept = np.zeros((0, 3))
    while len(kept) < n:
        uv = rng.uniform([0.0, 0.0], [width - 1.0, height - 1.0], size=(4 * n, 2))
        rays = np.hstack([uv, np.ones((4 * n, 1))]) @ np.linalg.inv(K1).T
        if planar:
            depth = 7.0 / (1.0 - 0.3 * rays[:, 0] + 0.2 * rays[:, 1])
        else:
            depth = rng.uniform(4.0, 10.0, size=4 * n)
        X = depth[:, None] * rays
        kept = np.vstack([kept, X[(X @ R.T + t)[:, 2] > 0.5]])
    X = kept[:n]
    x1 = _project(K1, X) + noise * rng.normal(size=(n, 2))
    x2 = _project(K2, X @ R.T + t) + noise * rng.normal(size=(n, 2))
    return TwoViewScene(R, t, X, x1, x2, K1, K2)
