"""Seeded synthetic match graphs with ground truth: what feature matching and two-view verification would hand a
mapper, for the global mapper's tests and benchmarks.

A ``raybundle.synthetic.bundle`` scene supplies the cameras, points and noisy observations. Each image's keypoints
are its observations; every two images that see a point share a match for it; each such pair gets the true
relative pose with its rotation perturbed by Gaussian noise, and a fraction of the pairs gets a uniformly random
rotation instead (outlier edges, as wrong two-view geometries are).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import random_rotation, rotvec_to_matrix
from raybundle.synthetic.bundle import SyntheticOptions, make_problem

__all__ = ["SyntheticMatchGraph", "keypoints_and_matches", "make_match_graph"]


@dataclass
class SyntheticMatchGraph:
    """A synthetic match graph and its truth.

    camera: the one camera every image shares; keypoints: per image (N_i, 2) pixels (noisy); matches:
    {(i, j): (K, 2) int} keypoint index pairs, i < j; relative_poses: {(i, j): (cam_j_from_cam_i, 0.0)} with
    unit baselines and noisy (or, for ``outlier_pairs``, random) rotations; true_rotations (N, 3, 3) and
    true_centers (N, 3): the cam_from_world rotations and camera centres.
    """

    camera: Camera
    keypoints: list[np.ndarray]
    matches: dict[tuple[int, int], np.ndarray]
    relative_poses: dict[tuple[int, int], tuple[Rigid3, float]]
    true_rotations: np.ndarray
    true_centers: np.ndarray
    outlier_pairs: set[tuple[int, int]]

    @property
    def num_images(self) -> int:
        return len(self.keypoints)


def make_match_graph(num_images: int = 20, points_per_image: int = 100, rotation_noise_deg: float = 0.5,
                     outlier_pair_fraction: float = 0.0, noise_px: float = 0.5, layout: str = "ring",
                     seed: int = 0) -> SyntheticMatchGraph:
    """A match graph over ``num_images`` images (PINHOLE, 1024 × 768, f = 800) seeing about
    ``points_per_image`` × ``num_images`` / 5 points in tracks of 3–15 views along a ``layout`` of
    ``raybundle.synthetic.bundle``. rotation_noise_deg: standard deviation per axis of the relative rotations'
    noise; outlier_pair_fraction: share of pairs given a random rotation; noise_px: keypoint noise. Raises
    ValueError for bad options.
    """
    if not 0.0 <= outlier_pair_fraction < 1.0:
        raise ValueError(f"outlier_pair_fraction must lie in [0, 1), got {outlier_pair_fraction}")
    if rotation_noise_deg < 0:
        raise ValueError(f"rotation_noise_deg must be >= 0, got {rotation_noise_deg}")
    options = dataclasses.replace(SyntheticOptions(), num_cameras=num_images,
                                  num_points=max(points_per_image * num_images // 5, num_images),
                                  layout=layout, camera_model="PINHOLE", shared_intrinsics=True, min_track=3,
                                  max_track=15, noise_px=noise_px, seed=seed)
    scene = make_problem(options)
    truth = scene.ground_truth
    rng = np.random.default_rng(seed + 1)
    obs = truth.observations
    # Keypoint index of each observation within its image: its rank there.
    order = np.argsort(obs.image, kind="stable")
    counts = np.bincount(obs.image, minlength=num_images)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    keypoint = np.empty(obs.image.size, dtype=np.int64)
    keypoint[order] = np.arange(order.size) - starts[obs.image[order]]
    keypoints = [obs.xy[order[starts[i]:starts[i] + counts[i]]] for i in range(num_images)]

    # Every pair of observations of one point (observations are grouped by point).
    ptr = np.concatenate([[0], np.cumsum(np.bincount(obs.point, minlength=truth.num_points))])
    lengths = np.diff(ptr)
    a_parts, b_parts = [], []
    for k in range(1, int(lengths.max(initial=1))):
        tracks = np.flatnonzero(lengths > k)
        lo = np.repeat(ptr[tracks], lengths[tracks] - k) + _ranges(lengths[tracks] - k)
        a_parts.append(lo)
        b_parts.append(lo + k)
    a = np.concatenate(a_parts) if a_parts else np.zeros(0, np.int64)
    b = np.concatenate(b_parts) if b_parts else np.zeros(0, np.int64)
    swap = obs.image[a] > obs.image[b]
    a, b = np.where(swap, b, a), np.where(swap, a, b)
    ia, ib = obs.image[a], obs.image[b]
    key = ia * num_images + ib
    order = np.argsort(key, kind="stable")
    key, a, b = key[order], a[order], b[order]
    bounds = np.flatnonzero(np.diff(key)) + 1
    matches: dict[tuple[int, int], np.ndarray] = {}
    for ka, kb in zip(np.split(a, bounds), np.split(b, bounds), strict=True):
        if ka.size:
            pair = (int(obs.image[ka[0]]), int(obs.image[kb[0]]))
            matches[pair] = np.column_stack([keypoint[ka], keypoint[kb]])

    R = rotvec_to_matrix(truth.cam_from_world[:, :3])
    t = truth.cam_from_world[:, 3:]
    centers = -np.einsum("nji,nj->ni", R, t)
    pairs = np.array(sorted(matches), dtype=np.int64).reshape(-1, 2)
    rel = R[pairs[:, 1]] @ np.swapaxes(R[pairs[:, 0]], 1, 2)
    rel = rotvec_to_matrix(rng.normal(0.0, np.radians(rotation_noise_deg), (len(pairs), 3))) @ rel
    outliers = rng.random(len(pairs)) < outlier_pair_fraction
    if outliers.any():
        rel[outliers] = random_rotation(rng, int(outliers.sum()))
    # Unit baselines: t_ji = R_j·(C_i − C_j), normalised.
    base = np.einsum("nij,nj->ni", R[pairs[:, 1]], centers[pairs[:, 0]] - centers[pairs[:, 1]])
    base /= np.maximum(np.linalg.norm(base, axis=1, keepdims=True), 1e-300)
    relative = {(int(i), int(j)): (Rigid3(rel[k], base[k]), 0.0) for k, (i, j) in enumerate(pairs.tolist())}
    outlier_pairs = {(int(i), int(j)) for i, j in pairs[outliers].tolist()}
    return SyntheticMatchGraph(truth.cameras[0], keypoints, matches, relative, R, centers, outlier_pairs)


def keypoints_and_matches(observations, num_images: int, rng: np.random.Generator | None = None,
                          min_matches: int = 15) -> tuple[list[np.ndarray], dict[tuple[int, int], np.ndarray]]:
    """What feature matching would hand the incremental mapper for a synthetic scene's ``observations``
    (``raybundle.scene.bundle_problem.Observations``): each image's keypoints (N_i, 2), its observations in a random
    order drawn from ``rng`` (kept in order without one), and {(i, j): (K, 2) keypoint index pairs} for every two
    images i < j that share at least ``min_matches`` points, in the order of the point ids."""
    keypoints, keypoint_of = [], []
    for i in range(num_images):
        rows = np.flatnonzero(observations.image == i)
        if rng is not None:
            rows = rng.permutation(rows)
        keypoints.append(observations.xy[rows])
        keypoint_of.append({int(p): k for k, p in enumerate(observations.point[rows].tolist())})
    matches = {}
    for i in range(num_images):
        for j in range(i + 1, num_images):
            common = sorted(set(keypoint_of[i]) & set(keypoint_of[j]))
            if len(common) >= min_matches:
                matches[(i, j)] = np.array([[keypoint_of[i][p], keypoint_of[j][p]] for p in common])
    return keypoints, matches


def _ranges(counts: np.ndarray) -> np.ndarray:
    """Concatenated aranges 0..c−1 for each c of counts (K,)."""
    total = int(counts.sum())
    starts = np.repeat(np.cumsum(counts) - counts, counts)
    return np.arange(total) - starts
