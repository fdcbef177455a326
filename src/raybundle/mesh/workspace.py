"""The inputs of the meshers read from a dense workspace in COLMAP's layout: ``fused.ply`` (points, normals,
colours), ``fused.ply.vis`` (the images that see each point) and ``sparse/`` (the cameras).

The indices in ``fused.ply.vis`` count the images of ``sparse/`` in increasing image id, which is the order COLMAP's
``StereoFusion`` and ``raybundle sfm --dense`` write them in.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from raybundle.errors import InputError, MissingInputError
from raybundle.scene.reconstruction import Reconstruction
from raybundle.scene.visibility import PointVisibility

__all__ = ["DenseInput", "read_dense_workspace"]

VIS_HELP = (
    "the Delaunay mesher needs the visibility file that stereo fusion writes beside fused.ply "
    "(`raybundle sfm IMAGES -o OUT --dense` writes OUT/dense/fused.ply.vis; COLMAP's `stereo_fusion` writes it "
    "too), or use --method poisson, which needs none"
)


@dataclass(eq=False)
class DenseInput:
    """points (N, 3), normals (N, 3) or None, colors (N, 3) uint8 or None; visibility (indices into image_ids) or
    None; reconstruction: the sparse model or None; image_ids (M,): the image of each visibility index;
    camera_centers (M, 3); paths of the files read."""

    points: np.ndarray
    normals: np.ndarray | None
    colors: np.ndarray | None
    visibility: PointVisibility | None
    reconstruction: Reconstruction | None
    image_ids: np.ndarray
    camera_centers: np.ndarray
    cloud_path: str
    vis_path: str | None


def read_dense_workspace(folder, *, need_visibility: bool = False, need_cameras: bool = False) -> DenseInput:
    """Read ``folder``/fused.ply, and ``fused.ply.vis`` and ``sparse/`` where they exist.

    ``folder`` may also be the fused PLY file itself (its folder then holds the rest). Raises MissingInputError
    for a missing folder or cloud, for a missing visibility file when ``need_visibility`` (the message says how to
    get one) and for a missing sparse model when ``need_cameras``; InputError for malformed files, a visibility
    file that does not match the cloud, or indices past the model's images.
    """
    from raybundle.io.colmap import read_model
    from raybundle.io.colmap_dense import read_visibility
    from raybundle.io.ply import read_ply

    folder = os.fspath(folder)
    if os.path.isfile(folder):
        cloud_path, folder = folder, os.path.dirname(folder) or "."
    else:
        if not os.path.isdir(folder):
            raise MissingInputError(folder, "no such folder (expected a dense workspace with fused.ply)")
        cloud_path = os.path.join(folder, "fused.ply")
    if not os.path.isfile(cloud_path):
        raise MissingInputError(
            cloud_path,
            "no fused point cloud (run `raybundle sfm IMAGES -o OUT --dense`, or COLMAP's stereo_fusion, to make one)",
        )
    cloud = read_ply(cloud_path)
    vis_path = cloud_path + ".vis"
    visibility = None
    if os.path.isfile(vis_path):
        visibility = read_visibility(vis_path, len(cloud.points))
    elif need_visibility:
        raise MissingInputError(vis_path, f"no such file: {VIS_HELP}")
    sparse = os.path.join(folder, "sparse")
    reconstruction = None
    if os.path.isdir(sparse):
        reconstruction = read_model(sparse)
    elif need_cameras:
        raise MissingInputError(
            sparse,
            "no sparse model beside the fused cloud: the meshers need the cameras "
            "(COLMAP's dense layout has DENSE/sparse/cameras, images and points3D)",
        )
    image_ids = np.array(sorted(reconstruction.images), dtype=np.int64) if reconstruction else np.zeros(0, np.int64)
    centers = (
        np.stack([reconstruction.images[i].projection_center() for i in image_ids])
        if len(image_ids)
        else np.zeros((0, 3))
    )
    if visibility is not None and visibility.image_indices.size and reconstruction is not None:
        top = int(visibility.image_indices.max())
        if top >= len(image_ids):
            raise InputError(vis_path, f"names image index {top}, but {sparse} has {len(image_ids)} images")
    return DenseInput(
        cloud.points,
        cloud.normals,
        cloud.colors,
        visibility,
        reconstruction,
        image_ids,
        centers,
        cloud_path,
        vis_path if visibility is not None else None,
    )
