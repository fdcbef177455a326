"""COLMAP dense files: our arrays read by pycolmap and theirs by us; fused PLY and visibility round trips."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.errors import InputError
from raybundle.io.colmap_dense import (
    read_array,
    read_fused_ply,
    read_visibility,
    write_array,
    write_fused_ply,
    write_visibility,
)

pycolmap = pytest.importorskip("pycolmap")


def test_depth_map_written_by_us_reads_in_pycolmap_and_back(tmp_path):
    rng = np.random.default_rng(0)
    depth = rng.uniform(1, 5, size=(7, 11)).astype(np.float32)
    path = tmp_path / "a.geometric.bin"
    write_array(path, depth)
    theirs = pycolmap.DepthMap()
    theirs.read(str(path))
    assert (theirs.width, theirs.height) == (11, 7)
    np.testing.assert_array_equal(theirs.to_array(), depth)
    np.testing.assert_array_equal(read_array(path), depth)


def test_maps_written_by_pycolmap_read_here(tmp_path):
    rng = np.random.default_rng(1)
    depth = rng.uniform(1, 5, size=(5, 9)).astype(np.float32)
    pycolmap.DepthMap.from_array(depth, 1.0, 5.0).write(str(tmp_path / "d.bin"))
    np.testing.assert_array_equal(read_array(tmp_path / "d.bin"), depth)


def test_normal_maps_share_colmaps_planar_layout(tmp_path):
    # COLMAP's Mat stores channel planes (Get(row, col, slice) reads data[slice·W·H + row·W + col]) and C++ tools
    # such as stereo_fusion read it so. pycolmap's NormalMap.to_array copies that buffer as if it were interleaved
    # (H, W, 3), so the pycolmap view of our planar file is the planes' bytes reshaped: check exactly that.
    rng = np.random.default_rng(1)
    normal = rng.normal(size=(5, 9, 3)).astype(np.float32)
    write_array(tmp_path / "ours.bin", normal)
    theirs = pycolmap.NormalMap()
    theirs.read(str(tmp_path / "ours.bin"))
    assert (theirs.width, theirs.height) == (9, 5)
    np.testing.assert_array_equal(theirs.to_array(), np.moveaxis(normal, -1, 0).reshape(5, 9, 3))
    theirs.write(str(tmp_path / "theirs.bin"))
    np.testing.assert_array_equal(read_array(tmp_path / "theirs.bin"), normal)


def test_documented_layout_width_height_channels_then_planes(tmp_path):
    a = np.arange(2 * 3 * 2, dtype=np.float32).reshape(2, 3, 2)
    write_array(tmp_path / "x.bin", a)
    raw = (tmp_path / "x.bin").read_bytes()
    assert raw.startswith(b"3&2&2&")
    body = np.frombuffer(raw[len(b"3&2&2&"):], dtype="<f4")
    np.testing.assert_array_equal(body, np.concatenate([a[:, :, 0].ravel(), a[:, :, 1].ravel()]))


def test_bad_arrays_are_named(tmp_path):
    (tmp_path / "short.bin").write_bytes(b"4&4&1&" + b"\0" * 12)
    with pytest.raises(InputError, match=r"short\.bin.*64 bytes"):
        read_array(tmp_path / "short.bin")
    (tmp_path / "junk.bin").write_bytes(b"hello world")
    with pytest.raises(InputError, match=r"junk\.bin"):
        read_array(tmp_path / "junk.bin")


def test_fused_ply_and_visibility_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(20, 3))
    nrm = rng.normal(size=(20, 3))
    col = rng.integers(0, 256, size=(20, 3))
    write_fused_ply(tmp_path / "fused.ply", pts, nrm, col)
    p, n, c = read_fused_ply(tmp_path / "fused.ply")
    np.testing.assert_allclose(p, pts, rtol=1e-6)
    np.testing.assert_allclose(n, nrm, rtol=1e-6)
    np.testing.assert_array_equal(c, col)
    vis = [rng.choice(10, size=rng.integers(1, 6), replace=False) for _ in range(20)]
    write_visibility(tmp_path / "fused.ply.vis", vis)
    back = read_visibility(tmp_path / "fused.ply.vis")
    assert len(back) == 20 and all(np.array_equal(a, b) for a, b in zip(vis, back, strict=True))
    # Open3D reads the cloud with its normals and colours (an independent PLY reader).
    o3d = pytest.importorskip("open3d")
    cloud = o3d.io.read_point_cloud(str(tmp_path / "fused.ply"))
    np.testing.assert_allclose(np.asarray(cloud.points), pts, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(cloud.normals), nrm, rtol=1e-6)
