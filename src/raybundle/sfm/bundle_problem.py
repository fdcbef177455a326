"""A ``Reconstruction`` as a ``BundleProblem`` and back: what bundle adjustment of a sparse model solves.

``to_bundle_problem`` gathers the chosen images, their cameras and the points they observe into flat arrays (one
pass over the observations) with a ``BundleIndex`` mapping the problem's rows back to reconstruction ids;
``update_from_bundle_problem`` writes a solved problem back; ``reconstruction_from_bundle_problem`` builds a model
holding a problem (BAL files, synthetic scenes); ``write_reconstruction_bal`` exports a model as a BAL file.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Iterable

import numpy as np

from raybundle._validation import as_array
from raybundle.camera.camera import Camera
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import matrix_to_rotvec, rotvec_to_matrix
from raybundle.io.bal import write_bal
from raybundle.io.export import to_bal_problem
from raybundle.scene.bundle_problem import BundleProblem, Observations
from raybundle.scene.reconstruction import DEFAULT_COLOR, UNKNOWN_ERROR, BundleIndex, Point3D, Reconstruction

__all__ = [
    "reconstruction_from_bundle_problem",
    "to_bundle_problem",
    "update_from_bundle_problem",
    "write_reconstruction_bal",
]


def to_bundle_problem(rec: Reconstruction, image_ids: Iterable[int] | None = None,
                      point_ids: Iterable[int] | None = None) -> tuple[BundleProblem, BundleIndex]:
    """A ``BundleProblem`` over registered ``image_ids`` (default all) and ``point_ids`` (default all) of ``rec``.

    Only observations in the chosen images are kept; points with none of those are left out (see
    ``BundleIndex.point_ids``). Cameras are copies, so solving the problem leaves ``rec`` unchanged until
    ``update_from_bundle_problem``. ValueError for an unregistered image, KeyError for unknown ids.
    """
    if image_ids is None:
        iids = np.asarray(rec.registered_image_ids(), dtype=np.int64)
    else:
        images = []
        for i in image_ids:
            images.append(rec.image(i))  # KeyError for an unknown id, ValueError for one that is not an id
            if not images[-1].registered:
                raise ValueError(f"image {images[-1].image_id} ({images[-1].name!r}) is not registered")
        iids = np.asarray([im.image_id for im in images], dtype=np.int64)
        if len(np.unique(iids)) != len(iids):
            raise ValueError("image_ids has duplicates")
    if point_ids is not None:
        point_ids = list(point_ids)
        if len(set(point_ids)) != len(point_ids):
            raise ValueError("point_ids has duplicates")
    obs = rec.observations(point_ids)
    keep = np.isin(obs.image_ids, iids)
    obs_pid, obs_iid = obs.point_ids[keep], obs.image_ids[keep]
    obs_kp, xy = obs.keypoint_indices[keep], obs.xy[keep]

    pids, obs_prow = np.unique(obs_pid, return_inverse=True)
    img_order = np.argsort(iids, kind="stable")
    obs_irow = img_order[np.searchsorted(iids[img_order], obs_iid)]
    imgs = [rec.images[i] for i in iids.tolist()]
    cids, img_crow = np.unique(np.asarray([im.camera_id for im in imgs], dtype=np.int64), return_inverse=True)
    cameras = [copy.deepcopy(rec.cameras[c]) for c in cids.tolist()]
    if imgs:
        rot = matrix_to_rotvec(np.stack([im.cam_from_world.rotation for im in imgs]))
        poses = np.column_stack([rot, np.stack([im.cam_from_world.translation for im in imgs])])
    else:
        poses = np.zeros((0, 6))
    points = rec.point_positions(pids)
    problem = BundleProblem(
        cameras=cameras,
        image_camera=img_crow.astype(np.int64).reshape(-1),
        cam_from_world=poses,
        points=points,
        observations=Observations(obs_irow.astype(np.int64), obs_prow.astype(np.int64).reshape(-1), xy.copy()),
    )
    return problem, BundleIndex(iids, cids.astype(np.int64), pids.astype(np.int64), obs_kp.copy())


def reconstruction_from_bundle_problem(problem: BundleProblem, image_names: list[str] | None = None,
                                       colors=None) -> Reconstruction:
    """A reconstruction holding ``problem``: one keypoint per observation, every image registered.

    Cameras, images and points get ids 1, 2, ... in problem order; image k's keypoints are its
    observations in problem order. image_names (I,) default "image_00001.png", ...; colors (P, 3) uint8
    or None. Points without observations are left out.
    """
    problem.validate()
    n_img = problem.num_images
    names = [f"image_{i + 1:05d}.png" for i in range(n_img)] if image_names is None else list(image_names)
    if len(names) != n_img:
        raise ValueError(f"image_names has {len(names)} names for {n_img} images")
    if colors is not None:
        colors = np.asarray(colors)
        if colors.shape != (problem.num_points, 3):
            raise ValueError(f"colors must have shape ({problem.num_points}, 3), got {colors.shape}")
    rec = Reconstruction()
    for cam in problem.cameras:
        rec.add_camera(copy.deepcopy(cam))
    obs = problem.observations
    order = np.argsort(obs.image, kind="stable")
    counts = np.bincount(obs.image, minlength=n_img)
    starts = np.concatenate([[0], np.cumsum(counts)])
    kp_of_obs = np.empty(len(obs), dtype=np.int64)
    kp_of_obs[order] = np.arange(len(obs)) - starts[obs.image[order]]
    R = rotvec_to_matrix(problem.cam_from_world[:, :3]) if n_img else np.zeros((0, 3, 3))
    for i in range(n_img):
        rows = order[starts[i]:starts[i + 1]]
        rec.add_image(names[i], int(problem.image_camera[i]) + 1, obs.xy[rows],
                      cam_from_world=Rigid3(R[i], problem.cam_from_world[i, 3:]))
    # Each keypoint is used once, so the point3d_ids can be set in bulk instead of per observation (as the COLMAP
    # reader does, with ``Point3D._trusted`` and the reconstruction's next free point id).
    p_order = np.argsort(obs.point, kind="stable")
    p_counts = np.bincount(obs.point, minlength=problem.num_points)
    p_starts = np.concatenate([[0], np.cumsum(p_counts)])
    pid_of_point = np.full(problem.num_points, -1, dtype=np.int64)
    if colors is None:
        colors = np.broadcast_to(np.array(DEFAULT_COLOR, np.uint8), (problem.num_points, 3))
    elif np.any(colors < 0) or np.any(colors > 255) or not np.all(np.isfinite(colors)):
        raise ValueError("colors must lie in [0, 255]")
    else:
        colors = np.rint(colors).astype(np.uint8)
    for p in range(problem.num_points):
        rows = p_order[p_starts[p]:p_starts[p + 1]]
        if rows.size == 0:
            continue
        pid = rec._next_point_id
        color = colors[p].copy()
        rec.points[pid] = Point3D._trusted(problem.points[p].copy(), color, UNKNOWN_ERROR,
                                           obs.image[rows] + 1, kp_of_obs[rows])
        pid_of_point[p] = pid
        rec._next_point_id = pid + 1
    for i in range(n_img):
        rows = order[starts[i]:starts[i + 1]]
        rec.images[i + 1].point3d_ids[kp_of_obs[rows]] = pid_of_point[obs.point[rows]]
    return rec


def update_from_bundle_problem(rec: Reconstruction, problem: BundleProblem, index: BundleIndex,
                               update_errors: bool = True) -> None:
    """Write the cameras, poses and points of ``problem`` (made by ``to_bundle_problem``) back into ``rec``.

    update_errors: recompute the ``error`` of the points in the problem. ValueError if the problem's
    sizes do not match ``index``, KeyError if an id has since left the reconstruction.
    """
    sizes = {"images": (problem.num_images, len(index.image_ids)),
             "cameras": (problem.num_cameras, len(index.camera_ids)),
             "points": (problem.num_points, len(index.point_ids))}
    for what, (got, want) in sizes.items():
        if got != want:
            raise ValueError(f"problem has {got} {what} but the index names {want}")
    for c in index.camera_ids.tolist():
        rec.camera(c)
    for i in index.image_ids.tolist():
        rec.image(i)
    points = rec.points
    for p in index.point_ids.tolist():
        if p not in points:
            rec.point(p)  # raises, naming the point
    for c, cam in zip(index.camera_ids.tolist(), problem.cameras, strict=True):
        old = rec.cameras[c]
        if cam.model != old.model:
            raise ValueError(f"camera {c}: problem has model {cam.model}, reconstruction has {old.model}")
        rec.cameras[c] = Camera(old.model, cam.params, old.width, old.height)
    pose = as_array("cam_from_world", problem.cam_from_world, (len(index.image_ids), 6))
    R = rotvec_to_matrix(pose[:, :3]) if len(pose) else np.zeros((0, 3, 3))
    for row, i in enumerate(index.image_ids.tolist()):
        rec.images[i].cam_from_world = Rigid3(R[row], pose[row, 3:])
    pts = as_array("points", problem.points, (len(index.point_ids), 3))
    for row, p in enumerate(index.point_ids.tolist()):
        rec.points[p].xyz = pts[row].copy()
    if update_errors and len(index.point_ids):
        rec.update_point_errors(index.point_ids.tolist())


def write_reconstruction_bal(rec: Reconstruction, path: str | os.PathLike, image_ids=None,
                             point_ids=None) -> BundleIndex:
    """Write the registered images and points of ``rec`` as a BAL file (bz2 if ``path`` ends in .bz2).

    ``to_bundle_problem`` then ``raybundle.io.export.to_bal_problem`` (one BAL camera per image). Returns the
    ``BundleIndex`` mapping BAL camera and point rows back to image and point ids. ValueError naming the camera
    when it has fx ≠ fy or tangential distortion, which BAL cannot hold.
    """
    problem, index = to_bundle_problem(rec, image_ids, point_ids)
    write_bal(path, to_bal_problem(problem, index.camera_ids))
    return index
