"""Tracks from pairwise matches: chaining, conflict resolution, bad input."""

import numpy as np
import pytest

from raybundle.sfm.tracks import build_tracks


def test_chains_matches_across_images():
    # keypoint 0 of image 0 ↔ 1 of image 1 ↔ 2 of image 2; a separate pair 1↔0 between images 0 and 1.
    matches = {(0, 1): np.array([[0, 1], [1, 0]]), (1, 2): np.array([[1, 2]])}
    tracks = build_tracks([2, 2, 3], matches)
    assert tracks.num_tracks == 2
    assert sorted(tracks.lengths.tolist()) == [2, 3]
    t = tracks.of_image(0)[0]
    images, kps = tracks.members(t)
    assert images.tolist() == [0, 1, 2] and kps.tolist() == [0, 1, 2]
    assert tracks.of_image(2).tolist()[:2] == [-1, -1]
    assert tracks.of_image(1)[0] == tracks.of_image(0)[1]
    assert tracks.num_conflicts == 0


def test_conflict_keeps_the_best_matched_keypoint_per_image():
    # Image 0's keypoints 0 and 1 both end up in one component through images 1 and 2.
    matches = {(0, 1): np.array([[0, 0]]), (0, 2): np.array([[0, 0], [1, 0]]), (1, 2): np.array([[0, 0]])}
    tracks = build_tracks([2, 1, 1], matches)
    assert tracks.num_tracks == 1 and tracks.num_conflicts == 1
    images, kps = tracks.members(0)
    assert images.tolist() == [0, 1, 2]
    assert kps.tolist() == [0, 0, 0]  # keypoint 0 of image 0 has 2 matches, keypoint 1 only 1
    assert tracks.of_image(0).tolist() == [0, -1]


def test_matches_random_graph_against_a_python_union_find():
    rng = np.random.default_rng(0)
    counts = [50, 40, 60, 30]
    matches = {}
    for i in range(4):
        for j in range(i + 1, 4):
            k = 25
            matches[(i, j)] = np.column_stack([rng.choice(counts[i], k, replace=False),
                                               rng.choice(counts[j], k, replace=False)])
    tracks = build_tracks(counts, matches)
    parent = {}

    def find(a):
        while parent.setdefault(a, a) != a:
            a = parent[a]
        return a

    for (i, j), m in matches.items():
        for a, b in m.tolist():
            parent[find((i, a))] = find((j, b))
    groups = {}
    for node in list(parent):
        groups.setdefault(find(node), set()).add(node)
    # Every track lies inside one unconstrained component and holds one keypoint per image ...
    track_of = {}
    for t in range(tracks.num_tracks):
        images, kps = tracks.members(t)
        assert len(set(images.tolist())) == len(images) >= 2
        roots = {find((int(i), int(k))) for i, k in zip(images, kps, strict=True)}
        assert len(roots) == 1
        track_of.update({(int(i), int(k)): t for i, k in zip(images, kps, strict=True)})

    # ... and every match left between two tracks (or a track and a lone keypoint) was refused for a reason:
    # joining them would put two keypoints of one image together.
    def images_of(node):
        if node not in track_of:
            return {node[0]}
        return set(tracks.members(track_of[node])[0].tolist())

    refused = 0
    for (i, j), m in matches.items():
        for a, b in m.tolist():
            na, nb = (i, a), (j, b)
            if track_of.get(na, na) != track_of.get(nb, nb) or (na not in track_of and nb not in track_of):
                assert images_of(na) & images_of(nb)
                refused += 1
    assert tracks.num_conflicts <= refused


@pytest.mark.parametrize("matches", [{(0, 0): np.array([[0, 1]])}, {(0, 3): np.array([[0, 0]])},
                                     {(0, 1): np.array([[0, 5]])}, {(0, 1): np.array([[-1, 0]])}])
def test_bad_matches_raise(matches):
    with pytest.raises(ValueError):
        build_tracks([2, 2], matches)


def test_no_matches_gives_no_tracks():
    tracks = build_tracks([3, 4], {})
    assert tracks.num_tracks == 0 and tracks.of_image(1).tolist() == [-1] * 4


def test_one_wrong_match_does_not_chain_two_tracks():
    # Two true tracks over images 0-1-2; one wrong match (image 2 → image 0) would join them into one track that
    # holds two keypoints of image 0.
    matches = {(0, 1): np.array([[0, 0], [1, 1], [2, 2]]), (1, 2): np.array([[0, 0], [1, 1], [2, 2]]),
               (0, 2): np.array([[1, 0]])}
    tracks = build_tracks([3, 3, 3], matches)
    assert tracks.num_tracks == 3 and tracks.num_conflicts == 1
    assert all(len(tracks.members(t)[0]) == 3 for t in range(3))
