"""The filter's sparse largest-triangulation-angle against the dense one of ``geometry.triangulation``."""

import numpy as np

from raybundle.geometry.triangulation import triangulation_angle
from raybundle.sfm.filter import largest_ray_angles


def test_largest_ray_angles_match_the_dense_computation():
    rng = np.random.default_rng(0)
    centers = rng.normal(size=(12, 3))
    X = rng.normal(size=(300, 3)) * 5
    observed = rng.random((12, 300)) < 0.3
    views, points = np.nonzero(observed)
    sparse = largest_ray_angles(centers[views], X, points)
    np.testing.assert_allclose(sparse, triangulation_angle(centers, X, observed), atol=1e-12)
    assert np.all(sparse[observed.sum(axis=0) < 2] == 0.0)
    assert largest_ray_angles(np.zeros((0, 3)), X[:2], np.zeros(0, np.int64)).tolist() == [0.0, 0.0]
