"""Re-express a bundle-adjustment problem in the camera model of formats that hold one: BAL.

BAL (Agarwal, Snavely, Seitz & Szeliski, ECCV 2010) ties one (f, k1, k2) camera to each image, with the
principal point at the origin. A problem converts exactly when every camera has fx = fy and no tangential
distortion: each image gets a copy of its camera and its observations are shifted by −(cx, cy). The file itself
is written by ``raybundle.io.bal.write_bal``; ``raybundle.sfm.bundle_problem.write_reconstruction_bal`` exports a
reconstruction.
"""

from __future__ import annotations

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.camera.models import get_camera_model
from raybundle.scene.bundle_problem import BundleProblem, Observations

__all__ = ["to_bal_problem"]

# Relative difference of fx and fy above which a camera is not BAL's single-focal model.
_FOCAL_RTOL = 1e-12


def to_bal_problem(problem: BundleProblem, camera_ids=None) -> BundleProblem:
    """``problem`` re-expressed with one BAL camera per image; poses and points are shared, not copied.

    Observations (M, 2) are moved to the principal point's frame. camera_ids (C,): the names of the problem's
    cameras in error messages (e.g. ``BundleIndex.camera_ids``; default their indices). ValueError naming the
    camera when fx ≠ fy or p1, p2 ≠ 0, which BAL cannot express.
    """
    names = range(problem.num_cameras) if camera_ids is None else [int(c) for c in camera_ids]
    general = []
    for cid, cam in zip(names, problem.cameras, strict=True):
        g = get_camera_model(cam.model).expand @ cam.params
        if abs(g[0] - g[1]) > _FOCAL_RTOL * abs(g[0]) or g[6] != 0.0 or g[7] != 0.0:
            raise ValueError(f"camera {cid} ({cam.model}) has fx ≠ fy or tangential distortion, which BAL "
                             f"cannot hold: fx={g[0]}, fy={g[1]}, p1={g[6]}, p2={g[7]}")
        general.append(g)
    g_img = np.array(general).reshape(-1, 8)[problem.image_camera]
    obs = problem.observations
    xy = obs.xy - g_img[obs.image, 2:4]
    return BundleProblem(
        cameras=[Camera("BAL", [g[0], g[4], g[5]]) for g in g_img],
        image_camera=np.arange(problem.num_images, dtype=np.int64),
        cam_from_world=problem.cam_from_world,
        points=problem.points,
        observations=Observations(obs.image, obs.point, xy),
    )
