"""Options of the incremental mapper (names and defaults after COLMAP's IncrementalMapperOptions)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from raybundle.robust.loss import Loss


@dataclass(frozen=True)
class MapperOptions:
    """How ``incremental_mapping`` grows a model.

    init_min_num_inliers: fewest essential-matrix inliers in front of both cameras for an initial pair (50).
    init_tri_angles_deg: the median triangulation angle an initial pair must reach, tried in this order: the
        widest baseline that exists wins, narrower ones are the fallback (16, 8, 4, 2, 1, 0.5; COLMAP starts at
        16 and halves it when no pair qualifies).
    init_max_error_px: Sampson threshold of the initial pair's essential matrix (4.0).
    init_max_pairs: candidate initial pairs, most matches first (50).
    init_max_screen_pairs: when none of those reaches the widest angle threshold, this many more pairs (the next
        by matches) are screened for a wider baseline on a sample of their matches (1000).
    init_num_trials, init_accept_fraction, init_trial_time_factor: when the model of the best initial pair
        reaches fewer than ``init_accept_fraction`` of the images its pair's connected component offers, the next
        of the ``init_num_trials`` best pairs seed trial models too, while the trials beyond the first have taken
        at most ``init_trial_time_factor`` times the first one's time; the model with most images is kept
        (3, 0.5, 1.0).
    init_max_forward_motion: pairs whose unit baseline has a larger component along camera 1's viewing direction
        never seed a model (0.95, COLMAP's).
    abs_pose_max_error_px: reprojection threshold of PnP RANSAC when registering an image (12.0, COLMAP's).
    abs_pose_min_num_inliers: fewest PnP inliers to register an image (30).
    abs_pose_min_inlier_ratio: fewest PnP inliers as a share of its 2D–3D correspondences (0.25).
    abs_pose_relaxed_min_num_inliers, abs_pose_relaxed_max_error_px, abs_pose_relaxed_min_inlier_ratio: the
        second chance of images left over when a model stalls, after a global refinement and a strict retry
        (15, 16.0, 0.15); RANSAC then also draws more samples.
    max_reg_trials: candidate images tried, best first, before the model is declared stalled (10).
    tri_min_angle_deg: a point's largest triangulation angle must reach this (1.5).
    max_reproj_error_px: observations with a larger reprojection error are filtered out (4.0).
    local_ba_num_images: the new image and its most-connected registered neighbours adjusted together (6).
    local_ba_max_iterations, global_ba_max_iterations: Levenberg–Marquardt iterations (25, 50).
    global_ba_ratio: a global adjustment runs whenever the number of registered images or of points has grown by
        this factor since the last one (1.1).
    loss: robust loss of the local adjustments ("soft_l1:1": soft L1 with a 1 px scale, as COLMAP's local BA).
    global_loss: robust loss of the global adjustments (None: ``loss``).
    refine_focal_length, refine_extra_params, refine_principal_point: which intrinsics the global adjustments
        refine (True, True, False, as COLMAP). ``fixed_intrinsics`` in ``incremental_mapping`` overrides them.
    retriangulate: after every global adjustment, try again the tracks whose triangulation failed (True).
    merge_points: after every global adjustment, merge points that reproject as one in each other's images and are
        seen in disjoint images (True; COLMAP's MergeAllTracks).
    final_refinements, refinement_change: when a model stalls, global adjustments are repeated up to this many
        times while the observations change by more than this share (5, 0.0005: COLMAP's
        ba_global_max_refinements and ba_global_max_refinement_change).
    final_principal_point: a last global adjustment of each finished model also refines the principal point of
        cameras with at least ``principal_point_min_images`` registered images and a field of view (of the long
        side) of at least ``principal_point_min_fov_deg``; a camera whose principal point then moves by more than
        ``principal_point_max_shift`` of its long side keeps the old one, and all keep theirs unless the squared
        reprojection error falls by more than the ``principal_point_confidence`` quantile of χ² (two degrees of
        freedom per camera) times the residual variance (True, 3, 40.0, 0.02, 0.999).
    min_model_size: fewest registered images for a model to be kept (3).
    multiple_models: when the model stops growing, start another one from the images left (True).
    merge_max_reproj_error_px: a point common to two models supports their similarity when it reprojects within
        this in the other model's images (8.0).
    merge_min_num_inliers, merge_min_inlier_ratio: two models merge when at least this many of their common
        points, and this share of them, support one similarity (15, 0.3; COLMAP's model merger asks 0.3).
    merge_min_num_inliers_shared_image: the fewest supporting points when the two models also hold an image in
        common, which pins their relative pose by itself (6; COLMAP merges models through their common images
        with no fewest count). On templeSparseRing a second model of 4 images, with one image and 8 points in
        common with the first, all 8 agreeing, stayed apart at 15.
    min_focal_length_ratio, max_focal_length_ratio, max_extra_param: a camera whose refined focal length leaves
        [min, max] × max(width, height), or one of whose distortion parameters exceeds max_extra_param in
        magnitude, is implausible (COLMAP's bogus-parameter bounds: 0.1, 10, 1); the adjustment that made it so is
        redone with that camera's intrinsics held. A telephoto sequence's focal length otherwise runs away.
    implausible_retry_ratio: once refining a camera's intrinsics made it implausible (in a model of at least 10
        images), later adjustments hold them from the start until the registered images have grown by this factor,
        and then try once more; the final refinement tries again (2.0). On the
        51 hotel frames every global adjustment from 21 images on ran its 50 iterations into a focal length of
        2,600 px (5 × the width) before it was redone: 90 % of the mapping time.
    seed: RANSAC seed (0).
    """

    init_min_num_inliers: int = 50
    init_tri_angles_deg: tuple[float, ...] = (16.0, 8.0, 4.0, 2.0, 1.0, 0.5)
    init_max_error_px: float = 4.0
    init_max_pairs: int = 50
    init_max_screen_pairs: int = 1000
    init_num_trials: int = 3
    init_accept_fraction: float = 0.5
    init_trial_time_factor: float = 1.0
    init_max_forward_motion: float = 0.95
    abs_pose_max_error_px: float = 12.0
    abs_pose_min_num_inliers: int = 30
    abs_pose_min_inlier_ratio: float = 0.25
    abs_pose_relaxed_min_num_inliers: int = 15
    abs_pose_relaxed_max_error_px: float = 16.0
    abs_pose_relaxed_min_inlier_ratio: float = 0.15
    max_reg_trials: int = 10
    tri_min_angle_deg: float = 1.5
    max_reproj_error_px: float = 4.0
    local_ba_num_images: int = 6
    local_ba_max_iterations: int = 25
    global_ba_max_iterations: int = 50
    global_ba_ratio: float = 1.1
    loss: str = "soft_l1:1"
    global_loss: str | None = None
    refine_focal_length: bool = True
    refine_extra_params: bool = True
    refine_principal_point: bool = False
    retriangulate: bool = True
    merge_points: bool = True
    final_refinements: int = 5
    refinement_change: float = 0.0005
    final_principal_point: bool = True
    principal_point_min_images: int = 3
    principal_point_min_fov_deg: float = 40.0
    principal_point_max_shift: float = 0.02
    principal_point_confidence: float = 0.999
    min_model_size: int = 3
    multiple_models: bool = True
    merge_max_reproj_error_px: float = 8.0
    merge_min_num_inliers: int = 15
    merge_min_num_inliers_shared_image: int = 6
    merge_min_inlier_ratio: float = 0.3
    min_focal_length_ratio: float = 0.1
    max_focal_length_ratio: float = 10.0
    max_extra_param: float = 1.0
    implausible_retry_ratio: float = 2.0
    seed: int = 0

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type in ("int", "float") and not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"{f.name} must be a finite number, got {value!r}")
            if f.type == "bool" and not isinstance(value, bool):
                raise ValueError(f"{f.name} must be a bool, got {value!r}")
        positive = ("init_min_num_inliers", "init_max_error_px", "init_max_pairs", "init_num_trials",
                    "abs_pose_max_error_px", "abs_pose_min_num_inliers", "abs_pose_relaxed_min_num_inliers",
                    "abs_pose_relaxed_max_error_px", "max_reg_trials", "max_reproj_error_px",
                    "merge_max_reproj_error_px", "merge_min_num_inliers", "merge_min_num_inliers_shared_image",
                    "local_ba_num_images", "min_model_size")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if not 0 < self.min_focal_length_ratio < self.max_focal_length_ratio or not self.max_extra_param > 0:
            raise ValueError("min_focal_length_ratio must lie in (0, max_focal_length_ratio) and max_extra_param be "
                             f"positive, got {self.min_focal_length_ratio!r}, {self.max_focal_length_ratio!r}, "
                             f"{self.max_extra_param!r}")
        if self.init_max_screen_pairs < 0:
            raise ValueError(f"init_max_screen_pairs must be non-negative, got {self.init_max_screen_pairs!r}")
        if self.init_trial_time_factor < 0:
            raise ValueError(f"init_trial_time_factor must be >= 0, got {self.init_trial_time_factor}")
        if not 0 < self.init_max_forward_motion <= 1:
            raise ValueError(f"init_max_forward_motion must lie in (0, 1], got {self.init_max_forward_motion}")
        if not self.init_tri_angles_deg or any(not 0 < a < 90 for a in self.init_tri_angles_deg):
            raise ValueError(f"init_tri_angles_deg must be angles in (0, 90), got {self.init_tri_angles_deg!r}")
        for name in ("abs_pose_min_inlier_ratio", "abs_pose_relaxed_min_inlier_ratio", "merge_min_inlier_ratio",
                     "init_accept_fraction"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        if self.abs_pose_relaxed_min_num_inliers < 4:
            raise ValueError("abs_pose_relaxed_min_num_inliers must be at least 4 (PnP RANSAC's fewest), got "
                             f"{self.abs_pose_relaxed_min_num_inliers}")
        if not 0 <= self.tri_min_angle_deg < 90:
            raise ValueError(f"tri_min_angle_deg must lie in [0, 90), got {self.tri_min_angle_deg}")
        if self.global_ba_ratio <= 1:
            raise ValueError(f"global_ba_ratio must exceed 1, got {self.global_ba_ratio}")
        if not self.implausible_retry_ratio >= 1:
            raise ValueError(f"implausible_retry_ratio must be at least 1, got {self.implausible_retry_ratio}")
        if not 0 < self.principal_point_min_fov_deg < 180:
            raise ValueError("principal_point_min_fov_deg must lie in (0, 180), got "
                             f"{self.principal_point_min_fov_deg}")
        if not 0 <= self.principal_point_max_shift <= 1:
            raise ValueError(f"principal_point_max_shift must lie in [0, 1], got {self.principal_point_max_shift}")
        if not 0 < self.principal_point_confidence < 1:
            raise ValueError(f"principal_point_confidence must lie in (0, 1), got {self.principal_point_confidence}")
        if not 0 <= self.refinement_change < 1:
            raise ValueError(f"refinement_change must lie in [0, 1), got {self.refinement_change}")
        for name in ("local_ba_max_iterations", "global_ba_max_iterations", "final_refinements", "seed"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be an integer >= 0, got {getattr(self, name)!r}")
        Loss.parse(self.loss)
        if self.global_loss is not None:
            Loss.parse(self.global_loss)
