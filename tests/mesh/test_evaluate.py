"""raybundle.mesh.evaluate: distances, Chamfer, normal consistency, watertightness and silhouettes against closed
forms."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.geometry.rigid import Rigid3
from raybundle.mesh import (
    chamfer_distance,
    is_watertight,
    normal_consistency,
    point_to_mesh_distance,
    sample_points,
    silhouette,
    silhouette_iou,
)
from raybundle.mesh.postprocess import from_open3d
from raybundle.scene import Mesh

o3d = pytest.importorskip("open3d")

CUBE_V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
CUBE_F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                   [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])  # fmt: skip


def test_watertight_cube_and_broken_ones():
    assert is_watertight(Mesh(CUBE_V, CUBE_F))
    assert not is_watertight(Mesh(CUBE_V, CUBE_F[1:]))  # a hole
    flipped = CUBE_F.copy()
    flipped[0] = flipped[0, ::-1]
    assert not is_watertight(Mesh(CUBE_V, flipped))  # one face turned inside out


def test_distances_to_a_square():
    square = Mesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    points = np.array([[0.5, 0.5, 0.3], [0.2, 0.7, -0.1], [2.0, 0.5, 0.0], [2.0, 2.0, 1.0]])
    np.testing.assert_allclose(point_to_mesh_distance(square, points), [0.3, 0.1, 1.0, np.sqrt(3.0)], atol=1e-6)
    x, n = sample_points(square, 5000)
    assert np.all((x >= 0) & (x <= 1)) and np.allclose(x[:, 2], 0) and np.allclose(n, [0, 0, 1])
    assert abs(x[:, 0].mean() - 0.5) < 0.02 and abs(x[:, 1].mean() - 0.5) < 0.02  # uniform over the area


def test_chamfer_and_normal_consistency_of_a_sphere():
    sphere = from_open3d(o3d.geometry.TriangleMesh.create_sphere(1.0, 40))
    x, _ = sample_points(sphere, 20000, seed=1)
    assert chamfer_distance(sphere, x, 10000).chamfer < 8e-3
    shifted = chamfer_distance(sphere, x * 1.1, 10000)
    assert shifted.completeness == pytest.approx(0.1, abs=5e-3)
    assert normal_consistency(sphere, x, x) > 0.99
    inside_out = Mesh(sphere.vertices, sphere.faces[:, ::-1])
    assert normal_consistency(inside_out, x, x) < -0.99


def test_silhouette_of_a_sphere_is_its_projected_disc():
    sphere = from_open3d(o3d.geometry.TriangleMesh.create_sphere(1.0, 80))
    f, w, h, d = 300.0, 240, 200, 4.0
    K = np.array([[f, 0, 119.5], [0, f, 99.5], [0, 0, 1]])
    pose = Rigid3(np.eye(3), np.array([0.0, 0.0, d]))  # the sphere straight ahead at depth d
    mask = silhouette(sphere, K, pose, w, h)
    radius = f * np.tan(np.arcsin(1.0 / d))  # the cone of rays tangent to the sphere
    u, v = np.meshgrid(np.arange(w) - 119.5, np.arange(h) - 99.5)
    disc = u**2 + v**2 <= radius**2
    assert silhouette_iou(mask, disc) > 0.97
    assert silhouette_iou(mask, np.zeros_like(mask)) == 0.0
    assert silhouette_iou(np.zeros((2, 2)), np.zeros((2, 2))) == 1.0
    with pytest.raises(ValueError, match="differ in shape"):
        silhouette_iou(mask, disc[:10])
