"""Tests for raybundle.features.verify: verification of real pairs (Unity Hall, Leuven), match_images, MatchGraph."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from raybundle.camera.camera import Camera
from raybundle.features.detect import FeatureOptions
from raybundle.features.extract import extract_features
from raybundle.features.match import MatchOptions, match_descriptors
from raybundle.features.pairs import exhaustive_pairs
from raybundle.features.verify import (
    MatchGraph,
    MatchGraphStatistics,
    MatchImagesOptions,
    VerifiedPair,
    match_images,
    verify_pairs,
)
from raybundle.geometry.rotation import angle_between
from raybundle.geometry.two_view import TwoViewConfiguration, TwoViewOptions
from raybundle.scene.keypoints import Keypoints

OPTIONS = FeatureOptions(max_num_features=2000)
# H's RANSAC runs to max_iterations on non-planar pairs; fewer keep the multi-pair tests fast.
FAST = MatchImagesOptions(two_view=TwoViewOptions(max_iterations=1000))


@pytest.fixture(scope="module")
def unity(repo_data):
    folder = repo_data / "unityhall"
    fs = extract_features([str(folder / f"{k}.png") for k in (1, 2, 3)], OPTIONS)
    K = np.loadtxt(folder / "calibration.txt")
    cam = Camera("PINHOLE", [K[0, 0], K[1, 1], K[0, 2], K[1, 2]], 800, 600)
    return fs, cam, K


def test_unity_hall_pair_1_2(unity):
    fs, cam, K = unity
    m = match_descriptors(fs[0].keypoints.descriptors, fs[1].keypoints.descriptors)
    out = verify_pairs(fs, {(0, 1): m}, cameras=[cam] * 3)
    assert list(out) == [(0, 1)]
    r = out[(0, 1)]
    assert isinstance(r, VerifiedPair) and (r.image1, r.image2) == (0, 1)
    assert r.configuration in (TwoViewConfiguration.CALIBRATED, TwoViewConfiguration.UNCALIBRATED), r.message
    assert r.num_inliers >= 100  # measured 362 of 429 matches, CALIBRATED
    assert r.num_matches == len(m) and r.is_verified
    assert r.matches.shape == (r.num_inliers, 2) and r.matches.dtype == np.int64
    assert set(map(tuple, r.matches.tolist())) <= set(map(tuple, m.tolist()))
    np.testing.assert_array_equal(r.matches, m[r.geometry.inlier_mask])
    # The pose against OpenCV's on the same matches.
    x1, x2 = fs[0].keypoints.xy[m[:, 0]], fs[1].keypoints.xy[m[:, 1]]
    E, mask = cv2.findEssentialMat(x1, x2, K, cv2.RANSAC, 0.999, 1.0)
    _, R_cv, t_cv, _ = cv2.recoverPose(E, x1, x2, K, mask=mask)
    if r.configuration is TwoViewConfiguration.CALIBRATED:
        assert np.degrees(angle_between(r.cam2_from_cam1.rotation, R_cv)) < 2.0
        cos = float(r.cam2_from_cam1.translation @ t_cv.ravel()) / np.linalg.norm(t_cv)
        assert np.degrees(np.arccos(min(cos, 1.0))) < 10.0
    # Without cameras: F and H only, never CALIBRATED.
    un = verify_pairs([im.keypoints for im in fs.images], {(0, 1): m})[(0, 1)]
    assert un.configuration is TwoViewConfiguration.UNCALIBRATED and un.cam2_from_cam1 is None
    assert un.num_inliers >= 100


def test_leuven_pair_is_calibrated(test_data):
    folder = test_data / "opencv_samples_leuven_pair"
    lines = (folder / "essential_mat_data.txt").read_text().split("\n")
    K = np.array([[float(v) for v in line.split()] for line in lines[2:5]])
    graph = match_images(extract_features([str(folder / lines[0]), str(folder / lines[1])], OPTIONS),
                         [[0, 1]], cameras=[Camera("PINHOLE", [K[0, 0], K[1, 1], K[0, 2], K[1, 2]], 751, 563)] * 2)
    assert (0, 1) in graph and (1, 0) in graph
    pair = graph.pairs[(0, 1)]
    assert pair.configuration is TwoViewConfiguration.CALIBRATED, pair.message
    assert pair.num_inliers > 150  # measured 213 of 249


def test_match_images_graph_and_statistics(unity):
    fs, cam, _ = unity
    seen = []
    graph = match_images(fs, exhaustive_pairs(3), FAST, cameras=[cam] * 3,
                         progress=lambda d, t: seen.append((d, t)))
    assert isinstance(graph, MatchGraph) and graph.num_images == 3
    assert seen == [(1, 3), (2, 3), (3, 3)]
    assert list(graph.pairs) == [(0, 1), (0, 2), (1, 2)] and graph.rejected == {}
    for (i, j), p in graph.pairs.items():
        assert (p.image1, p.image2) == (i, j) and p.num_inliers >= 15
        assert p.matches[:, 0].max() < len(fs[i].keypoints) and p.matches[:, 1].max() < len(fs[j].keypoints)
    np.testing.assert_array_equal(graph.matches_between(2, 0), graph.pairs[(0, 2)].matches[:, ::-1])
    assert graph.neighbours(1) == [0, 2]
    inlier_matches = graph.inlier_matches()
    assert list(inlier_matches) == list(graph.pairs)
    assert all(inlier_matches[k] is p.matches for k, p in graph.pairs.items())
    assert fs.num_keypoints == [len(im.keypoints) for im in fs.images]
    stats = graph.statistics()
    assert isinstance(stats, MatchGraphStatistics)
    inl = sorted(p.num_inliers for p in graph.pairs.values())
    assert (stats.inliers_min, stats.inliers_median, stats.inliers_max) == (inl[0], inl[1], inl[2])
    assert stats.num_pairs_tried == stats.num_pairs_verified == 3
    assert sum(stats.configurations.values()) == 3
    assert stats.component_sizes == [3] and stats.num_components == 1
    np.testing.assert_array_equal(stats.degree, [2, 2, 2])
    json.dumps(stats.to_dict())
    assert "3 of 3 pairs verified" in stats.brief_report()


def test_parallel_equals_serial(unity):
    fs, cam, _ = unity
    pairs = [[1, 0], [1, 2]]  # (1, 0) is put in order
    ser = match_images(fs, pairs, FAST, cameras=[cam] * 3)
    par = match_images(fs, pairs, FAST, cameras=[cam] * 3, num_workers=2)
    assert list(ser.pairs) == list(par.pairs) == [(0, 1), (1, 2)]
    for key, p in ser.pairs.items():
        assert p.configuration is par.pairs[key].configuration
        np.testing.assert_array_equal(p.matches, par.pairs[key].matches)


def test_unrelated_images_are_rejected():
    rng = np.random.default_rng(0)

    def random_keypoints(n):
        d = rng.random((n, 128)).astype(np.float32)
        return Keypoints(rng.random((n, 2)) * 500, np.ones(n), np.zeros(n), d / np.linalg.norm(d, axis=1)[:, None])

    kps = [random_keypoints(200) for _ in range(3)]
    graph = match_images(kps, exhaustive_pairs(3), MatchImagesOptions(match=MatchOptions(ratio=0.6)))
    assert graph.pairs == {} and set(graph.rejected) == {(0, 1), (0, 2), (1, 2)}
    assert all("too few matches" in msg for msg in graph.rejected.values())
    stats = graph.statistics()
    assert stats.num_pairs_verified == 0 and stats.configurations["degenerate"] == 3
    assert stats.component_sizes == [1, 1, 1] and (stats.inliers_min, stats.inliers_max) == (0, 0)
    # Matches given directly go through RANSAC and fail there (random positions have no geometry).
    m = np.column_stack([np.arange(100), rng.permutation(200)[:100]])
    r = verify_pairs(kps, {(0, 1): m}, options=TwoViewOptions(max_iterations=300))[(0, 1)]
    assert r.configuration is TwoViewConfiguration.DEGENERATE and r.num_inliers == 0 and not r.is_verified


def test_graph_statistics_by_hand():
    def pair(i, j, k, config=TwoViewConfiguration.CALIBRATED):
        return VerifiedPair(i, j, np.zeros((k, 2), np.int64), config, k, None, None)

    graph = MatchGraph(6, {(0, 1): pair(0, 1, 10), (1, 2): pair(1, 2, 30, TwoViewConfiguration.PLANAR),
                           (3, 4): pair(3, 4, 20)}, {(2, 5): "too few matches"})
    stats = graph.statistics()
    assert stats.component_sizes == [3, 2, 1]
    np.testing.assert_array_equal(stats.degree, [1, 2, 1, 1, 1, 0])
    assert (stats.inliers_min, stats.inliers_median, stats.inliers_max) == (10, 20.0, 30)
    assert stats.configurations == {"calibrated": 2, "uncalibrated": 0, "planar": 1, "panoramic": 0,
                                    "degenerate": 1}
    assert stats.num_pairs_tried == 4
    assert [c.tolist() for c in graph.connected_components()] == [[0, 1, 2], [3, 4], [5]]
    assert graph.matches_between(0, 5).shape == (0, 2)


def test_bad_input(unity):
    fs, cam, _ = unity
    with pytest.raises(ValueError, match="itself"):
        match_images(fs, [[1, 1]])
    with pytest.raises(ValueError, match="out of range"):
        match_images(fs, [[0, 3]])
    with pytest.raises(ValueError, match="twice"):
        match_images(fs, [[0, 1], [1, 0]])
    with pytest.raises(ValueError, match="pairs must have shape"):
        match_images(fs, [0, 1])
    with pytest.raises(ValueError, match="one entry per image"):
        match_images(fs, [[0, 1]], cameras=[cam])
    with pytest.raises(TypeError):
        match_images(fs, [[0, 1]], cameras=[cam, "K", cam])
    with pytest.raises(TypeError):
        match_images(fs, [[0, 1]], MatchOptions())
    with pytest.raises(ValueError, match="num_workers"):
        match_images(fs, [[0, 1]], num_workers=0)
    with pytest.raises(ValueError, match="min_num_matches"):
        MatchImagesOptions(min_num_matches=-1).check()
    with pytest.raises(ValueError, match="ratio"):
        MatchImagesOptions(match=MatchOptions(ratio=2.0)).check()
    with pytest.raises(ValueError, match="out of range"):
        verify_pairs(fs, {(0, 1): [[0, 5000]]})
    with pytest.raises(ValueError, match="different images"):
        verify_pairs(fs, {(0, 7): [[0, 0]]})
    with pytest.raises(TypeError):
        verify_pairs(["not keypoints"], {})


def test_match_images_prefilter_gives_the_brute_force_matches(unity):
    """match_images prepares each image once on one basis for the whole set (the prefiltered search runs at these
    2000 keypoints); its putative matches are the brute-force ones, pair by pair."""
    fs, _, _ = unity
    opts = MatchImagesOptions(two_view=TwoViewOptions(max_iterations=200), min_num_matches=10 ** 6)
    graph = match_images(fs, exhaustive_pairs(3), opts)
    exact = MatchOptions(prefilter_dim=0)
    for (i, j), message in graph.rejected.items():  # every pair stops before verification: too few matches
        m = match_descriptors(fs[i].keypoints.descriptors, fs[j].keypoints.descriptors, exact)
        assert f"({len(m)} < " in message and len(m) > 100
    assert len(graph.rejected) == 3


def test_match_images_in_threads_gives_the_same_graph(unity):
    fs, cam, _ = unity
    opts = MatchImagesOptions(two_view=TwoViewOptions(max_iterations=300))
    one = match_images(fs, exhaustive_pairs(3), opts, cameras=[cam] * 3)
    two = match_images(fs, exhaustive_pairs(3), opts, cameras=[cam] * 3, num_threads=2)
    assert list(one.pairs) == list(two.pairs) and len(one.pairs) >= 2
    for p in one.pairs:
        np.testing.assert_array_equal(one.pairs[p].matches, two.pairs[p].matches)
    with pytest.raises(ValueError, match="num_threads"):
        match_images(fs, exhaustive_pairs(3), opts, num_threads=0)
