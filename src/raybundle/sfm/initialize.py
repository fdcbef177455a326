"""The initial image pair of a model: many inliers, a wide baseline, not a plane or a rotation (Schönberger &
Frahm 2016, §4.2; Snavely et al. 2006, §4.2).

Candidate pairs are tried by decreasing number of verified matches. Each gets an essential matrix from the
cameras' current intrinsics (``raybundle.geometry.two_view.estimate_essential``) and the median triangulation
angle of its inliers in front of both cameras. The first angle threshold of ``init_tri_angles_deg`` that some
pair reaches picks the pair with the most such inliers; narrower thresholds are the fallback.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.two_view import TwoViewConfiguration, TwoViewOptions, estimate_essential, recover_pose
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.state import MapperImage

# Pair configurations that can never seed a model: no parallax, or a plane with an ambiguous pose.
_UNUSABLE = {TwoViewConfiguration.PANORAMIC, TwoViewConfiguration.DEGENERATE, TwoViewConfiguration.PLANAR}


@dataclass(frozen=True, eq=False)
class InitialPair:
    """image1, image2 (input indices); cam2_from_cam1 (‖t‖ = 1); num_inliers in front; median angle (degrees)."""

    image1: int
    image2: int
    cam2_from_cam1: Rigid3
    num_inliers: int
    median_angle_deg: float


def choose_initial_pair(cameras: Mapping[int, Camera], images: list[MapperImage],
                        matches: Mapping[tuple[int, int], np.ndarray],
                        configurations: Mapping[tuple[int, int], TwoViewConfiguration],
                        excluded: set[int], options: MapperOptions,
                        known_poses: Mapping[tuple[int, int], tuple[Rigid3, float]] | None = None,
                        ) -> InitialPair | None:
    """The best initial pair among images not in ``excluded``, or None when no pair qualifies.

    known_poses: {(i, j): (cam2_from_cam1, median triangulation angle in degrees)} from the verification of
    calibrated pairs; those pairs are not estimated again.
    """
    known_poses = known_poses or {}
    ranked = sorted(((len(m), pair) for pair, m in matches.items()
                     if not excluded.intersection(pair) and configurations.get(pair) not in _UNUSABLE
                     and len(m) >= options.init_min_num_inliers), reverse=True)
    evaluated: list[InitialPair] = []
    for count, (i, j) in ranked[:options.init_max_pairs]:
        if (i, j) in known_poses:
            pose, angle = known_poses[(i, j)]
            evaluated.append(InitialPair(i, j, pose, count, float(angle)))
            continue
        found = _evaluate_pair(cameras, images, i, j, matches[(i, j)], options)
        if found is not None:
            evaluated.append(found)
    for threshold in options.init_tri_angles_deg:
        wide = [p for p in evaluated if p.median_angle_deg >= threshold]
        if wide:
            return max(wide, key=lambda p: p.num_inliers)
    return None


def _evaluate_pair(cameras, images, i: int, j: int, m: np.ndarray, options: MapperOptions) -> InitialPair | None:
    cam1, cam2 = cameras[images[i].camera_id], cameras[images[j].camera_id]
    x1, x2 = images[i].keypoints[m[:, 0]], images[j].keypoints[m[:, 1]]
    two_view = TwoViewOptions(max_error_px=options.init_max_error_px, seed=options.seed)
    result = estimate_essential(x1, x2, cam1, cam2, two_view)
    if not result.success:
        return None
    pose = recover_pose(result.E, x1, x2, cam1, cam2, inlier_mask=result.inlier_mask)
    front = pose.in_front
    count = int(np.count_nonzero(front))
    if count < options.init_min_num_inliers:
        return None
    angle = float(np.median(pose.triangulation_angle_deg[front]))
    if not math.isfinite(angle):
        return None
    return InitialPair(i, j, pose.cam2_from_cam1, count, angle)
