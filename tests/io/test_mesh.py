"""raybundle.io.mesh: PLY and OBJ meshes read back by Open3D, fused.ply.vis round trips and bad files; read_ply's
normals."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.errors import InputError, MissingInputError
from raybundle.io.colmap_dense import read_visibility, write_visibility
from raybundle.io.mesh import write_mesh
from raybundle.io.ply import read_ply
from raybundle.scene import Mesh, PointVisibility

o3d = pytest.importorskip("open3d")


def _tetra(colors=True):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float) + 0.25
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    c = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [10, 20, 30]], dtype=np.uint8) if colors else None
    return Mesh(v, f, c)


@pytest.mark.parametrize(("name", "binary"), [("m.ply", True), ("m.ply", False), ("m.obj", True)])
def test_open3d_reads_what_we_write(tmp_path, name, binary):
    mesh = _tetra()
    write_mesh(tmp_path / name, mesh, binary=binary)
    back = o3d.io.read_triangle_mesh(str(tmp_path / name))
    # Open3D's OBJ reader numbers the vertices in the order the faces first use them: compare face corners.
    corners = np.asarray(back.triangles)
    assert corners.shape == mesh.faces.shape
    np.testing.assert_allclose(np.asarray(back.vertices)[corners], mesh.vertices[mesh.faces], atol=1e-12)
    np.testing.assert_allclose(np.asarray(back.vertex_colors)[corners] * 255, mesh.colors[mesh.faces], atol=0.6)


def test_write_mesh_rejects_unknown_extension(tmp_path):
    with pytest.raises(ValueError, match="unknown mesh format"):
        write_mesh(tmp_path / "m.stl", _tetra())


def test_read_ply_reads_normals(tmp_path):
    path = tmp_path / "n.ply"
    path.write_text(
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
        "property float nx\nproperty float ny\nproperty float nz\nend_header\n0 0 0 0 0 1\n1 2 3 1 0 0\n"
    )
    cloud = read_ply(path)
    np.testing.assert_array_equal(cloud.normals, [[0, 0, 1], [1, 0, 0]])
    assert read_ply(path).colors is None


def test_vis_round_trip_and_the_colmap_layout(tmp_path):
    vis = PointVisibility.from_lists([[3, 1], [], [0, 1, 2]])
    path = tmp_path / "fused.ply.vis"
    write_visibility(path, vis)
    raw = path.read_bytes()
    assert np.frombuffer(raw[:8], "<u8")[0] == 3
    assert np.frombuffer(raw[8:], "<u4").tolist() == [2, 3, 1, 0, 3, 0, 1, 2]
    back = read_visibility(path, num_points=3)
    assert back.offsets.tolist() == vis.offsets.tolist()
    assert back.image_indices.tolist() == vis.image_indices.tolist()


def test_vis_bad_files(tmp_path):
    with pytest.raises(MissingInputError):
        read_visibility(tmp_path / "none.vis")
    path = tmp_path / "bad.vis"
    path.write_bytes(np.uint64(2).tobytes() + np.array([1, 5], "<u4").tobytes())
    with pytest.raises(InputError, match="point 1 of 2 has no count"):
        read_visibility(path)
    write_visibility(path, PointVisibility.from_lists([[1]]))
    with pytest.raises(InputError, match="the cloud has 4"):
        read_visibility(path, num_points=4)
