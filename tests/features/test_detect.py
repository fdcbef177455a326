"""Tests for raybundle.features.detect: SIFT / RootSIFT keypoints of real images, against OpenCV's own SIFT."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from raybundle.features.detect import FeatureOptions, detect_features, normalize_descriptors
from raybundle.io.images import read_image
from raybundle.scene.keypoints import Keypoints

OPTIONS = FeatureOptions(max_num_features=2000)


@pytest.fixture(scope="module")
def image(repo_data) -> np.ndarray:
    return read_image(repo_data / "unityhall" / "1.png")


def test_shapes_and_count_bound(image):
    kp = detect_features(image, OPTIONS)
    assert isinstance(kp, Keypoints)
    n = len(kp)
    assert n == 2000  # the image has about 3200 SIFT keypoints at the default thresholds
    assert kp.xy.shape == (n, 2) and kp.xy.dtype == np.float64
    assert kp.scale.shape == (n,) and kp.orientation.shape == (n,)
    assert kp.descriptors.shape == (n, 128) and kp.descriptors.dtype == np.float32
    h, w = image.shape
    assert np.all((kp.xy >= -0.5) & (kp.xy <= [w - 0.5, h - 0.5]))
    assert np.all(kp.scale > 0)
    assert np.all((kp.orientation >= 0) & (kp.orientation < 2 * np.pi))
    small = detect_features(image, FeatureOptions(max_num_features=300))
    assert len(small) == 300


def test_strongest_kept_and_matches_opencv(image):
    """The kept keypoints are OpenCV's strongest by response, at OpenCV's positions, sizes and angles."""
    sift = cv2.SIFT_create(enable_precise_upscale=True)
    kps = sift.detect(image, None)
    kps = sorted(kps, key=lambda k: -k.response)[:300]
    ref = {(round(k.pt[0], 3), round(k.pt[1], 3), round(k.size / 2, 3), round(np.radians(k.angle) % (2 * np.pi), 3))
           for k in kps}
    kp = detect_features(image, FeatureOptions(max_num_features=300, root_sift=False))
    ours = {tuple(np.round(v, 3)) for v in np.column_stack([kp.xy, kp.scale, kp.orientation])}
    assert len(ours & ref) >= 295  # equal up to ties in response at the cut
    # Descriptors: OpenCV's, L2-normalised.
    _, d_cv = sift.compute(image, kps)
    order = {(round(k.pt[0], 3), round(k.pt[1], 3), round(k.angle, 2)): r for r, k in enumerate(kps)}
    hits = 0
    for x, y, a, d in zip(kp.xy[:, 0], kp.xy[:, 1], np.degrees(kp.orientation), kp.descriptors, strict=True):
        r = order.get((round(x, 3), round(y, 3), round(a % 360, 2)))
        if r is not None:
            np.testing.assert_allclose(d, d_cv[r] / np.linalg.norm(d_cv[r]), atol=1e-6)
            hits += 1
    assert hits >= 250


def test_root_sift_property(image):
    kp = detect_features(image, OPTIONS)
    d = kp.descriptors
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-5)
    assert np.all(d >= 0)
    # Squaring gives back an L1-normalised histogram: the RootSIFT of L2 SIFT is the same vector.
    np.testing.assert_allclose((d ** 2).sum(axis=1), 1.0, atol=1e-5)
    plain = detect_features(image, FeatureOptions(max_num_features=2000, root_sift=False))
    np.testing.assert_allclose(np.linalg.norm(plain.descriptors, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(normalize_descriptors(plain.descriptors, root_sift=True), d, atol=1e-5)
    np.testing.assert_array_equal(plain.xy, kp.xy)


def test_upright_merges_orientations(image):
    kp = detect_features(image, FeatureOptions(max_num_features=100000, upright=True))
    full = detect_features(image, FeatureOptions(max_num_features=100000))
    assert np.all(kp.orientation == 0)
    # One keypoint per location: SIFT's orientation copies are merged.
    assert len(np.unique(np.column_stack([kp.xy, kp.scale]), axis=0)) == len(kp)
    assert len(np.unique(np.column_stack([full.xy, full.scale]), axis=0)) == len(kp) < len(full)
    np.testing.assert_allclose(np.linalg.norm(kp.descriptors, axis=1), 1.0, atol=1e-5)


def test_half_turn_equivariance(image):
    """Turning the image by 180° maps (x, y) to (w − 1 − x, h − 1 − y) in the package's pixel convention: the
    keypoints follow to a small fraction of a pixel, their orientations turn by π and descriptors stay the same."""
    opts = FeatureOptions(max_num_features=100000)
    kp = detect_features(image, opts)
    kr = detect_features(np.ascontiguousarray(image[::-1, ::-1]), opts)
    h, w = image.shape
    mapped = np.column_stack([w - 1 - kp.xy[:, 0], h - 1 - kp.xy[:, 1]])
    dist = np.linalg.norm(mapped[:, None] - kr.xy[None], axis=2)
    j = dist.argmin(axis=1)
    near = dist[np.arange(len(kp)), j] < 0.05
    assert near.mean() > 0.8  # measured 91 %; with OpenCV's default upscaling 0.1 %, all off by (0.5, 0.5)
    turn = np.mod(kr.orientation[j[near]] - kp.orientation[near], 2 * np.pi)
    assert np.median(np.abs(turn - np.pi)) < 1e-3
    same = np.einsum("ij,ij->i", kp.descriptors[near], kr.descriptors[j[near]])
    assert np.median(same) > 0.99


def test_empty_and_blank_images():
    assert len(detect_features(np.zeros((0, 0), np.uint8))) == 0
    blank = detect_features(np.full((64, 64), 128, np.uint8))
    assert len(blank) == 0 and blank.descriptors.shape == (0, 128)


def test_bad_input(image):
    with pytest.raises(ValueError, match="uint8"):
        detect_features(image.astype(np.float32))
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        detect_features(np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(TypeError):
        detect_features(image, {"max_num_features": 10})
    for bad in (dict(max_num_features=0), dict(max_num_features=2.5), dict(root_sift=1), dict(peak_threshold=-1),
                dict(edge_threshold=0), dict(sigma=float("nan")), dict(num_octave_layers=0),
                dict(precise_upscale=None)):
        with pytest.raises(ValueError):
            FeatureOptions(**bad).check()
    with pytest.raises(ValueError, match="descriptors"):
        Keypoints(np.zeros((2, 2)), np.zeros(2), np.zeros(2), np.zeros((3, 128)))


def test_cache_key_changes_with_options():
    assert FeatureOptions().cache_key() == FeatureOptions().cache_key()
    assert FeatureOptions().cache_key() != FeatureOptions(upright=True).cache_key()
    assert FeatureOptions().cache_key() != FeatureOptions(max_num_features=100).cache_key()


# --- COLMAP-like thresholds, the adaptive threshold, detection on a shrunk copy ----------------------------------

SAMPLE = Path(__file__).resolve().parents[2] / "data" / "unityhall"


@pytest.fixture(scope="module")
def sample() -> np.ndarray:
    return read_image(SAMPLE / "1.png")


def _set(kp: Keypoints) -> set:
    return {tuple(np.round(v, 3)) for v in np.column_stack([kp.xy, kp.scale, kp.orientation])}


def test_defaults_follow_colmap():
    o = FeatureOptions()
    # COLMAP: peak_threshold 0.02 / octave_resolution on [0, 1] intensities; OpenCV divides by nOctaveLayers.
    assert o.num_octave_layers == 3 and o.peak_threshold / o.num_octave_layers == pytest.approx(0.02 / 3)
    assert o.edge_threshold == 10 and o.max_num_features == 8192 and o.max_image_size == 3200


def test_one_pass_equals_detect_then_compute(sample):
    """detectAndCompute with OpenCV's own cut gives the strongest keypoints and the descriptors that a separate
    compute() would."""
    kp = detect_features(sample, FeatureOptions(max_num_features=1500, root_sift=False))
    sift = cv2.SIFT_create(contrastThreshold=0.02, enable_precise_upscale=True)
    ref = sorted(sift.detect(sample, None), key=lambda k: -k.response)[:1500]
    ref, desc = sift.compute(sample, ref)
    assert len(kp) == 1500
    angles = np.degrees(kp.orientation)
    ours = {(round(x, 3), round(y, 3), round(a % 360, 2)): d
            for (x, y), a, d in zip(kp.xy, angles, kp.descriptors, strict=True)}
    hits = 0
    for k, d in zip(ref, desc, strict=True):
        mine = ours.get((round(k.pt[0], 3), round(k.pt[1], 3), round(k.angle % 360, 2)))
        if mine is not None:
            hits += 1
            np.testing.assert_allclose(mine, d / np.linalg.norm(d), atol=1e-6)
    assert hits >= 1490  # the same up to ties in response at the cut


def test_adaptive_threshold_on_low_contrast(sample):
    """A quarter of the contrast: too few keypoints at 0.02, so the threshold halves until there are enough, and
    the keypoints are the ones a detection at that threshold gives."""
    dim = (sample.astype(np.float32) * 0.25 + 96).astype(np.uint8)
    fixed = detect_features(dim, FeatureOptions(min_num_features=0))
    assert len(fixed) < 1500
    adaptive = detect_features(dim, FeatureOptions(min_num_features=1500))
    assert len(adaptive) >= 1500
    chosen = next(t for t in (0.01, 0.005, 0.0025)
                  if len(detect_features(dim, FeatureOptions(peak_threshold=t, min_num_features=0))) >= 1500)
    direct = detect_features(dim, FeatureOptions(peak_threshold=chosen, min_num_features=0))
    assert _set(adaptive) == _set(direct)
    np.testing.assert_allclose(adaptive.descriptors, direct.descriptors, atol=1e-6)
    # The floor bounds the lowering: never below min_peak_threshold.
    floor = detect_features(dim, FeatureOptions(min_num_features=10 ** 6, min_peak_threshold=0.01))
    assert _set(floor) == _set(detect_features(dim, FeatureOptions(peak_threshold=0.01, min_num_features=0)))
    # Upright takes the same route.
    up = detect_features(dim, FeatureOptions(min_num_features=1500, upright=True))
    assert len(up) >= 1500 and np.all(up.orientation == 0)


def test_max_image_size_maps_keypoints_to_full_resolution(sample):
    h, w = sample.shape
    shrunk = cv2.resize(sample, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    kp = detect_features(sample, FeatureOptions(max_image_size=w // 2))
    ref = detect_features(shrunk, FeatureOptions(max_image_size=None))
    np.testing.assert_allclose(kp.xy, (ref.xy + 0.5) * 2 - 0.5, atol=1e-9)
    np.testing.assert_allclose(kp.scale, ref.scale * 2)
    np.testing.assert_array_equal(kp.descriptors, ref.descriptors)
    assert len(detect_features(sample, FeatureOptions(max_image_size=w))) > len(kp)  # no shrinking at the limit


def test_max_image_size_keeps_the_pixel_convention(sample):
    """Each pixel doubled into 2 × 2 and detected at the original size: area averaging gives back the original, so
    the keypoints are the original's, at x_big = 2x + 0.5 (the centre of the top-left pixel at 0)."""
    w = sample.shape[1]
    big = np.repeat(np.repeat(sample, 2, axis=0), 2, axis=1)
    kp = detect_features(big, FeatureOptions(max_image_size=w))
    ref = detect_features(sample)
    np.testing.assert_allclose(kp.xy, 2 * ref.xy + 0.5, atol=1e-9)
    np.testing.assert_allclose(kp.scale, 2 * ref.scale)
    np.testing.assert_array_equal(kp.descriptors, ref.descriptors)


def test_new_options_are_checked_and_keyed():
    for bad in (dict(min_num_features=-1), dict(min_num_features=1.5), dict(max_image_size=0),
                dict(max_image_size=100.0), dict(min_peak_threshold=0), dict(min_peak_threshold=float("inf"))):
        with pytest.raises(ValueError):
            FeatureOptions(**bad).check()
    keys = {FeatureOptions(**o).cache_key() for o in (dict(), dict(max_image_size=1600), dict(max_image_size=None),
                                                       dict(min_num_features=0), dict(peak_threshold=0.04),
                                                       dict(min_peak_threshold=0.005))}
    assert len(keys) == 6
