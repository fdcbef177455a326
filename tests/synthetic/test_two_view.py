"""The seeded two-view scenes: ground truth consistent with the correspondences."""

import numpy as np

from raybundle.synthetic.two_view import make_two_view_scene


def test_noise_free_scene_satisfies_the_epipolar_constraint():
    scene = make_two_view_scene(np.random.default_rng(0), n=50, baseline=2.0)
    h1 = np.column_stack([scene.x1, np.ones(50)])
    h2 = np.column_stack([scene.x2, np.ones(50)])
    F = scene.F / np.linalg.norm(scene.F)
    assert np.max(np.abs(np.einsum("ij,jk,ik->i", h2, F, h1))) < 1e-12
    assert abs(np.linalg.norm(scene.t) - 2.0) < 1e-12
    assert np.all(scene.points[:, 2] >= 4.0 - 1e-9) and np.all((scene.points @ scene.R.T + scene.t)[:, 2] > 0.5)
    np.testing.assert_allclose(np.einsum("ij,jk,ik->i", np.column_stack([scene.y2, np.ones(50)]), scene.E,
                                         np.column_stack([scene.y1, np.ones(50)])), 0.0, atol=1e-12)


def test_planar_scene_lies_on_its_plane_and_is_seeded():
    a = make_two_view_scene(np.random.default_rng(1), n=30, planar=True, noise=0.5)
    b = make_two_view_scene(np.random.default_rng(1), n=30, planar=True, noise=0.5)
    np.testing.assert_array_equal(a.x1, b.x1)
    X = a.points
    np.testing.assert_allclose(X[:, 2], 7.0 + 0.3 * X[:, 0] - 0.2 * X[:, 1], atol=1e-9)
