"""Register the next image: rank the unregistered images by how many triangulated points they see and how well
those spread over the image, then resect the best by PnP RANSAC plus refinement (Schönberger & Frahm 2016, §4.2:
next best view selection with a multi-resolution visibility score)."""

from __future__ import annotations

import numpy as np

from raybundle.geometry.absolute_pose import AbsolutePoseOptions, estimate_absolute_pose
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.state import MapperState

# Levels of the visibility pyramid: level l splits the image into 2^l × 2^l cells, each occupied cell scores 2^l.
_PYRAMID_LEVELS = 6


def correspondences(state: MapperState, image: int) -> tuple[np.ndarray, np.ndarray]:
    """Keypoint indices (K,) of ``image`` whose track has a 3D point, and those point ids (K,)."""
    track_of = state.tracks.of_image(image)
    kp = np.flatnonzero(track_of >= 0)
    pids = state.track_point[track_of[kp]]
    has = pids >= 0
    return kp[has], pids[has]


def visibility_score(state: MapperState, image: int) -> int:
    """COLMAP's visibility pyramid score of the image's 2D–3D correspondences."""
    kp, _ = correspondences(state, image)
    if kp.size == 0:
        return 0
    cam = state.rec.cameras[state.images[image].camera_id]
    xy = state.images[image].keypoints[kp]
    size = np.array([max(cam.width, 1), max(cam.height, 1)], dtype=float)
    if cam.width <= 0 or cam.height <= 0:
        size = np.maximum(xy.max(axis=0) + 1.0, 1.0)
    unit = np.clip(xy / size, 0.0, 1.0 - 1e-9)
    score = 0
    for level in range(1, _PYRAMID_LEVELS + 1):
        cells = 1 << level
        ij = (unit * cells).astype(np.int64)
        score += len(np.unique(ij[:, 0] * cells + ij[:, 1])) * cells
    return score


def next_images(state: MapperState, candidates: list[int]) -> list[int]:
    """Candidates (input indices) ordered best first; images seeing no point are left out."""
    scored = [(visibility_score(state, i), i) for i in candidates]
    return [i for s, i in sorted(scored, key=lambda x: (-x[0], x[1])) if s > 0]


def register_image(state: MapperState, image: int, options: MapperOptions) -> bool:
    """Resect ``image`` and add its PnP inliers as observations; False (and nothing changed) when it fails."""
    kp, pids = correspondences(state, image)
    if kp.size < options.abs_pose_min_num_inliers:
        return False
    rec = state.rec
    X = np.stack([rec.points[p].xyz for p in pids.tolist()])
    uv = state.images[image].keypoints[kp]
    camera = rec.cameras[state.images[image].camera_id]
    result = estimate_absolute_pose(X, uv, camera, AbsolutePoseOptions(
        max_error_px=options.abs_pose_max_error_px, min_inliers=options.abs_pose_min_num_inliers,
        seed=options.seed))
    if not result.success or result.num_inliers < options.abs_pose_min_inlier_ratio * kp.size:
        return False
    rec.images[image + 1].cam_from_world = result.cam_from_world
    # PnP inliers join the points' tracks; bundle adjustment and filtering judge them afterwards.
    inlier = result.inlier_mask
    for k, p in zip(kp[inlier].tolist(), pids[inlier].tolist(), strict=True):
        if p in rec.points and not np.any(rec.points[p].track_image_ids == image + 1):
            rec.add_observation(p, image + 1, k)
    return True
