"""Camera models: the intrinsic ``Camera``, projection (img_from_cam), unprojection and their Jacobians."""

from raybundle.camera.camera import Camera
from raybundle.camera.models import (
    CAMERA_MODELS,
    GENERAL_PARAMS,
    CameraModel,
    camera_model_from_colmap_id,
    get_camera_model,
)
from raybundle.camera.projection import Projection, img_from_cam, project_general, unproject

__all__ = [
    "CAMERA_MODELS",
    "GENERAL_PARAMS",
    "Camera",
    "CameraModel",
    "Projection",
    "camera_model_from_colmap_id",
    "get_camera_model",
    "img_from_cam",
    "project_general",
    "unproject",
]
