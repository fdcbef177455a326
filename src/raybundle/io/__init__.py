"""File formats: BAL problems, COLMAP models, nerfstudio transforms, PLY point clouds (and camera frustums), pose
and point lists, image files, calibrations, matches, track matrices and Middlebury cameras; ``atomic_write`` and
the run transactions (``RunTransaction``, ``OutputFiles``) through which every command writes its outputs."""

from raybundle.io.atomic import atomic_write
from raybundle.io.bal import read_bal, write_bal
from raybundle.io.calibration import read_calibration
from raybundle.io.colmap import COLMAP_MODEL_NAMES, detect_model_format, read_model, write_model
from raybundle.io.export import to_bal_problem
from raybundle.io.images import IMAGE_EXTENSIONS, exif_focal_length_px, image_size, list_images, read_image
from raybundle.io.matching_txt import PairMatches, read_matching_folder, read_matching_txt
from raybundle.io.middlebury import MiddleburyCamera, read_middlebury_par
from raybundle.io.nerf import NERF_CAMERA_MODELS, camera_to_nerf, write_transforms_json
from raybundle.io.ply import PointCloud, Wireframe, camera_frustum_wireframe, read_ply, write_ply
from raybundle.io.pose_txt import read_pose_txt, write_pose_txt
from raybundle.io.tracks import ONE_BASED_FORMATS, TrackMatrix, read_tracks
from raybundle.io.transaction import OutputFiles, OutputLockedError, RunTransaction
from raybundle.io.xyz import read_npy_points, read_xyz

__all__ = [
    "COLMAP_MODEL_NAMES",
    "IMAGE_EXTENSIONS",
    "NERF_CAMERA_MODELS",
    "ONE_BASED_FORMATS",
    "MiddleburyCamera",
    "OutputFiles",
    "OutputLockedError",
    "PairMatches",
    "PointCloud",
    "RunTransaction",
    "TrackMatrix",
    "Wireframe",
    "atomic_write",
    "camera_frustum_wireframe",
    "camera_to_nerf",
    "detect_model_format",
    "exif_focal_length_px",
    "image_size",
    "list_images",
    "read_bal",
    "read_calibration",
    "read_image",
    "read_matching_folder",
    "read_matching_txt",
    "read_middlebury_par",
    "read_model",
    "read_npy_points",
    "read_ply",
    "read_pose_txt",
    "read_tracks",
    "read_xyz",
    "to_bal_problem",
    "write_bal",
    "write_model",
    "write_ply",
    "write_pose_txt",
    "write_transforms_json",
]
