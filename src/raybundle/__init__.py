"""raybundle: photogrammetry in Python — cameras and 3D structure from photographs.

The names below are the entry points of the subpackages (``raybundle.scene``, ``camera``, ``geometry``, ``robust``,
``optim``, ``io``, ``features``, ``sfm``, ``registration``, ``calibration``, ``synthetic``, ``dense``,
``mesh``). They load on first use, so that ``import raybundle`` stays cheap (no numba, OpenCV or matplotlib
until a name needs them).
"""

from __future__ import annotations

from raybundle._lazy import lazy_namespace
from raybundle._version import __version__ as __version__

try:  # before any kernel loads: drop numba's cached kernels whose callees changed (raybundle._kernel_cache)
    from raybundle._kernel_cache import refresh as _refresh_kernel_cache

    _refresh_kernel_cache()
except Exception:  # housekeeping never fails an import
    pass

# name -> the module that defines it.
_EXPORTS = {
    "BundleConfig": "raybundle.optim.config",
    "BundleProblem": "raybundle.scene.bundle_problem",
    "BundleSummary": "raybundle.optim.summary",
    "Camera": "raybundle.camera.camera",
    "FusionOptions": "raybundle.dense.fusion",
    "Gauge": "raybundle.optim.config",
    "IterationRecord": "raybundle.optim.summary",
    "MatchDatabase": "raybundle.io.database",
    "Loss": "raybundle.robust.loss",
    "MvsOptions": "raybundle.dense.pipeline",
    "Mesh": "raybundle.scene.mesh",
    "Observations": "raybundle.scene.bundle_problem",
    "PatchMatchOptions": "raybundle.dense.patch_match",
    "Reconstruction": "raybundle.scene.reconstruction",
    "SfmOptions": "raybundle.sfm.pipeline",
    "SolverOptions": "raybundle.optim.options",
    "Termination": "raybundle.optim.summary",
    "bundle_adjust": "raybundle.optim.bundle",
    "calibrate_camera": "raybundle.calibration.calibrate",
    "delaunay": "raybundle.mesh.delaunay",
    "estimate_absolute_pose": "raybundle.geometry.absolute_pose",
    "estimate_essential": "raybundle.geometry.two_view",
    "estimate_fundamental": "raybundle.geometry.two_view",
    "estimate_homography": "raybundle.geometry.two_view",
    "estimate_similarity": "raybundle.registration.umeyama",
    "fuse": "raybundle.dense.fusion",
    "global_mapping": "raybundle.sfm.global_mapper",
    "icp": "raybundle.registration.icp",
    "patch_match": "raybundle.dense.patch_match",
    "poisson": "raybundle.mesh.poisson",
    "read_bal": "raybundle.io.bal",
    "read_model": "raybundle.io.colmap",
    "reconstruct_dense": "raybundle.dense.pipeline",
    "reconstruct_images": "raybundle.sfm.pipeline",
    "retrieval_pairs": "raybundle.features.retrieval",
    "triangulate_points": "raybundle.geometry.triangulation",
    "umeyama": "raybundle.registration.umeyama",
    "write_bal": "raybundle.io.bal",
    "write_model": "raybundle.io.colmap",
    "write_report": "raybundle.report.html",
}

__all__ = sorted(_EXPORTS, key=lambda name: (not name[0].isupper(), name))


__getattr__, __dir__ = lazy_namespace(__name__, _EXPORTS)
