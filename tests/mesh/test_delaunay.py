"""raybundle.mesh.delaunay: visibility carving on sampled surfaces with outliers, against their exact surfaces."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.errors import DegenerateConfigurationError
from raybundle.mesh import (
    DelaunayOptions,
    chamfer_distance,
    delaunay,
    merge_on_grid,
    normal_consistency,
    point_to_mesh_distance,
)
from raybundle.scene import PointVisibility
from raybundle.synthetic import sample_surface


@pytest.fixture(scope="module", params=["sphere", "torus"])
def carved(request):
    s = sample_surface(request.param, 2500, noise=0.004, outlier_fraction=0.03, seed=7)
    return s, delaunay(s.points, s.visibility, s.camera_centers)


def test_surface_is_close_outward_and_ignores_outliers(carved):
    s, result = carved
    mesh = result.mesh
    truth, truth_normals = s.surface.sample(30000, np.random.default_rng(3))
    d = chamfer_distance(mesh, truth, 20000)
    assert d.chamfer < 0.012, d
    assert normal_consistency(mesh, truth, truth_normals, 20000) > 0.95
    assert mesh.signed_volume() == pytest.approx(s.surface.volume(), rel=0.1)
    # Outlier rejection: the outliers (at least 0.1 off the surface) are carved away, not meshed.
    assert s.is_outlier.sum() >= 60
    assert (point_to_mesh_distance(mesh, s.points[s.is_outlier]) > 0.05).mean() > 0.95
    assert (np.abs(s.surface.sdf(mesh.vertices)) < 0.03).mean() > 0.99
    assert result.stats["rays_stopped_early"] <= 0.01 * result.stats["rays"]


def test_merge_on_grid_averages_and_unites_visibility():
    x = np.array([[0.01, 0.01, 0.01], [0.02, 0.03, 0.01], [0.51, 0.0, 0.0]])
    vis = PointVisibility.from_lists([[0, 2], [1, 2], [3]])
    colors = np.array([[0, 0, 0], [100, 50, 20], [9, 9, 9]], dtype=np.uint8)
    merged, mcolors, mvis, cell = merge_on_grid(x, 0.1, vis, colors)
    assert len(merged) == 2 and cell[0] == cell[1] != cell[2]
    np.testing.assert_allclose(merged[cell[0]], x[:2].mean(axis=0))
    assert mcolors[cell[0]].tolist() == [50, 25, 10]
    assert mvis[cell[0]].tolist() == [0, 1, 2] and mvis[cell[2]].tolist() == [3]


def test_bad_input_gives_clear_errors():
    cams = np.array([[3.0, 0, 0], [0, 3.0, 0]])
    with pytest.raises(ValueError, match="empty"):
        delaunay(np.zeros((0, 3)), PointVisibility([0], []), cams)
    with pytest.raises(DegenerateConfigurationError, match="distinct"):
        delaunay(np.eye(3), PointVisibility.from_lists([[0]] * 3), cams)
    plane = np.column_stack([np.random.default_rng(0).uniform(size=(80, 2)), np.zeros(80)])
    with pytest.raises(DegenerateConfigurationError, match="one plane"):
        delaunay(plane, PointVisibility.from_lists([[0, 1]] * 80), cams)
    s = sample_surface("sphere", 300, seed=1)
    with pytest.raises(ValueError, match="visibility lists"):
        delaunay(s.points[:-1], s.visibility, s.camera_centers)
    with pytest.raises(ValueError, match="cameras"):
        delaunay(s.points, s.visibility, s.camera_centers[:2])
    with pytest.raises(TypeError, match="PointVisibility"):
        delaunay(s.points, [[0]] * len(s.points), s.camera_centers)
    for bad in ({"voxel_size": -1.0}, {"smoothness": -1.0}, {"min_component_fraction": 2.0}, {"sigma": 0.0}):
        with pytest.raises(ValueError):
            DelaunayOptions(**bad).check()
