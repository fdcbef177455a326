"""raybundle.scene.mesh and scene.visibility: the Mesh and PointVisibility types."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.scene import Mesh, PointVisibility

# A unit cube, faces counter-clockwise seen from outside.
CUBE_V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
CUBE_F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                   [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])  # fmt: skip


def test_cube_volume_area_and_outward_normals():
    cube = Mesh(CUBE_V, CUBE_F)
    assert cube.num_vertices == 8 and cube.num_faces == 12
    assert cube.signed_volume() == pytest.approx(1.0)
    assert cube.face_areas().sum() == pytest.approx(6.0)
    centroids = CUBE_V[CUBE_F].mean(axis=1) - 0.5
    assert np.all(np.einsum("ij,ij->i", cube.face_normals(), centroids) > 0)
    flipped = Mesh(CUBE_V, CUBE_F[:, ::-1])
    assert flipped.signed_volume() == pytest.approx(-1.0)


def test_mesh_rejects_bad_input():
    with pytest.raises(ValueError, match="faces"):
        Mesh(CUBE_V, CUBE_F + 1)
    with pytest.raises(ValueError, match="vertices must have shape"):
        Mesh(CUBE_V[:, :2], CUBE_F)
    with pytest.raises(ValueError, match="colors"):
        Mesh(CUBE_V, CUBE_F, colors=np.zeros((7, 3)))
    with pytest.raises(ValueError, match="non-finite"):
        Mesh(np.full((3, 3), np.nan), [[0, 1, 2]])


def test_visibility_from_lists_and_back():
    vis = PointVisibility.from_lists([[0, 2], [], [1]])
    assert len(vis) == 3
    assert vis.counts().tolist() == [2, 0, 1]
    assert vis[0].tolist() == [0, 2] and vis[1].tolist() == [] and vis[2].tolist() == [1]
    assert vis.point_of_entry().tolist() == [0, 0, 2]
    with pytest.raises(ValueError, match="offsets end"):
        PointVisibility([0, 2], [1])
    with pytest.raises(ValueError, match="never decrease"):
        PointVisibility([0, 2, 1], [1, 2])
    with pytest.raises(ValueError, match="non-negative"):
        PointVisibility([0, 1], [-1])
