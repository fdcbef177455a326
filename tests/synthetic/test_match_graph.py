"""Synthetic match graphs: matches link keypoints of one true point, relative poses agree with the truth."""

import numpy as np
import pytest

from raybundle.camera.projection import img_from_cam
from raybundle.geometry.rotation import angle_between
from raybundle.synthetic.match_graph import make_match_graph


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
