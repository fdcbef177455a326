"""Features: SIFT detection (detect), extraction over image sets with a cache (extract), descriptor matching (match),
image-pair selection (pairs) and geometric verification into a match graph (verify)."""

from raybundle.features.detect import FeatureOptions, Keypoints, detect_features
from raybundle.features.extract import FeatureSet, ImageFeatures, extract_features
from raybundle.features.match import MatchOptions, match_descriptors
from raybundle.features.pairs import PAIR_GENERATORS, exhaustive_pairs, sequential_pairs
from raybundle.features.verify import (
    MatchGraph,
    MatchGraphStatistics,
    MatchImagesOptions,
    VerifiedPair,
    match_images,
    verify_pairs,
)

__all__ = [
    "PAIR_GENERATORS",
    "FeatureOptions",
    "FeatureSet",
    "ImageFeatures",
    "Keypoints",
    "MatchGraph",
    "MatchGraphStatistics",
    "MatchImagesOptions",
    "MatchOptions",
    "VerifiedPair",
    "detect_features",
    "exhaustive_pairs",
    "extract_features",
    "match_descriptors",
    "match_images",
    "sequential_pairs",
    "verify_pairs",
]
