"""A live 3-D viewer of a run folder on viser (the ``viewer`` extra): camera frusta textured with their images,
the sparse points, the dense cloud and the mesh; clicking a camera shows its photograph."""

from raybundle.viewer.scene import Viewer, ViewerOptions, start_viewer

__all__ = ["Viewer", "ViewerOptions", "start_viewer"]
