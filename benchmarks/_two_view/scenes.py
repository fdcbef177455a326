"""Seeded synthetic scenes (two-view and absolute pose) and the errors of an estimate against their ground truth.

Two-view scenes come from the library's generator (``raybundle.synthetic.two_view``, which the tests use too): camera
2 looks at a random point ahead of camera 1 (rolled by up to ±MAX_ROLL_DEG), every point lies inside both images
(IMAGE_MARGIN_PX), and a fraction of the correspondences are replaced by outliers. The absolute-pose scenes, which
the library's generator does not make, are drawn here.
"""

from __future__ import annotations

import math

import numpy as np

from raybundle.geometry.rotation import random_rotation
from raybundle.synthetic import two_view as synthetic_two_view
from raybundle.synthetic.two_view import look_at

from .config import (
    BASELINE,
    DEPTH_RANGE,
    FOCAL,
    HEIGHT,
    IMAGE_MARGIN_PX,
    MAX_ROLL_DEG,
    NOISE_PX,
    PNP_CENTRE_BOX,
    SEED,
    WIDTH,
)


def intrinsics() -> np.ndarray:
    return np.array([[FOCAL, 0.0, WIDTH / 2.0], [0.0, FOCAL, HEIGHT / 2.0], [0.0, 0.0, 1.0]])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def rotation_error_deg(R_est: np.ndarray, R_gt: np.ndarray) -> float:
    """Angle of R_estᵀ·R_gt in degrees."""
    c = (np.trace(R_est.T @ R_gt) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def direction_error_deg(t_est: np.ndarray, t_gt: np.ndarray) -> float:
    """Angle between two translation directions in degrees (signed: a reversed t is 180°)."""
    n = np.linalg.norm(t_est) * np.linalg.norm(t_gt)
    if not n > 0.0 or not np.isfinite(n):
        return math.inf
    c = float(t_est @ t_gt) / n
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _precision_recall(mask, gt_inliers: np.ndarray) -> tuple[float | None, float | None]:
    if mask is None:
        return None, None
    mask = np.asarray(mask, dtype=bool).ravel()
    if mask.shape != gt_inliers.shape:
        return None, None
    tp = int(np.count_nonzero(mask & gt_inliers))
    found = int(np.count_nonzero(mask))
    precision = tp / found if found else None
    recall = tp / int(np.count_nonzero(gt_inliers)) if gt_inliers.any() else None
    return precision, recall


# ---------------------------------------------------------------------------
# Seeded synthetic scenes
# ---------------------------------------------------------------------------


def _scene_rng(task: str, n: int, ratio: float, trial: int) -> np.random.Generator:
    task_id = {"two_view": 1, "pnp": 2, "warmup": 3}[task]
    return np.random.default_rng([SEED, task_id, n, round(1000 * ratio), trial])


def _project(K: np.ndarray, X: np.ndarray) -> np.ndarray:
    x = X @ K.T
    return x[:, :2] / x[:, 2:3]


def _points_in_view(rng: np.random.Generator, K: np.ndarray, count: int) -> np.ndarray:
    """count points (camera frame) whose projection is uniform over the image (within the margin), depth 4–10."""
    m = IMAGE_MARGIN_PX
    u = rng.uniform([m, m], [WIDTH - m, HEIGHT - m], size=(count, 2))
    depth = rng.uniform(*DEPTH_RANGE, size=count)
    rays = np.column_stack([u, np.ones(count)]) @ np.linalg.inv(K).T
    return rays * depth[:, None]


def _outliers(rng: np.random.Generator, n: int, ratio: float) -> np.ndarray:
    """Boolean mask (n,) of round(ratio·n) outliers at random positions."""
    mask = np.zeros(n, dtype=bool)
    mask[rng.choice(n, size=round(ratio * n), replace=False)] = True
    return mask


def make_two_view_scene(rng: np.random.Generator, n: int, ratio: float) -> dict:
    """A relative pose cam2_from_cam1 (x2 = R·x1 + t, ‖t‖ = baseline) and n noisy correspondences with outliers, drawn
    by ``raybundle.synthetic.two_view`` with camera 2 aimed at a random point in front of camera 1."""
    K = intrinsics()
    centre2 = BASELINE * _unit(rng.normal(size=3))
    target = np.array([rng.uniform(-1.0, 1.0), rng.uniform(-0.75, 0.75), rng.uniform(5.0, 9.0)])
    R = look_at(centre2, target, math.radians(rng.uniform(-MAX_ROLL_DEG, MAX_ROLL_DEG)))
    t = -R @ centre2
    scene = synthetic_two_view.make_two_view_scene(
        rng, n, K1=K, K2=K, noise=NOISE_PX, image_size=(WIDTH, HEIGHT), pose=(R, t), in_image2=True,
        margin=IMAGE_MARGIN_PX, outlier_ratio=ratio)
    return {"K": K, "x1": scene.x1, "x2": scene.x2, "R": R, "t": t, "inliers": scene.inlier,
            "rotation_deg": rotation_error_deg(R, np.eye(3))}


def make_pnp_scene(rng: np.random.Generator, n: int, ratio: float) -> dict:
    """cam_from_world (x_cam = R·x_world + t) and n 3D–2D correspondences (exact 3D, noisy 2D) with outliers."""
    K = intrinsics()
    X_cam = _points_in_view(rng, K, n)
    R = random_rotation(rng)
    centre = rng.uniform(-PNP_CENTRE_BOX, PNP_CENTRE_BOX, size=3)
    t = -R @ centre
    X_world = (X_cam - t) @ R  # Rᵀ·(x_cam − t)
    x = _project(K, X_cam) + rng.normal(scale=NOISE_PX, size=(n, 2))
    out = _outliers(rng, n, ratio)
    x[out] = rng.uniform([0.0, 0.0], [WIDTH, HEIGHT], size=(int(out.sum()), 2))
    return {"K": K, "X": X_world, "x": x, "R": R, "t": t, "centre": centre, "inliers": ~out}

