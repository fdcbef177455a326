"""SIFT keypoints and descriptors of one image, via OpenCV's ``cv2.SIFT_create``.

Method: D. G. Lowe, "Distinctive Image Features from Scale-Invariant Keypoints", IJCV 60(2), 2004. Descriptors
are L2-normalised, or RootSIFT (R. Arandjelović & A. Zisserman, "Three things everyone should know to improve
object retrieval", CVPR 2012): L1-normalise, then take the element-wise square root, so that the Euclidean
distance between RootSIFT vectors compares the original histograms by the Hellinger kernel. Either way every
descriptor has unit L2 norm, which ``raybundle.features.match`` relies on for its distances.

Upright SIFT (as COLMAP's ``upright`` option) drops the rotation invariance: every keypoint gets orientation 0,
which suits image sets taken without camera roll and avoids the duplicate keypoints that SIFT creates at one place
for a second dominant orientation.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from raybundle._validation import as_array
from raybundle._validation import is_int as _is_int
from raybundle._validation import is_real as _is_real
from raybundle.scene.keypoints import Keypoints

__all__ = ["FeatureOptions", "detect_features", "normalize_descriptors"]


@dataclass(frozen=True)
class FeatureOptions:
    """How SIFT features are detected and described.

    max_num_features: keep at most this many keypoints, the strongest by detector response. Default 8192.
    root_sift: RootSIFT descriptors (L1-normalise, then sqrt) instead of L2-normalised SIFT. Default True.
    upright: force every orientation to 0 (no rotation invariance; one keypoint per location). Default False.
    num_octave_layers: scale-space layers per octave (``nOctaveLayers``). Default 3 (OpenCV).
    peak_threshold: contrast threshold on difference-of-Gaussian extrema (``contrastThreshold``; OpenCV divides
        it by num_octave_layers). Default 0.04 (OpenCV).
    edge_threshold: reject edge-like extrema whose principal-curvature ratio exceeds this (``edgeThreshold``).
        Default 10.0 (OpenCV).
    sigma: blur of the base octave's first layer, pixels (``sigma``). Default 1.6 (OpenCV).
    precise_upscale: upsample the image for the first octave so that pixel x maps to 2x (OpenCV's
        ``enable_precise_upscale``). Default True; OpenCV's default (False) shifts every keypoint by +0.25 px in x
        and y against the package's pixel convention.
    """

    max_num_features: int = 8192
    root_sift: bool = True
    upright: bool = False
    num_octave_layers: int = 3
    peak_threshold: float = 0.04
    edge_threshold: float = 10.0
    sigma: float = 1.6
    precise_upscale: bool = True

    def check(self) -> None:
        """Raise ValueError for a value out of range or of the wrong kind."""
        for name in ("max_num_features", "num_octave_layers"):
            value = getattr(self, name)
            if not (_is_int(value) and value >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        for name in ("root_sift", "upright", "precise_upscale"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if not (_is_real(self.peak_threshold) and math.isfinite(self.peak_threshold) and self.peak_threshold >= 0):
            raise ValueError(f"peak_threshold must be finite and >= 0, got {self.peak_threshold!r}")
        for name in ("edge_threshold", "sigma"):
            value = getattr(self, name)
            if not (_is_real(value) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")

    def cache_key(self) -> str:
        """A short hex digest of the options and the OpenCV version, naming the features they produce."""
        text = json.dumps({**asdict(self), "opencv": cv2.__version__}, sort_keys=True, default=str)
        return hashlib.sha1(text.encode()).hexdigest()[:16]


def detect_features(image, options: FeatureOptions | None = None) -> Keypoints:
    """SIFT features of a grayscale image: image (H, W) uint8 -> ``Keypoints`` (N ≤ options.max_num_features).

    Keypoints are ranked by detector response and the strongest ``max_num_features`` kept. With ``upright`` the
    keypoints that differ only by orientation are merged (the strongest kept) and described at orientation 0.
    Raises ValueError for an image that is not 2-D uint8 or for bad options.
    """
    opts = FeatureOptions() if options is None else options
    if not isinstance(opts, FeatureOptions):
        raise TypeError(f"options must be a FeatureOptions, got {type(opts).__name__}")
    opts.check()
    image = np.asarray(image)
    if image.ndim != 2 or image.dtype != np.uint8:
        raise ValueError(f"image must be a (H, W) uint8 array, got shape {image.shape} of {image.dtype}")
    if min(image.shape) == 0:
        return Keypoints.empty()
    sift = cv2.SIFT_create(nfeatures=0, nOctaveLayers=opts.num_octave_layers, contrastThreshold=opts.peak_threshold,
                           edgeThreshold=opts.edge_threshold, sigma=opts.sigma,
                           enable_precise_upscale=opts.precise_upscale)
    image = np.ascontiguousarray(image)
    # detect, keep the strongest, then describe only those: building the scale space twice costs less than
    # describing every detection of a large image when only max_num_features are kept.
    keypoints = sift.detect(image, None)
    if opts.upright:
        keypoints = _upright(keypoints)
    keypoints = _strongest(keypoints, opts.max_num_features)
    if not keypoints:
        return Keypoints.empty()
    keypoints, desc = sift.compute(image, keypoints)
    if not keypoints or desc is None:
        return Keypoints.empty()
    # compute() may drop or reorder keypoints; sort the final list by response once more.
    response = np.array([k.response for k in keypoints])
    order = np.argsort(-response, kind="stable")
    xy = np.array([keypoints[i].pt for i in order], dtype=np.float64)
    size = np.array([keypoints[i].size for i in order], dtype=np.float64)
    angle = np.array([keypoints[i].angle for i in order], dtype=np.float64)
    orientation = np.zeros(len(order)) if opts.upright else np.mod(np.radians(angle), 2 * np.pi)
    return Keypoints(xy, size / 2.0, orientation, normalize_descriptors(desc[order], opts.root_sift))


def normalize_descriptors(desc, root_sift: bool) -> np.ndarray:
    """Unit-L2 SIFT, or RootSIFT (L1-normalise, then sqrt): desc (N, 128) -> (N, 128) float32.

    An all-zero descriptor stays zero (it cannot be normalised; it is at distance 1 from every unit vector).
    """
    d = np.maximum(as_array("descriptors", desc, (None, 128), dtype=np.float32), 0.0)
    if root_sift:
        l1 = d.sum(axis=1, keepdims=True)
        return np.sqrt(d / np.where(l1 > 0, l1, 1.0)).astype(np.float32)
    l2 = np.linalg.norm(d, axis=1, keepdims=True)
    return (d / np.where(l2 > 0, l2, 1.0)).astype(np.float32)


def _strongest_order(keypoints, k: int) -> np.ndarray:
    """Indices of the k keypoints of highest response (all when fewer), strongest first."""
    response = np.array([kp.response for kp in keypoints], dtype=np.float64)
    return np.argsort(-response, kind="stable")[:k]


def _strongest(keypoints, k: int) -> list:
    return [keypoints[i] for i in _strongest_order(keypoints, k)]


def _upright(keypoints) -> list:
    """One keypoint per (position, size, octave), the strongest, with angle 0.

    SIFT emits a copy of a keypoint for every orientation peak above 80 % of the highest; without orientations the
    copies would give identical descriptors.
    """
    best: dict[tuple, cv2.KeyPoint] = {}
    for kp in keypoints:
        key = (kp.pt[0], kp.pt[1], kp.size, kp.octave)
        if key not in best or kp.response > best[key].response:
            best[key] = kp
    return [cv2.KeyPoint(kp.pt[0], kp.pt[1], kp.size, 0.0, kp.response, kp.octave, kp.class_id)
            for kp in best.values()]
