"""A triangle mesh: vertices, faces (counter-clockwise seen from outside) and optional vertex colours and normals."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle._validation import as_array, check_indices

__all__ = ["Mesh"]


@dataclass(eq=False)
class Mesh:
    """A triangle mesh.

    vertices (V, 3) float64: world points.
    faces (F, 3) int64: vertex indices, counter-clockwise seen from outside, so that the right-hand normal
        (v1 − v0) × (v2 − v0) points outwards.
    colors (V, 3) uint8 or None: vertex colours.
    normals (V, 3) float64 or None: unit vertex normals.
    Raises ValueError for bad shapes, non-finite vertices or face indices outside [0, V).
    """

    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray | None = None
    normals: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.vertices = as_array("vertices", self.vertices, (None, 3))
        n = len(self.vertices)
        self.faces = as_array("faces", self.faces, (None, 3), dtype=np.int64)
        check_indices("faces", self.faces.ravel(), n)
        if self.colors is not None:
            c = np.asarray(self.colors)
            if c.shape != (n, 3) or (c.size and (c.min() < 0 or c.max() > 255)):
                raise ValueError(f"colors must have shape ({n}, 3) with values in [0, 255], got {c.shape}")
            self.colors = c.astype(np.uint8)
        if self.normals is not None:
            self.normals = as_array("normals", self.normals, (n, 3))

    @property
    def num_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def num_faces(self) -> int:
        return int(self.faces.shape[0])

    def face_normals(self) -> np.ndarray:
        """(F, 3) unit normals of the faces by the right-hand rule (zero for degenerate faces)."""
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, length, out=np.zeros_like(n), where=length > 0)

    def face_areas(self) -> np.ndarray:
        """(F,) triangle areas."""
        v = self.vertices[self.faces]
        return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)

    def signed_volume(self) -> float:
        """The enclosed volume by the divergence theorem: positive for a closed mesh whose faces face outwards."""
        v = self.vertices[self.faces]
        return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)
