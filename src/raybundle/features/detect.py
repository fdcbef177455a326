"""SIFT keypoints and descriptors of one image, via OpenCV's ``cv2.SIFT_create``.

Method: D. G. Lowe, "Distinctive Image Features from Scale-Invariant Keypoints", IJCV 60(2), 2004. Descriptors
are L2-normalised, or RootSIFT (R. Arandjelović & A. Zisserman, "Three things everyone should know to improve
object retrieval", CVPR 2012): L1-normalise, then take the element-wise square root, so that the Euclidean
distance between RootSIFT vectors compares the original histograms by the Hellinger kernel. Either way every
descriptor has unit L2 norm, which ``raybundle.features.match`` relies on for its distances.

Upright SIFT (as COLMAP's ``upright`` option) drops the rotation invariance: every keypoint gets orientation 0,
which suits image sets taken without camera roll and avoids the duplicate keypoints that SIFT creates at one place
for a second dominant orientation.

Thresholds as COLMAP's: COLMAP (VLFeat) rejects difference-of-Gaussian extrema below peak_thresh = 0.02 / 3 (its
``peak_threshold`` default, 0.02 over 3 layers per octave) on intensities in [0, 1]; OpenCV rejects those below
``contrastThreshold / nOctaveLayers`` on the same scale, so COLMAP's default is ``contrastThreshold`` 0.02 with 3
layers (OpenCV's own default, 0.04, is twice as strict). On weakly textured images that factor decides whether a
model forms (issue 9: of 46 phone photos of a wooden object, 15 registered at 0.04, all 46 at 0.02). An image
that still yields fewer than ``min_num_features`` keypoints is detected again at halved thresholds, down to
``min_peak_threshold``: the keypoints at threshold t are those found at a lower one with response · layers ≥ t
(OpenCV's own test; identical sets on the sample images), so one detection at the lowest threshold serves every
step. Images larger than ``max_image_size`` are detected on a copy shrunk by area averaging (COLMAP's default
limit, 3200 px) and the keypoints mapped back to full resolution.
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
    num_octave_layers: scale-space layers per octave (``nOctaveLayers``). Default 3 (OpenCV and COLMAP).
    peak_threshold: contrast threshold on difference-of-Gaussian extrema (``contrastThreshold``; OpenCV divides
        it by num_octave_layers). Default 0.02: COLMAP's 0.02 / 3 per layer (see the module notes).
    min_num_features: an image with fewer keypoints is detected again at halved peak thresholds until it has this
        many or the threshold would fall below min_peak_threshold; 0 never lowers it. Default 1024.
    min_peak_threshold: the lowest peak threshold that min_num_features may lead to. Default 0.0025 (three
        halvings of 0.02).
    edge_threshold: reject edge-like extrema whose principal-curvature ratio exceeds this (``edgeThreshold``).
        Default 10.0 (OpenCV).
    sigma: blur of the base octave's first layer, pixels (``sigma``). Default 1.6 (OpenCV).
    precise_upscale: upsample the image for the first octave so that pixel x maps to 2x (OpenCV's
        ``enable_precise_upscale``). Default True; OpenCV's default (False) shifts every keypoint by +0.25 px in x
        and y against the package's pixel convention.
    max_image_size: detect on a copy whose longer side is at most this many pixels (shrunk by area averaging),
        with keypoints, scales and descriptors of the copy reported at full-resolution positions; None for no
        limit. Default 3200 (COLMAP's).
    """

    max_num_features: int = 8192
    root_sift: bool = True
    upright: bool = False
    num_octave_layers: int = 3
    peak_threshold: float = 0.02
    edge_threshold: float = 10.0
    sigma: float = 1.6
    precise_upscale: bool = True
    min_num_features: int = 1024
    min_peak_threshold: float = 0.0025
    max_image_size: int | None = 3200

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
        if not (_is_int(self.min_num_features) and self.min_num_features >= 0):
            raise ValueError(f"min_num_features must be an integer >= 0, got {self.min_num_features!r}")
        if self.max_image_size is not None and not (_is_int(self.max_image_size) and self.max_image_size >= 1):
            raise ValueError(f"max_image_size must be None or an integer >= 1, got {self.max_image_size!r}")
        for name in ("edge_threshold", "sigma", "min_peak_threshold"):
            value = getattr(self, name)
            if not (_is_real(value) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")

    def cache_key(self) -> str:
        """A short hex digest of the options and the OpenCV version, naming the features they produce."""
        text = json.dumps({**asdict(self), "opencv": cv2.__version__}, sort_keys=True, default=str)
        return hashlib.sha1(text.encode()).hexdigest()[:16]


def detect_features(image, options: FeatureOptions | None = None) -> Keypoints:
    """SIFT features of a grayscale image: image (H, W) uint8 -> ``Keypoints`` (N ≤ options.max_num_features).

    Keypoints are ranked by detector response and the strongest ``max_num_features`` kept; with fewer than
    ``min_num_features`` the peak threshold is lowered (see ``FeatureOptions``). With ``upright`` the keypoints
    that differ only by orientation are merged (the strongest kept) and described at orientation 0. Positions
    and scales are in pixels of the given image also when it was shrunk for detection (``max_image_size``).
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
    small, scale_xy = _shrink(np.ascontiguousarray(image), opts.max_image_size)
    thresholds = _thresholds(opts)
    # Enough keypoints: min_num_features, or all that will be kept.
    enough = min(opts.min_num_features, opts.max_num_features)
    if not opts.upright:
        # One scale space for detection and description; OpenCV keeps the strongest nfeatures before describing.
        keypoints, desc = _sift(opts, thresholds[0], opts.max_num_features).detectAndCompute(small, None)
        if len(keypoints) >= enough or len(thresholds) == 1:
            return _keypoints(keypoints, desc, opts, scale_xy)
    # Detect, choose the threshold and the strongest, then describe only those: building the scale space twice
    # costs less than describing every detection of a large image when only max_num_features are kept.
    keypoints = None
    if opts.upright:
        keypoints = _upright(_sift(opts, thresholds[0]).detect(small, None))
    if keypoints is None or (len(keypoints) < enough and len(thresholds) > 1):
        keypoints = _sift(opts, thresholds[-1]).detect(small, None)
        if opts.upright:
            keypoints = _upright(keypoints)
        threshold = _lowered_threshold(keypoints, thresholds, enough, opts.num_octave_layers)
        keypoints = _above(keypoints, threshold, opts.num_octave_layers)
    keypoints = _strongest(keypoints, opts.max_num_features)
    if not keypoints:
        return Keypoints.empty()
    keypoints, desc = _sift(opts, thresholds[0]).compute(small, keypoints)
    return _keypoints(keypoints, desc, opts, scale_xy)


# At most this many halvings of the peak threshold for min_num_features.
_MAX_HALVINGS = 8


def _thresholds(opts: FeatureOptions) -> list[float]:
    """peak_threshold and its halvings down to min_peak_threshold (only the first without min_num_features)."""
    out = [float(opts.peak_threshold)]
    while (opts.min_num_features > 0 and len(out) <= _MAX_HALVINGS and out[-1] > 0
           and out[-1] / 2 >= opts.min_peak_threshold):
        out.append(out[-1] / 2)
    return out


def _lowered_threshold(keypoints, thresholds: list[float], enough: int, num_octave_layers: int) -> float:
    """The highest of the thresholds at which ``enough`` keypoints pass, else the lowest."""
    response = np.array([k.response for k in keypoints], dtype=np.float64) * num_octave_layers
    for t in thresholds:
        if np.count_nonzero(response >= t) >= enough:
            return t
    return thresholds[-1]


def _above(keypoints, threshold: float, num_octave_layers: int) -> list:
    """The keypoints that OpenCV would keep at contrastThreshold ``threshold``: response · layers ≥ threshold (its
    own test), which gives the same keypoints as detecting at that threshold."""
    return [k for k in keypoints if k.response * num_octave_layers >= threshold]


def _sift(opts: FeatureOptions, threshold: float, nfeatures: int = 0):
    return cv2.SIFT_create(nfeatures=nfeatures, nOctaveLayers=opts.num_octave_layers, contrastThreshold=threshold,
                           edgeThreshold=opts.edge_threshold, sigma=opts.sigma,
                           enable_precise_upscale=opts.precise_upscale)


def _shrink(image: np.ndarray, max_size: int | None) -> tuple[np.ndarray, tuple[float, float] | None]:
    """image, None when it fits max_size; else the copy shrunk by area averaging so that its longer side is
    max_size, and (sx, sy) = full size / shrunk size per axis."""
    h, w = image.shape
    if max_size is None or max(h, w) <= max_size:
        return image, None
    f = max_size / max(h, w)
    ws, hs = max(1, round(w * f)), max(1, round(h * f))
    return cv2.resize(image, (ws, hs), interpolation=cv2.INTER_AREA), (w / ws, h / hs)


def _keypoints(keypoints, desc, opts: FeatureOptions, scale_xy: tuple[float, float] | None) -> Keypoints:
    """OpenCV's keypoints and descriptors -> ``Keypoints``, strongest first, at most max_num_features, in pixels
    of the full-size image."""
    if not keypoints or desc is None:
        return Keypoints.empty()
    # compute() may drop or reorder keypoints, and OpenCV's cut keeps ties: sort by response, cut again.
    response = np.array([k.response for k in keypoints])
    order = np.argsort(-response, kind="stable")[:opts.max_num_features]
    xy = np.array([keypoints[i].pt for i in order], dtype=np.float64)
    size = np.array([keypoints[i].size for i in order], dtype=np.float64)
    angle = np.array([keypoints[i].angle for i in order], dtype=np.float64)
    orientation = np.zeros(len(order)) if opts.upright else np.mod(np.radians(angle), 2 * np.pi)
    if scale_xy is not None:
        # Pixel centres: pixel i of the copy covers full-size pixels [i·s − 0.5, (i + 1)·s − 0.5), so with the
        # centre of the top-left pixel at 0, x_full = (x + 0.5)·s − 0.5.
        s = np.array(scale_xy)
        xy = (xy + 0.5) * s - 0.5
        size *= float(np.mean(s))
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
