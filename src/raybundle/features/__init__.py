"""Features: SIFT detection (detect), extraction over image sets with a cache (extract), descriptor matching (match),
image-pair selection (pairs) and geometric verification into a match graph (verify)."""

from raybundle.features.detect import FeatureOptions, Keypoints, detect_features
from raybundle.features.extract import FeatureSet, ImageFeatures, extract_features

__all__ = [
    "FeatureOptions",
    "FeatureSet",
    "ImageFeatures",
    "Keypoints",
    "detect_features",
    "extract_features",
]
