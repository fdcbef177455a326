"""Dense multi-view stereo on the CPU: undistortion into a COLMAP-layout workspace, view selection, PatchMatch depth
and normal maps (numba, red–black), their fusion into a coloured cloud, and the stage end to end."""

from raybundle.dense.fusion import FusedCloud, FusionOptions, FusionSummary, fuse
from raybundle.dense.patch_match import ImageDepthStats, PatchMatchOptions, PatchMatchSummary, patch_match
from raybundle.dense.pipeline import DenseResult, MvsOptions, reconstruct_dense
from raybundle.dense.undistort import UndistortOptions, UndistortSummary, pinhole_camera, undistort
from raybundle.dense.view_selection import ViewSelectionOptions, depth_ranges, select_source_views
from raybundle.dense.workspace import Workspace

__all__ = [
    "DenseResult",
    "FusedCloud",
    "FusionOptions",
    "FusionSummary",
    "ImageDepthStats",
    "MvsOptions",
    "PatchMatchOptions",
    "PatchMatchSummary",
    "UndistortOptions",
    "UndistortSummary",
    "ViewSelectionOptions",
    "Workspace",
    "depth_ranges",
    "fuse",
    "patch_match",
    "pinhole_camera",
    "reconstruct_dense",
    "select_source_views",
    "undistort",
]
