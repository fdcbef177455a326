"""Point-set registration: closed-form similarity (Umeyama), robust similarity (RANSAC), ICP, pose evaluation."""

from raybundle.registration.evaluate import PoseAlignmentOptions, PoseComparison, align_and_compare_poses, pose_auc
from raybundle.registration.icp import ICP_METHODS, ICPMethod, ICPOptions, ICPResult, estimate_normals, icp
from raybundle.registration.umeyama import (
    SimilarityEstimator,
    SimilarityOptions,
    SimilarityResult,
    estimate_similarity,
    umeyama,
)

__all__ = [
    "ICP_METHODS",
    "ICPMethod",
    "ICPOptions",
    "ICPResult",
    "PoseAlignmentOptions",
    "PoseComparison",
    "SimilarityEstimator",
    "SimilarityOptions",
    "SimilarityResult",
    "align_and_compare_poses",
    "estimate_normals",
    "estimate_similarity",
    "icp",
    "pose_auc",
    "umeyama",
]
