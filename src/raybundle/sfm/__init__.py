"""Structure from motion: tracks from matches, the incremental mapper, bundle adjustment of a reconstruction and
the image-folder pipeline (``reconstruct_images``)."""

from raybundle.sfm.bundle_problem import (
    reconstruction_from_bundle_problem,
    to_bundle_problem,
    update_from_bundle_problem,
    write_reconstruction_bal,
)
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
from raybundle.sfm.state import MapperImage
from raybundle.sfm.tracks import build_tracks

__all__ = [
    "MapperImage",
    "MapperOptions",
    "MappingSummary",
    "SfmOptions",
    "SfmResult",
    "build_tracks",
    "camera_from_calibration",
    "camera_from_prior",
    "incremental_mapping",
    "reconstruct_from_matches",
    "reconstruct_images",
    "reconstruction_from_bundle_problem",
    "to_bundle_problem",
    "update_from_bundle_problem",
    "write_reconstruction_bal",
]
