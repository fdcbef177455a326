"""The numba linear solvers (raybundle.geometry._dlt_kernels) behind fundamental_8point, essential_8point and
homography_dlt: the same matrices as OpenCV's normalised 8-point algorithm and as a LAPACK-SVD DLT, on noisy
correspondences of every size LO-RANSAC fits."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.errors import DegenerateConfigurationError
from raybundle.geometry.epipolar import fundamental_8point
from raybundle.geometry.homography import homography_dlt

cv2 = pytest.importorskip("cv2")


def _same(a: np.ndarray, b: np.ndarray) -> float:
    """Largest entry difference of two matrices up to scale and sign, relative to the largest entry."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    return min(np.abs(a - b).max(), np.abs(a + b).max())


def _lapack_dlt(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """The normalised DLT (H&Z Alg. 4.2) with numpy's SVD, for comparison."""
    def norm(x):
        c = x.mean(axis=0)
        s = np.sqrt(2) / np.mean(np.linalg.norm(x - c, axis=1))
        return (x - c) * s, np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1]])

    p, T1 = norm(x1)
    q, T2 = norm(x2)
    rows = []
    for (u, v), (a, b) in zip(p, q, strict=True):
        rows.append([0, 0, 0, -u, -v, -1, b * u, b * v, b])
        rows.append([u, v, 1, 0, 0, 0, -a * u, -a * v, -a])
    Hn = np.linalg.svd(np.array(rows))[2][-1].reshape(3, 3)
    return np.linalg.solve(T2, Hn @ T1)


@pytest.mark.parametrize("n", [8, 9, 35, 200])
def test_eight_point_matches_opencv(n):
    rng = np.random.default_rng(n)
    x1 = rng.uniform(0, 640, (n, 2))
    x2 = x1 + rng.normal(0, 15, (n, 2))
    F_cv, _ = cv2.findFundamentalMat(x1, x2, cv2.FM_8POINT)
    assert _same(fundamental_8point(x1, x2), F_cv) < 1e-5
    assert abs(np.linalg.det(fundamental_8point(x1, x2))) < 1e-12  # rank 2


@pytest.mark.parametrize("n", [5, 28, 300])
def test_homography_dlt_matches_the_lapack_dlt(n):
    rng = np.random.default_rng(100 + n)
    H = np.array([[1.1, 0.05, 20.0], [-0.03, 0.95, 10.0], [1e-4, -5e-5, 1.0]])
    x1 = rng.uniform(0, 640, (n, 2))
    h = np.column_stack([x1, np.ones(n)]) @ H.T
    x2 = h[:, :2] / h[:, 2:] + rng.normal(0, 1.0, (n, 2))
    ours = homography_dlt(x1, x2)
    assert _same(ours, _lapack_dlt(x1, x2)) < 1e-9
    if n < 20:
        return  # a handful of noisy points need not pin H down; the comparison above is the test there
    # And it maps the points: within the 1 px noise of the true homography's images.
    clean = h[:, :2] / h[:, 2:]
    mapped = np.column_stack([x1, np.ones(n)]) @ ours.T
    assert np.median(np.linalg.norm(mapped[:, :2] / mapped[:, 2:] - clean, axis=1)) < 1.5


def test_degenerate_inputs_are_named():
    rng = np.random.default_rng(7)
    x = rng.uniform(0, 100, (12, 2))
    line = np.column_stack([np.linspace(0, 100, 12), 3 + 0.5 * np.linspace(0, 100, 12)])
    with pytest.raises(DegenerateConfigurationError, match="x2: all points are collinear"):
        fundamental_8point(x, line)
    with pytest.raises(DegenerateConfigurationError, match="x1: all points coincide"):
        fundamental_8point(np.full((12, 2), 5.0), x)
    with pytest.raises(DegenerateConfigurationError, match="x2: all points coincide"):
        homography_dlt(x, np.full((12, 2), 5.0))
    with pytest.raises(DegenerateConfigurationError, match="unique homography"):
        homography_dlt(line, line + 1.0)
