"""Surface reconstruction: triangle meshes from a fused point cloud.

``poisson`` (screened Poisson through Open3D) needs points with normals; ``delaunay`` (Labatut et al. 2007) needs
the images that see each point and the camera centres. Both return a ``SurfaceResult`` holding a
``raybundle.scene.Mesh``. ``postprocess`` decimates, smooths and removes small components; ``evaluate`` scores a
mesh (Chamfer distance, normal consistency, watertightness) and ray-casts silhouettes; ``render`` draws three shaded
views.
"""

from raybundle.mesh.delaunay import DelaunayOptions, delaunay, merge_on_grid
from raybundle.mesh.evaluate import (
    chamfer_distance,
    is_watertight,
    normal_consistency,
    point_to_mesh_distance,
    sample_points,
    silhouette,
    silhouette_iou,
)
from raybundle.mesh.poisson import PoissonOptions, estimate_normals, poisson
from raybundle.mesh.postprocess import PostprocessOptions, decimate, postprocess, remove_small_components, smooth
from raybundle.mesh.render import render_views
from raybundle.mesh.result import SurfaceResult

__all__ = [
    "DelaunayOptions",
    "PoissonOptions",
    "PostprocessOptions",
    "SurfaceResult",
    "chamfer_distance",
    "decimate",
    "delaunay",
    "estimate_normals",
    "is_watertight",
    "merge_on_grid",
    "normal_consistency",
    "point_to_mesh_distance",
    "poisson",
    "postprocess",
    "remove_small_components",
    "render_views",
    "sample_points",
    "silhouette",
    "silhouette_iou",
    "smooth",
]
