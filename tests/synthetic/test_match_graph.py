"""Synthetic match graphs: matches link keypoints of one true point, relative poses agree with the truth."""

import numpy as np
import pytest

from raybundle.camera.projection import img_from_cam
from raybundle.geometry.rotation import angle_between
from raybundle.synthetic.bundle import make_problem
from raybundle.synthetic.match_graph import keypoints_and_matches, make_match_graph


def test_matches_and_relative_poses_agree_with_the_truth():
    g = make_match_graph(10, points_per_image=60, rotation_noise_deg=0.0, noise_px=0.0, seed=1)
    assert g.num_images == 10 and len(g.keypoints) == 10
    for (i, j), m in g.matches.items():
        assert i < j and m.shape[1] == 2
        # Both keypoints back-project to rays that meet (epipolar constraint with the true relative pose).
        pose, _ = g.relative_poses[(i, j)]
        R = g.true_rotations[j] @ g.true_rotations[i].T
        assert angle_between(pose.rotation, R) < 1e-9
        fx, fy, cx, cy = g.camera.params
        x1 = np.column_stack([(g.keypoints[i][m[:, 0]] - [cx, cy]) / [fx, fy], np.ones(len(m))])
        x2 = np.column_stack([(g.keypoints[j][m[:, 1]] - [cx, cy]) / [fx, fy], np.ones(len(m))])
        t = pose.translation
        E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ pose.rotation
        assert np.max(np.abs(np.einsum("mi,ij,mj->m", x2, E, x1))) < 1e-9
    assert not g.outlier_pairs
    assert img_from_cam(g.camera, np.array([[0.0, 0.0, 1.0]])).uv.shape == (1, 2)


def test_outlier_pairs_get_random_rotations():
    g = make_match_graph(12, points_per_image=60, outlier_pair_fraction=0.3, seed=0)
    assert 0 < len(g.outlier_pairs) < len(g.relative_poses)
    for (i, j) in g.outlier_pairs:
        R = g.true_rotations[j] @ g.true_rotations[i].T
        assert angle_between(g.relative_poses[(i, j)][0].rotation, R) > np.radians(5)
    with pytest.raises(ValueError):
        make_match_graph(5, outlier_pair_fraction=1.0)


def test_keypoints_and_matches_pair_the_observations_of_one_point():
    scene = make_problem(num_cameras=6, num_points=300, seed=3)
    obs = scene.problem.observations
    keypoints, matches = keypoints_and_matches(obs, 6, np.random.default_rng(0), min_matches=10)
    point_of = []
    for i, kp in enumerate(keypoints):
        rows = np.flatnonzero(obs.image == i)
        assert kp.shape == (rows.size, 2)
        # Shuffled: each keypoint is one of the image's observations; find its point by position.
        row_of = {tuple(xy): r for r, xy in zip(rows.tolist(), obs.xy[rows].tolist(), strict=True)}
        point_of.append(np.array([obs.point[row_of[tuple(xy)]] for xy in kp.tolist()]))
    assert matches and all(i < j for i, j in matches)
    for (i, j), m in matches.items():
        assert len(m) >= 10
        np.testing.assert_array_equal(point_of[i][m[:, 0]], point_of[j][m[:, 1]])
        assert np.all(np.diff(point_of[i][m[:, 0]]) > 0)  # in the order of the point ids
        shared = np.intersect1d(point_of[i], point_of[j]).size
        assert len(m) == shared

