"""The typed result of a surface reconstruction: the mesh and what it took to make it."""

from __future__ import annotations

from dataclasses import dataclass, field

from raybundle.scene.mesh import Mesh

__all__ = ["SurfaceResult"]


@dataclass(eq=False)
class SurfaceResult:
    """mesh: the surface; method: "poisson" or "delaunay"; seconds: wall time per step; stats: counts of the steps
    (input points, merged points, tetrahedra, rays, faces before and after clean-up, ...), JSON-ready numbers."""

    mesh: Mesh
    method: str
    seconds: dict[str, float] = field(default_factory=dict)
    stats: dict[str, float] = field(default_factory=dict)

    def brief_report(self) -> str:
        """One line: method, vertex and face counts, total seconds."""
        return (
            f"{self.method}: {self.mesh.num_vertices} vertices, {self.mesh.num_faces} faces in "
            f"{sum(self.seconds.values()):.2f} s"
        )
