"""Export a reconstruction to formats that hold a bundle-adjustment problem: BAL.

BAL (Agarwal, Snavely, Seitz & Szeliski, ECCV 2010) ties one (f, k1, k2) camera to each image, with the
principal point at the origin. A reconstruction converts exactly when every camera has fx = fy and no
tangential distortion: each image gets a copy of its camera and its observations are shifted by −(cx, cy).
The file itself is written by ``raybundle.io.bal.write_bal``.
"""

from __future__ import annotations

import os

import numpy as np

from raybundle.camera.models import get_camera_model
from raybundle.io.bal import write_bal
from raybundle.optim.problem import BundleProblem
from raybundle.sfm.reconstruction import BundleIndex, Reconstruction
from raybundle.types import Camera, Observations

__all__ = ["to_bal_problem", "write_reconstruction_bal"]

# Relative difference of fx and fy above which a camera is not BAL's single-focal model.
_FOCAL_RTOL = 1e-12


def to_bal_problem(rec: Reconstruction, image_ids=None, point_ids=None) -> tuple[BundleProblem, BundleIndex]:
    """``rec.to_bundle_problem(image_ids, point_ids)`` re-expressed with one BAL camera per image.

    Observations (M, 2) are moved to the principal point's frame. ValueError naming the camera when fx ≠ fy or
    p1, p2 ≠ 0, which BAL cannot express.
    """
    problem, index = rec.to_bundle_problem(image_ids, point_ids)
    general = []
    for cid, cam in zip(index.camera_ids.tolist(), problem.cameras, strict=True):
        g = get_camera_model(cam.model).expand @ cam.params
        if abs(g[0] - g[1]) > _FOCAL_RTOL * abs(g[0]) or g[6] != 0.0 or g[7] != 0.0:
            raise ValueError(f"camera {cid} ({cam.model}) has fx ≠ fy or tangential distortion, which BAL "
                             f"cannot hold: fx={g[0]}, fy={g[1]}, p1={g[6]}, p2={g[7]}")
        general.append(g)
    g_img = np.array(general).reshape(-1, 8)[problem.image_camera]
    obs = problem.observations
    xy = obs.xy - g_img[obs.image, 2:4]
    bal = BundleProblem(
        cameras=[Camera("BAL", [g[0], g[4], g[5]]) for g in g_img],
        image_camera=np.arange(problem.num_images, dtype=np.int64),
        cam_from_world=problem.cam_from_world,
        points=problem.points,
        observations=Observations(obs.image, obs.point, xy),
    )
    return bal, index


def write_reconstruction_bal(rec: Reconstruction, path: str | os.PathLike, image_ids=None,
                             point_ids=None) -> BundleIndex:
    """Write the registered images and points of ``rec`` as a BAL file (bz2 if ``path`` ends in .bz2).

    Returns the ``BundleIndex`` mapping BAL camera and point rows back to image and point ids. ValueError as
    in ``to_bal_problem``.
    """
    problem, index = to_bal_problem(rec, image_ids, point_ids)
    write_bal(path, problem)
    return index
