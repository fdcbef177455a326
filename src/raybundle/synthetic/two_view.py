"""Seeded synthetic two-view scenes with ground truth, for the tests and benchmarks of the two-view estimators.

Camera 1 sits at the origin. Camera 2 (cam2_from_cam1 = R, t) is either given (``pose``; ``look_at`` builds the
rotation of a camera aimed at a point) or drawn: rotated by a random angle in [2°, ``max_angle_deg``] about a
uniformly random axis, with its centre at distance ``baseline`` in a uniformly random direction. Points are
back-projected from pixels uniform over camera 1's image (``margin`` px inside its border), at depths uniform in
[4, 10] (or on the tilted plane z = 7 + 0.3·x − 0.2·y for planar scenes), and kept where camera 2 sees them at a
depth above 0.5 — and, with ``in_image2``, inside its image as well (else image-2 pixels may fall outside the frame:
the algebra does not care). Gaussian noise is added to the pixels of both images, then a share of the
correspondences can be replaced by outliers whose image-2 pixel is uniform over image 2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle.geometry.rotation import rotvec_to_matrix, skew

__all__ = ["DEFAULT_K", "TwoViewScene", "look_at", "make_two_view_scene"]

DEFAULT_K = np.array([[800.0, 0.0, 319.5], [0.0, 800.0, 239.5], [0.0, 0.0, 1.0]])
# Batches of points without one that camera 2 sees after which the scene is declared impossible.
_MAX_EMPTY_BATCHES = 100


def _project(K: np.ndarray, X: np.ndarray) -> np.ndarray:
    x = X @ K.T
    return x[:, :2] / x[:, 2:]


def _normalized(K: np.ndarray, x: np.ndarray) -> np.ndarray:
    y = np.hstack([x, np.ones((len(x), 1))]) @ np.linalg.inv(K).T
    return y[:, :2] / y[:, 2:]


@dataclass
class TwoViewScene:
    """Two views of N points: x2 = R·x1 + t (cam2_from_cam1), ‖t‖ = baseline.

    points (N, 3) in the camera-1 frame; x1, x2 (N, 2) pixels (with the noise and the outliers); K1, K2 (3, 3);
    inlier (N,) bool: False where x2 was replaced by an outlier. E, F: the true essential and fundamental
    matrices; y1, y2 (N, 2): the pixels in normalised camera coordinates; direction (3,): t / ‖t‖.
    """

    R: np.ndarray
    t: np.ndarray
    points: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    K1: np.ndarray
    K2: np.ndarray
    inlier: np.ndarray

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

    @property
    def direction(self) -> np.ndarray:
        return self.t / np.linalg.norm(self.t)


def look_at(centre, target, roll: float = 0.0) -> np.ndarray:
    """Rotation cam_from_world (3, 3) of a camera at ``centre`` (3,) whose optical axis (+z) passes through
    ``target`` (3,), with +x horizontal (perpendicular to the world's y axis, which points down), then rolled by
    ``roll`` radians about the optical axis."""
    centre, target = np.asarray(centre, dtype=np.float64), np.asarray(target, dtype=np.float64)
    z = target - centre
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    return rotvec_to_matrix(np.array([0.0, 0.0, roll])) @ np.vstack([x, np.cross(z, x), z])


def make_two_view_scene(rng: np.random.Generator, n: int = 100, max_angle_deg: float = 30.0, baseline: float = 1.0,
                        K1: np.ndarray = DEFAULT_K, K2: np.ndarray = DEFAULT_K, noise: float = 0.0,
                        planar: bool = False, image_size: tuple[int, int] = (640, 480), *,
                        pose: tuple[np.ndarray, np.ndarray] | None = None, in_image2: bool = False,
                        margin: float = 0.0, outlier_ratio: float = 0.0) -> TwoViewScene:
    """A seeded scene (see the module docstring): n points, Gaussian pixel noise of ``noise`` px per coordinate in
    both images, round(outlier_ratio·n) outliers.

    pose: cam2_from_cam1 (R (3, 3), t (3,)) instead of a drawn one (``max_angle_deg`` and ``baseline`` are then
    unused). in_image2: keep only points whose noise-free image-2 pixel lies ``margin`` px inside image 2. Raises
    ValueError when camera 2 sees none of the points of a hundred batches in a row.
    """
    width, height = image_size
    if pose is None:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = rotvec_to_matrix(np.radians(rng.uniform(2.0, max_angle_deg)) * axis)
        c2 = rng.normal(size=3)
        c2 *= baseline / np.linalg.norm(c2)
        t = -R @ c2
    else:
        R, t = np.asarray(pose[0], dtype=np.float64), np.asarray(pose[1], dtype=np.float64)
    lo, hi = np.array([margin, margin]), np.array([width - 1.0 - margin, height - 1.0 - margin])
    kept, empty = [np.zeros((0, 3))], 0
    while sum(len(k) for k in kept) < n:
        uv = rng.uniform(lo, hi, size=(4 * n, 2))
        rays = np.hstack([uv, np.ones((4 * n, 1))]) @ np.linalg.inv(K1).T
        if planar:
            depth = 7.0 / (1.0 - 0.3 * rays[:, 0] + 0.2 * rays[:, 1])
        else:
            depth = rng.uniform(4.0, 10.0, size=4 * n)
        X = depth[:, None] * rays
        X2 = X @ R.T + t
        seen = (X2[:, 2] > 0.5) & (depth > 0)
        if in_image2:
            uv2 = _project(K2, X2[seen])
            seen[seen] = np.all((uv2 >= lo) & (uv2 <= hi), axis=1)
        kept.append(X[seen])
        empty = 0 if seen.any() else empty + 1
        if empty >= _MAX_EMPTY_BATCHES:
            raise ValueError(f"camera 2 sees none of {_MAX_EMPTY_BATCHES} batches of {4 * n} points")
    X = np.vstack(kept)[:n]
    x1 = _project(K1, X) + noise * rng.normal(size=(n, 2))
    x2 = _project(K2, X @ R.T + t) + noise * rng.normal(size=(n, 2))
    inlier = np.ones(n, dtype=bool)
    if outlier_ratio > 0:
        bad = rng.choice(n, size=round(outlier_ratio * n), replace=False)
        inlier[bad] = False
        x2[bad] = rng.uniform([0.0, 0.0], [width - 1.0, height - 1.0], size=(len(bad), 2))
    return TwoViewScene(R, t, X, x1, x2, K1, K2, inlier)
