"""Neural radiance fields in torch, fast on a CPU: data loaders, the ``grid`` (Instant-NGP), ``nerf`` and ``tiny``
fields, training, evaluation, videos and meshes.

This is the only package that imports torch; ``import raybundle`` and ``raybundle --help`` do not.
"""

from raybundle.nerf.data import DataOptions, NerfDataset, load_dataset, load_sparse_model, load_transforms, pixel_rays
from raybundle.nerf.encoding import HashEncoding
from raybundle.nerf.export import camera_path, extract_mesh, render_video
from raybundle.nerf.models import METHODS, FieldConfig, make_field
from raybundle.nerf.render import OccupancyGrid, composite
from raybundle.nerf.train import NonFiniteLossError, TrainOptions, TrainResult, evaluate_views, load_checkpoint, train

__all__ = [
    "METHODS",
    "DataOptions",
    "FieldConfig",
    "HashEncoding",
    "NerfDataset",
    "NonFiniteLossError",
    "OccupancyGrid",
    "TrainOptions",
    "TrainResult",
    "camera_path",
    "composite",
    "evaluate_views",
    "extract_mesh",
    "load_checkpoint",
    "load_dataset",
    "load_sparse_model",
    "load_transforms",
    "make_field",
    "pixel_rays",
    "render_video",
    "train",
]
