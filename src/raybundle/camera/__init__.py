"""Camera models: projection (img_from_cam), unprojection (cam_from_img) and their Jacobians."""

from raybundle.camera.models import CAMERA_MODELS, CameraModel, camera_model_from_colmap_id, get_camera_model
from raybundle.camera.projection import Projection, img_from_cam, project_general, unproject

__all__ = [
    "CAMERA_MODELS",
    "CameraModel",
    "Projection",
    "camera_model_from_colmap_id",
    "get_camera_model",
    "img_from_cam",
    "project_general",
    "unproject",
]
