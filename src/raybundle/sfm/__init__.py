"""Structure from motion: tracks from matches, the incremental and the global mapper (rotation averaging, global
positioning), bundle adjustment of a reconstruction and the image-folder pipeline (``reconstruct_images``)."""

from raybundle.sfm.bundle_problem import (
    reconstruction_from_bundle_problem,
    to_bundle_problem,
    update_from_bundle_problem,
    write_reconstruction_bal,
)
from raybundle.sfm.global_mapper import GlobalMapperOptions, GlobalMappingSummary, global_mapping
from raybundle.sfm.global_positioning import PositioningOptions, PositioningResult, global_positioning
from raybundle.sfm.incremental import MappingSummary, incremental_mapping
from raybundle.sfm.options import MapperOptions
from raybundle.sfm.pipeline import (
    SfmOptions,
    SfmResult,
    camera_from_calibration,
    camera_from_prior,
    reconstruct_from_matches,
    reconstruct_images,
)
from raybundle.sfm.rotation_averaging import RotationAveragingOptions, RotationAveragingResult, average_rotations
from raybundle.sfm.state import MapperImage
from raybundle.sfm.tracks import build_tracks

__all__ = [
    "GlobalMapperOptions",
    "GlobalMappingSummary",
    "MapperImage",
    "MapperOptions",
    "MappingSummary",
    "PositioningOptions",
    "PositioningResult",
    "RotationAveragingOptions",
    "RotationAveragingResult",
    "SfmOptions",
    "SfmResult",
    "average_rotations",
    "build_tracks",
    "camera_from_calibration",
    "camera_from_prior",
    "global_mapping",
    "global_positioning",
    "incremental_mapping",
    "reconstruct_from_matches",
    "reconstruct_images",
    "reconstruction_from_bundle_problem",
    "to_bundle_problem",
    "update_from_bundle_problem",
    "write_reconstruction_bal",
]
