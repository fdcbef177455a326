"""raybundle.mesh.postprocess: decimation, smoothing and component removal on spheres."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.mesh import PostprocessOptions, chamfer_distance, decimate, postprocess, remove_small_components, smooth
from raybundle.mesh.postprocess import from_open3d
from raybundle.scene import Mesh

o3d = pytest.importorskip("open3d")


def _sphere(radius=1.0, resolution=40, centre=(0.0, 0.0, 0.0)):
    m = from_open3d(o3d.geometry.TriangleMesh.create_sphere(radius, resolution))
    return Mesh(m.vertices + np.asarray(centre), m.faces, np.full((m.num_vertices, 3), 128, np.uint8))


def test_decimate_keeps_the_shape_and_the_colours():
    sphere = _sphere()
    small = decimate(sphere, 500)
    assert 0 < small.num_faces <= 500 < sphere.num_faces
    assert small.colors is not None and np.all(small.colors == 128)
    assert chamfer_distance(small, sphere.vertices, 20000).chamfer < 0.03
    with pytest.raises(ValueError, match="target_faces"):
        decimate(sphere, 0)


def test_taubin_removes_noise_without_shrinking_laplacian_shrinks():
    sphere = _sphere(resolution=30)
    rng = np.random.default_rng(0)
    noisy = Mesh(sphere.vertices * (1 + 0.02 * rng.normal(size=(sphere.num_vertices, 1))), sphere.faces)
    before = np.std(np.linalg.norm(noisy.vertices, axis=1))
    taubin = smooth(noisy, "taubin", 20)
    laplacian = smooth(noisy, "laplacian", 20)
    assert np.std(np.linalg.norm(taubin.vertices, axis=1)) < 0.5 * before
    assert abs(taubin.signed_volume() - noisy.signed_volume()) < abs(laplacian.signed_volume() - noisy.signed_volume())
    with pytest.raises(ValueError, match="unknown smoothing"):
        smooth(noisy, "bilateral")


def test_small_components_go_large_ones_stay():
    big, tiny = _sphere(), _sphere(0.05, 5, (3.0, 0.0, 0.0))
    both = Mesh(
        np.vstack([big.vertices, tiny.vertices]),
        np.vstack([big.faces, tiny.faces + big.num_vertices]),
        np.vstack([big.colors, tiny.colors]),
    )
    kept = remove_small_components(both, 0.1)
    assert kept.num_faces == big.num_faces and kept.num_vertices == big.num_vertices
    assert remove_small_components(both, 0.0).num_faces == both.num_faces
    out = postprocess(both, PostprocessOptions(min_component_fraction=0.1, smoothing="taubin", target_faces=800))
    assert out.num_faces <= 800 and np.linalg.norm(out.vertices, axis=1).max() < 1.1
    with pytest.raises(ValueError):
        PostprocessOptions(smoothing="none").check()
