"""Features: SIFT detection (detect), extraction over image sets (extract) with a per-image cache (cache), descriptor
matching (match), image-pair selection (pairs; by image similarity: retrieval) and geometric verification into a
match graph (verify). The keypoints themselves are ``raybundle.scene.Keypoints``."""

from raybundle.features.cache import CachedFeatures, FeatureCache, Fingerprint, file_sha1
from raybundle.features.detect import FeatureOptions, detect_features, normalize_descriptors
from raybundle.features.extract import FeatureSet, ImageFeatures, extract_features
from raybundle.features.match import MatchOptions, match_descriptors
from raybundle.features.pairs import PAIR_GENERATORS, exhaustive_pairs, sequential_pairs
from raybundle.features.retrieval import RetrievalOptions, retrieval_pairs, retrieval_sequential_pairs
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
    "CachedFeatures",
    "FeatureCache",
    "FeatureOptions",
    "FeatureSet",
    "Fingerprint",
    "ImageFeatures",
    "MatchGraph",
    "MatchGraphStatistics",
    "MatchImagesOptions",
    "MatchOptions",
    "RetrievalOptions",
    "VerifiedPair",
    "detect_features",
    "exhaustive_pairs",
    "extract_features",
    "file_sha1",
    "match_descriptors",
    "match_images",
    "normalize_descriptors",
    "retrieval_pairs",
    "retrieval_sequential_pairs",
    "sequential_pairs",
    "verify_pairs",
]
