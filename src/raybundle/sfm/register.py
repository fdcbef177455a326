"""Register the next image: rank the unregistered images by how many triangulated points they see and how well
those spread over the image, then resect the best by PnP RANSAC plus refinement (Schönberger & Frahm 2016, §4.2:
next best view selection with a multi-resolution visibility score).

Every attempt returns a ``Registration`` that says why it failed, so that the mapper can report, per image, what
kept it out of the model. With ``relaxed`` the attempt uses the ``abs_pose_relaxed_*`` thresholds: the mapper's
second chance for images that a stalled model could not take with the strict ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from raybundle.geometry.absolute_pose import AbsolutePoseOptions, estimate_absolute_pose
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.state import MapperState

# Levels of the visibility pyramid: level l splits the image into 2^l × 2^l cells, each occupied cell scores 2^l.
_PYRAMID_LEVELS = 6


@dataclass(frozen=True)
class Registration:
    """One attempt to register an image: success, why not (``reason``, empty on success), its 2D–3D
    correspondences and PnP inliers (0 when RANSAC did not run or failed), and whether it used the relaxed
    thresholds."""

    success: bool
    reason: str
    num_correspondences: int
    num_inliers: int
    relaxed: bool = False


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


def register_image(state: MapperState, image: int, options: MapperOptions, relaxed: bool = False) -> Registration:
    """Resect ``image`` and add its PnP inliers as observations; on failure nothing changes and the result says
    why."""
    if relaxed:
        min_inliers, max_error = options.abs_pose_relaxed_min_num_inliers, options.abs_pose_relaxed_max_error_px
        min_ratio = options.abs_pose_relaxed_min_inlier_ratio
        # A second chance may cost more samples: its inlier ratios are low by construction.
        confidence, min_iterations = 0.9999, 100
    else:
        min_inliers, max_error = options.abs_pose_min_num_inliers, options.abs_pose_max_error_px
        min_ratio, confidence, min_iterations = options.abs_pose_min_inlier_ratio, 0.999, 0
    mode = " (relaxed)" if relaxed else ""
    kp, pids = correspondences(state, image)
    if kp.size < min_inliers:
        return Registration(False, f"too few 2D–3D correspondences{mode}: {kp.size} < {min_inliers}", int(kp.size),
                            0, relaxed)
    rec = state.rec
    X = rec.point_positions(pids)
    uv = state.images[image].keypoints[kp]
    camera = rec.cameras[state.images[image].camera_id]
    # RANSAC stops sampling once a pose with this many inliers could not have been missed: the bound makes
    # hopeless images cheap.
    needed = max(min_inliers, math.ceil(min_ratio * kp.size))
    result = estimate_absolute_pose(X, uv, camera, AbsolutePoseOptions(
        max_error_px=max_error, min_inliers=needed, confidence=confidence, min_iterations=min_iterations,
        seed=options.seed))
    if not result.success:
        inliers = result.ransac.num_inliers if result.ransac.model is not None else 0
        if inliers == 0:
            return Registration(False, f"PnP RANSAC failed{mode} on {kp.size} 2D–3D correspondences: "
                                f"{result.message}", int(kp.size), 0, relaxed)
        return Registration(False, f"too few PnP inliers{mode}: {inliers} of {kp.size} 2D–3D correspondences "
                            f"(needs {needed})", int(kp.size), inliers, relaxed)
    rec.images[image + 1].cam_from_world = result.cam_from_world
    # PnP inliers join the points' tracks; bundle adjustment and filtering judge them afterwards.
    inlier = result.inlier_mask
    for k, p in zip(kp[inlier].tolist(), pids[inlier].tolist(), strict=True):
        if p in rec.points and not np.any(rec.points[p].track_image_ids == image + 1):
            rec.add_observation(p, image + 1, k)
    return Registration(True, "", int(kp.size), result.num_inliers, relaxed)
