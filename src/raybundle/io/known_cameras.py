"""Models with known cameras and no points, from ground-truth camera files: Middlebury ``*_par.txt`` and Strecha
``*.camera`` folders. ``raybundle.sfm.known_poses.triangulate_known_poses`` then adds the points."""

from __future__ import annotations

import os

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.errors import InputError
from raybundle.io.middlebury import read_middlebury_par
from raybundle.io.strecha import read_strecha_cameras
from raybundle.scene.reconstruction import Reconstruction

__all__ = ["model_from_middlebury", "model_from_strecha"]


def model_from_middlebury(path: str | os.PathLike, width: int, height: int) -> Reconstruction:
    """A model with one PINHOLE camera per image (K of the file; the files state no size, so ``width`` and
    ``height`` give it) and the file's poses, images sorted by name. InputError for a skewed K."""
    rec = Reconstruction()
    for name, cam in sorted(read_middlebury_par(path).items()):
        K = cam.K
        if abs(K[0, 1]) > 1e-9 * abs(K[0, 0]) or np.any(K[2] != [0, 0, 1]):
            raise InputError(os.fspath(path), f"image {name}: K has skew or is not normalised; PINHOLE cannot hold it")
        cid = rec.add_camera(Camera("PINHOLE", [K[0, 0], K[1, 1], K[0, 2], K[1, 2]], width, height))
        rec.add_image(name, cid, np.zeros((0, 2)), cam_from_world=cam.cam_from_world)
    return rec


def model_from_strecha(folder: str | os.PathLike) -> Reconstruction:
    """A model with the cameras (PINHOLE or OPENCV, with their sizes) and poses of a folder of ``.camera`` files;
    each image is named after its file without the ``.camera`` suffix, sorted by name."""
    rec = Reconstruction()
    for name, cam in read_strecha_cameras(folder).items():
        cid = rec.add_camera(cam.camera)
        rec.add_image(name, cid, np.zeros((0, 2)), cam_from_world=cam.cam_from_world)
    return rec
