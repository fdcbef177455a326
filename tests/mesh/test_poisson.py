"""raybundle.mesh.poisson: screened Poisson on sampled sphere, box and torus against their exact surfaces."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.errors import DegenerateConfigurationError
from raybundle.mesh import (
    PoissonOptions,
    chamfer_distance,
    estimate_normals,
    is_watertight,
    normal_consistency,
    poisson,
)
from raybundle.mesh.postprocess import to_open3d
from raybundle.synthetic import sample_surface
from raybundle.synthetic.surfaces import surface_normals

FAST = PoissonOptions(depth=7)


def _truth(sample, n=30000):
    x, normals = sample.surface.sample(n, np.random.default_rng(99))
    return x, normals


@pytest.fixture(scope="module", params=["sphere", "box", "torus"])
def noisy(request):
    s = sample_surface(request.param, 3000, noise=0.005, seed=2)
    return s, poisson(s.points, s.normals, options=FAST)


def test_poisson_is_close_watertight_and_outward(noisy):
    s, result = noisy
    mesh = result.mesh
    truth, truth_normals = _truth(s)
    d = chamfer_distance(mesh, truth, 20000)
    assert d.chamfer < 0.01, d  # surfaces of size ~1, noise σ = 0.005
    assert np.abs(s.surface.sdf(mesh.vertices)).max() < 0.05
    assert normal_consistency(mesh, truth, truth_normals, 20000) > 0.95
    assert is_watertight(mesh)
    o3d_mesh = to_open3d(mesh)  # Open3D's own checks, independent of ours
    assert o3d_mesh.is_edge_manifold(allow_boundary_edges=False) and o3d_mesh.is_vertex_manifold()
    assert mesh.signed_volume() == pytest.approx(s.surface.volume(), rel=0.05)
    assert result.method == "poisson" and result.stats["faces"] == mesh.num_faces


def test_estimated_normals_face_the_cameras():
    s = sample_surface("torus", 3000, noise=0.003, seed=4)
    n = estimate_normals(s.points, 20, s.camera_centers, s.visibility)
    cos = np.einsum("ij,ij->i", n, surface_normals(s.surface, s.points))
    assert np.median(cos) > 0.98 and (cos > 0).mean() > 0.99
    result = poisson(s.points, None, options=FAST, cameras=s.camera_centers, visibility=s.visibility)
    truth, truth_normals = _truth(s)
    assert result.stats["normals_estimated"]
    assert normal_consistency(result.mesh, truth, truth_normals, 20000) > 0.9
    assert chamfer_distance(result.mesh, truth, 20000).chamfer < 0.01


def test_normals_without_cameras_point_away_from_the_centroid():
    s = sample_surface("sphere", 2000, seed=5)
    n = estimate_normals(s.points, 20)
    assert (np.einsum("ij,ij->i", n, s.normals) > 0.9).mean() > 0.98


def test_trim_opens_the_surface_and_colours_come_from_the_nearest_points():
    s = sample_surface("sphere", 3000, noise=0.002, seed=6)
    colors = np.where(s.points[:, :1] > 0, [[255, 0, 0]], [[0, 0, 255]]).astype(np.uint8)
    full = poisson(s.points, s.normals, colors, FAST).mesh
    trimmed = poisson(s.points, s.normals, colors, PoissonOptions(depth=7, trim=0.2)).mesh
    assert trimmed.num_faces < 0.9 * full.num_faces and not is_watertight(trimmed)
    far = np.abs(full.vertices[:, 0]) > 0.25  # the unseen poles have no samples: their nearest lie further
    red = full.colors[far, 0] == 255
    np.testing.assert_array_equal(red, full.vertices[far, 0] > 0)


def test_bad_input_gives_clear_errors():
    with pytest.raises(ValueError, match="empty"):
        poisson(np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(DegenerateConfigurationError, match="3 distinct"):
        poisson(np.eye(3), np.eye(3))
    plane = np.column_stack([np.random.default_rng(0).uniform(size=(50, 2)), np.zeros(50)])
    with pytest.raises(DegenerateConfigurationError, match="one plane"):
        poisson(plane, np.tile([0, 0, 1.0], (50, 1)))
    s = sample_surface("sphere", 200, seed=1)
    with pytest.raises(ValueError, match="zero vector"):
        poisson(s.points, np.zeros_like(s.points))
    for bad in ({"depth": 0}, {"trim": 1.0}, {"point_weight": -1.0}, {"threads": 0}):
        with pytest.raises(ValueError):
            PoissonOptions(**bad).check()
