"""The sparse reconstruction model: cameras, images with keypoints and poses, 3D points with tracks.

The layout follows COLMAP's ``Reconstruction`` (Schönberger & Frahm, "Structure-from-Motion Revisited",
CVPR 2016): every keypoint of an image refers to at most one 3D point (``Image.point3d_ids``) and every
3D point lists the (image id, keypoint index) pairs that observe it (its track). Both sides are kept
consistent by the methods of ``Reconstruction``; edit them only through those methods.

Poses are ``cam_from_world`` (x_cam = R·x_world + t), pixels put the centre of the top-left pixel at
(0, 0) (COLMAP files use 0.5; ``raybundle.io.colmap`` converts).

Whole-model computations (reprojection errors; the conversion to a ``BundleProblem`` in
``raybundle.sfm.bundle_problem``) gather every observation into flat arrays first and then work on arrays, so they
cost O(observations).
"""

from __future__ import annotations

import copy as _copy
import numbers
import operator
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from raybundle._validation import as_array
from raybundle.camera.camera import Camera
from raybundle.camera.models import get_camera_model
from raybundle.camera.projection import project_general
from raybundle.geometry.rigid import Rigid3, Sim3

__all__ = ["DEFAULT_COLOR", "UNKNOWN_ERROR", "BundleIndex", "Image", "ObservationTable", "Point3D", "Reconstruction"]

# COLMAP's value for "error not computed".
UNKNOWN_ERROR = -1.0
# Colour of points added without one (COLMAP leaves them black as well).
DEFAULT_COLOR = (0, 0, 0)
# A point's observed images, for counting observations over thousands of points (map(len, ...) is twice as fast
# as a generator of .shape[0]).
_TRACK_IMAGES = operator.attrgetter("track_image_ids")


def _check_id(kind: str, value) -> int:
    """An id as a Python int; ValueError for non-integers and negatives."""
    if type(value) is int and value >= 0:  # the common case first: the ABC check below costs ~1 µs per id
        return value
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{kind} id must be an integer, got {value!r}")
    if value < 0:
        raise ValueError(f"{kind} id must be non-negative, got {value}")
    return int(value)


@dataclass
class Image:
    """One photograph: its keypoints and, once registered, its pose.

    image_id, name (unique in a reconstruction), camera_id: the intrinsic camera it was taken with.
    keypoints (N, 2) float64 pixels, top-left pixel centre at (0, 0).
    cam_from_world: the pose, or None while the image is not registered.
    point3d_ids (N,) int64: the 3D point each keypoint observes, −1 for none.
    """

    image_id: int
    name: str
    camera_id: int
    keypoints: np.ndarray
    cam_from_world: Rigid3 | None = None
    point3d_ids: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self.keypoints = as_array(f"image {self.image_id} keypoints", self.keypoints, (None, 2)).copy()
        n = self.keypoints.shape[0]
        if self.point3d_ids is None:
            self.point3d_ids = np.full(n, -1, dtype=np.int64)
        else:
            self.point3d_ids = as_array(f"image {self.image_id} point3d_ids", self.point3d_ids, (n,),
                                        dtype=np.int64).copy()
        if self.cam_from_world is not None and not isinstance(self.cam_from_world, Rigid3):
            raise TypeError(f"image {self.image_id} cam_from_world must be a Rigid3 or None, "
                            f"got {type(self.cam_from_world).__name__}")

    @property
    def registered(self) -> bool:
        """True once the image has a pose."""
        return self.cam_from_world is not None

    @property
    def num_keypoints(self) -> int:
        return int(self.keypoints.shape[0])

    @property
    def num_points3d(self) -> int:
        """Number of keypoints that observe a 3D point."""
        return int(np.count_nonzero(self.point3d_ids >= 0))

    def projection_center(self) -> np.ndarray:
        """Camera centre (3,) in world coordinates, −Rᵀt; ValueError if the image is not registered."""
        if self.cam_from_world is None:
            raise ValueError(f"image {self.image_id} ({self.name!r}) is not registered")
        return -(self.cam_from_world.rotation.T @ self.cam_from_world.translation)


@dataclass
class Point3D:
    """A triangulated point.

    xyz (3,) world coordinates; color (3,) uint8 RGB; error: mean reprojection error in pixels over its
    track (−1 when not computed, as in COLMAP); track_image_ids (K,) int64 and track_keypoints (K,) int64:
    observation k is keypoint ``track_keypoints[k]`` of image ``track_image_ids[k]``.
    """

    xyz: np.ndarray
    color: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_COLOR, dtype=np.uint8))
    error: float = UNKNOWN_ERROR
    track_image_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    track_keypoints: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def __post_init__(self) -> None:
        self.xyz = as_array("xyz", self.xyz, (3,)).copy()
        self.color = _as_color(self.color)
        self.error = float(self.error)
        self.track_image_ids = as_array("track_image_ids", self.track_image_ids, (None,), dtype=np.int64).copy()
        self.track_keypoints = as_array("track_keypoints", self.track_keypoints,
                                        (self.track_image_ids.shape[0],), dtype=np.int64).copy()

    @classmethod
    def _trusted(cls, xyz: np.ndarray, color: np.ndarray, error: float, track_image_ids: np.ndarray,
                 track_keypoints: np.ndarray) -> Point3D:
        """Build without the checks of ``__post_init__``, from arrays of the right shapes and dtypes that
        the caller owns (readers validate whole files with array operations first; checking each point
        again costs more than the parsing)."""
        point = cls.__new__(cls)
        point.__dict__.update(xyz=xyz, color=color, error=float(error), track_image_ids=track_image_ids,
                              track_keypoints=track_keypoints)
        return point

    @property
    def track_length(self) -> int:
        return int(self.track_image_ids.shape[0])

    def track(self) -> list[tuple[int, int]]:
        """The track as a list of (image id, keypoint index)."""
        return list(zip(self.track_image_ids.tolist(), self.track_keypoints.tolist(), strict=True))


def _as_color(value) -> np.ndarray:
    c = np.asarray(value)
    if c.dtype == np.uint8 and c.shape == (3,):  # the mapper's (sampled from the image): nothing to check
        return c.copy()
    if c.shape != (3,):
        raise ValueError(f"color must have shape (3,), got {c.shape}")
    if np.issubdtype(c.dtype, np.floating) and not np.all(np.isfinite(c)):
        raise ValueError(f"color must be finite, got {c}")
    if np.any(c < 0) or np.any(c > 255):
        raise ValueError(f"color entries must lie in [0, 255], got {c}")
    return np.rint(c).astype(np.uint8) if np.issubdtype(c.dtype, np.floating) else c.astype(np.uint8)


@dataclass
class ObservationTable:
    """Every observation of every point, flattened; row k observes ``point_ids[k]``.

    point_ids (M,), image_ids (M,), keypoint_indices (M,) int64; xy (M, 2) the keypoint pixels.
    """

    point_ids: np.ndarray
    image_ids: np.ndarray
    keypoint_indices: np.ndarray
    xy: np.ndarray

    def __len__(self) -> int:
        return int(self.point_ids.shape[0])


@dataclass
class BundleIndex:
    """How the rows of a ``BundleProblem`` made by ``raybundle.sfm.bundle_problem.to_bundle_problem`` map back.

    image_ids (I,): problem image i is reconstruction image ``image_ids[i]``; camera_ids (C,) and
    point_ids (P,) likewise; keypoint_indices (M,): the keypoint behind each problem observation.
    """

    image_ids: np.ndarray
    camera_ids: np.ndarray
    point_ids: np.ndarray
    keypoint_indices: np.ndarray

    def image_indices(self, image_ids: Iterable[int]) -> np.ndarray:
        """Problem rows (K,) of reconstruction image ids; KeyError naming an id not in the problem."""
        return _rows("image", self.image_ids, image_ids)

    def camera_indices(self, camera_ids: Iterable[int]) -> np.ndarray:
        """Problem rows (K,) of camera ids; KeyError naming an id not in the problem."""
        return _rows("camera", self.camera_ids, camera_ids)

    def point_indices(self, point_ids: Iterable[int]) -> np.ndarray:
        """Problem rows (K,) of point ids; KeyError naming an id not in the problem."""
        return _rows("point", self.point_ids, point_ids)


def _rows(kind: str, table: np.ndarray, ids: Iterable[int]) -> np.ndarray:
    ids = np.asarray(list(ids), dtype=np.int64)
    order = np.argsort(table, kind="stable")
    pos = np.searchsorted(table[order], ids)
    pos = np.minimum(pos, max(len(table) - 1, 0))
    found = table[order][pos] == ids if len(table) else np.zeros(len(ids), dtype=bool)
    if not np.all(found):
        bad = int(ids[np.flatnonzero(~found)[0]])
        raise KeyError(f"{kind} {bad} is not in the bundle problem")
    return order[pos]


class Reconstruction:
    """A sparse model: ``cameras`` {camera_id: Camera}, ``images`` {image_id: Image}, ``points``
    {point_id: Point3D}.

    Read the dicts freely; change the structure (tracks, point3d_ids) only through the methods, which keep
    both sides consistent and raise KeyError naming an unknown id or ValueError for an invalid request.
    Poses may be set directly (``rec.images[i].cam_from_world = Rigid3(...)``).
    """

    def __init__(self) -> None:
        self.cameras: dict[int, Camera] = {}
        self.images: dict[int, Image] = {}
        self.points: dict[int, Point3D] = {}
        self._image_names: dict[str, int] = {}
        self._next_camera_id = 1
        self._next_image_id = 1
        self._next_point_id = 1

    # ----------------------------------------------------------------------------------------- lookups
    def camera(self, camera_id: int) -> Camera:
        """The camera with this id; KeyError if there is none."""
        cid = _check_id("camera", camera_id)
        try:
            return self.cameras[cid]
        except KeyError:
            raise KeyError(f"camera {cid} is not in the reconstruction") from None

    def image(self, image_id: int) -> Image:
        """The image with this id; KeyError if there is none."""
        iid = _check_id("image", image_id)
        try:
            return self.images[iid]
        except KeyError:
            raise KeyError(f"image {iid} is not in the reconstruction") from None

    def point(self, point_id: int) -> Point3D:
        """The point with this id; KeyError if there is none."""
        pid = _check_id("point", point_id)
        try:
            return self.points[pid]
        except KeyError:
            raise KeyError(f"point {pid} is not in the reconstruction") from None

    def image_id_by_name(self, name: str) -> int:
        """The id of the image called ``name``; KeyError if there is none."""
        try:
            return self._image_names[name]
        except KeyError:
            raise KeyError(f"no image named {name!r} in the reconstruction") from None

    def _keypoint(self, image_id: int, keypoint_idx) -> tuple[Image, int]:
        img = self.image(image_id)
        if isinstance(keypoint_idx, bool | np.bool_) or not isinstance(keypoint_idx, numbers.Integral):
            raise ValueError(f"keypoint index must be an integer, got {keypoint_idx!r}")
        k = int(keypoint_idx)
        if not 0 <= k < img.num_keypoints:
            raise ValueError(f"keypoint {k} of image {img.image_id} is out of range [0, {img.num_keypoints})")
        return img, k

    # ---------------------------------------------------------------------------------------- building
    def add_camera(self, camera: Camera, camera_id: int | None = None) -> int:
        """Add an intrinsic camera; returns its id (the next free one unless ``camera_id`` is given)."""
        if not isinstance(camera, Camera):
            raise TypeError(f"camera must be a raybundle.camera.Camera, got {type(camera).__name__}")
        cid = self._next_camera_id if camera_id is None else _check_id("camera", camera_id)
        if cid in self.cameras:
            raise ValueError(f"camera {cid} already exists")
        self.cameras[cid] = camera
        self._next_camera_id = max(self._next_camera_id, cid + 1)
        return cid

    def add_image(self, name: str, camera_id: int, keypoints, image_id: int | None = None,
                  cam_from_world: Rigid3 | None = None) -> int:
        """Add an image with keypoints (N, 2) pixels; returns its id. Names must be unique.

        The image is unregistered unless ``cam_from_world`` is given.
        """
        if not isinstance(name, str) or not name:
            raise ValueError(f"image name must be a non-empty string, got {name!r}")
        if name in self._image_names:
            raise ValueError(f"an image named {name!r} already exists (image {self._image_names[name]})")
        cid = _check_id("camera", camera_id)
        if cid not in self.cameras:
            raise KeyError(f"camera {cid} is not in the reconstruction")
        iid = self._next_image_id if image_id is None else _check_id("image", image_id)
        if iid in self.images:
            raise ValueError(f"image {iid} already exists")
        self.images[iid] = Image(iid, name, cid, keypoints, cam_from_world)
        self._image_names[name] = iid
        self._next_image_id = max(self._next_image_id, iid + 1)
        return iid

    def add_point(self, xyz, track: Iterable[tuple[int, int]], color=None, point_id: int | None = None,
                  error: float = UNKNOWN_ERROR) -> int:
        """Add a 3D point xyz (3,) observed by ``track`` [(image_id, keypoint_idx), ...]; returns its id.

        Sets each keypoint's ``point3d_ids``. Raises ValueError (and adds nothing) if a keypoint already
        observes a point or appears twice, KeyError for an unknown image.
        """
        pid = self._next_point_id if point_id is None else _check_id("point", point_id)
        if pid in self.points:
            raise ValueError(f"point {pid} already exists")
        pairs = [self._keypoint(i, k) for i, k in track]
        seen = set()
        for img, k in pairs:
            if img.point3d_ids[k] >= 0:
                raise ValueError(f"keypoint {k} of image {img.image_id} already observes point {img.point3d_ids[k]}")
            if (img.image_id, k) in seen:
                raise ValueError(f"track names keypoint {k} of image {img.image_id} twice")
            seen.add((img.image_id, k))
        point = Point3D(
            xyz,
            DEFAULT_COLOR if color is None else color,
            error,
            np.array([img.image_id for img, _ in pairs], dtype=np.int64),
            np.array([k for _, k in pairs], dtype=np.int64),
        )
        for img, k in pairs:
            img.point3d_ids[k] = pid
        self.points[pid] = point
        self._next_point_id = max(self._next_point_id, pid + 1)
        return pid

    def add_observation(self, point_id: int, image_id: int, keypoint_idx: int) -> None:
        """Append keypoint ``keypoint_idx`` of image ``image_id`` to the track of ``point_id``.

        ValueError if the keypoint already observes a point.
        """
        point = self.point(point_id)
        img, k = self._keypoint(image_id, keypoint_idx)
        if img.point3d_ids[k] >= 0:
            raise ValueError(f"keypoint {k} of image {img.image_id} already observes point {img.point3d_ids[k]}")
        img.point3d_ids[k] = int(point_id)
        point.track_image_ids = np.append(point.track_image_ids, img.image_id)
        point.track_keypoints = np.append(point.track_keypoints, k)

    def delete_observation(self, image_id: int, keypoint_idx: int) -> bool:
        """Remove the observation of keypoint ``keypoint_idx`` in image ``image_id`` from its point's track.

        As in COLMAP, a point left with fewer than two observations is deleted; returns True when that
        happened. ValueError if the keypoint observes no point.
        """
        img, k = self._keypoint(image_id, keypoint_idx)
        pid = int(img.point3d_ids[k])
        if pid < 0:
            raise ValueError(f"keypoint {k} of image {img.image_id} observes no 3D point")
        point = self.points[pid]
        if point.track_length <= 2:
            self.delete_point(pid)
            return True
        keep = ~((point.track_image_ids == img.image_id) & (point.track_keypoints == k))
        point.track_image_ids = point.track_image_ids[keep]
        point.track_keypoints = point.track_keypoints[keep]
        img.point3d_ids[k] = -1
        return False

    def delete_point(self, point_id: int) -> None:
        """Remove a point and clear the ``point3d_ids`` of its observations."""
        point = self.point(point_id)
        for i, k in zip(point.track_image_ids.tolist(), point.track_keypoints.tolist(), strict=True):
            self.images[i].point3d_ids[k] = -1
        del self.points[int(point_id)]

    def merge_points(self, point_a: int, point_b: int) -> int:
        """Merge point_b into point_a and return point_a's id.

        The position and colour become the track-length weighted means (as COLMAP's MergePoints3D); the
        tracks are concatenated and the error is reset to unknown. ValueError if a == b.
        """
        a, b = self.point(point_a), self.point(point_b)
        if int(point_a) == int(point_b):
            raise ValueError(f"cannot merge point {int(point_a)} with itself")
        na, nb = max(a.track_length, 1), max(b.track_length, 1)
        a.xyz = (na * a.xyz + nb * b.xyz) / (na + nb)
        a.color = _as_color((na * a.color.astype(np.float64) + nb * b.color.astype(np.float64)) / (na + nb))
        a.error = UNKNOWN_ERROR
        for i, k in zip(b.track_image_ids.tolist(), b.track_keypoints.tolist(), strict=True):
            self.images[i].point3d_ids[k] = int(point_a)
        a.track_image_ids = np.concatenate([a.track_image_ids, b.track_image_ids])
        a.track_keypoints = np.concatenate([a.track_keypoints, b.track_keypoints])
        del self.points[int(point_b)]
        return int(point_a)

    def deregister_image(self, image_id: int) -> None:
        """Drop an image's pose and delete its observations (and points left with fewer than two)."""
        img = self.image(image_id)
        for k in np.flatnonzero(img.point3d_ids >= 0).tolist():
            if img.point3d_ids[k] >= 0:  # an earlier deletion may have removed a point observed twice here
                self.delete_observation(img.image_id, k)
        img.cam_from_world = None

    # -------------------------------------------------------------------------------------- statistics
    def registered_image_ids(self) -> list[int]:
        """Ids of the images with a pose, ascending."""
        return sorted(i for i, img in self.images.items() if img.cam_from_world is not None)

    @property
    def num_cameras(self) -> int:
        return len(self.cameras)

    @property
    def num_images(self) -> int:
        return len(self.images)

    @property
    def num_registered_images(self) -> int:
        return sum(img.cam_from_world is not None for img in self.images.values())

    @property
    def num_points(self) -> int:
        return len(self.points)

    @property
    def num_observations(self) -> int:
        return sum(map(len, map(_TRACK_IMAGES, self.points.values())))  # (not track_length: 3x slower)

    @property
    def mean_track_length(self) -> float:
        """Mean number of observations per point (0 without points)."""
        return self.num_observations / self.num_points if self.points else 0.0

    @property
    def mean_reprojection_error(self) -> float:
        """Mean reprojection error in pixels over all observations in registered images (0 without any)."""
        err = self.reprojection_errors()
        return float(np.mean(err)) if err.size else 0.0

    def camera_centers(self) -> dict[int, np.ndarray]:
        """{image_id: camera centre (3,)} of the registered images."""
        return {i: self.images[i].projection_center() for i in self.registered_image_ids()}

    # ------------------------------------------------------------------------------ vectorised passes
    def _lookup_points(self, point_ids: Iterable[int] | None) -> tuple[list[int], list[Point3D]]:
        """(ids, points) of ``point_ids`` (None: every point, in dict order); KeyError naming an unknown id,
        TypeError for a non-integer."""
        if point_ids is None:
            return list(self.points), list(self.points.values())
        ids = point_ids.tolist() if isinstance(point_ids, np.ndarray) else point_ids
        pids = [operator.index(p) for p in ids]
        try:  # one dict lookup per point: the mapper asks for thousands of points many times
            return pids, [self.points[p] for p in pids]
        except KeyError:
            for p in pids:
                self.point(p)  # raises with the offending id
            raise

    def point_positions(self, point_ids: Iterable[int] | None = None) -> np.ndarray:
        """The positions (N, 3) of ``point_ids`` (default: every point, in dict order), as a new array.

        One concatenation of the (3,) vectors: np.stack of 12,000 of them took 5 ms (it reshapes each one first),
        and the mapper asks for its points hundreds of times."""
        xyz = [pt.xyz for pt in self._lookup_points(point_ids)[1]]
        return np.concatenate(xyz).reshape(-1, 3) if xyz else np.zeros((0, 3))

    def observations(self, point_ids: Iterable[int] | None = None, registered_only: bool = True) -> ObservationTable:
        """Flatten the tracks of ``point_ids`` (default: every point, in dict order) into arrays.

        registered_only: skip observations in images that have no pose.
        """
        pids, pts = self._lookup_points(point_ids)
        # One pass of attribute look-ups, reused below: a generator over the points was 0.6 s of lego's mapping.
        track_images = [p.track_image_ids for p in pts]
        lengths = np.fromiter(map(len, track_images), dtype=np.int64, count=len(pts))
        if lengths.sum() == 0:
            empty = np.zeros(0, dtype=np.int64)
            return ObservationTable(empty, empty.copy(), empty.copy(), np.zeros((0, 2)))
        obs_point = np.repeat(np.asarray(pids, dtype=np.int64), lengths)
        obs_image = np.concatenate(track_images)
        obs_kp = np.concatenate([p.track_keypoints for p in pts])
        if registered_only:
            reg = np.asarray(self.registered_image_ids(), dtype=np.int64)
            keep = np.isin(obs_image, reg)
            obs_point, obs_image, obs_kp = obs_point[keep], obs_image[keep], obs_kp[keep]
        xy = np.empty((obs_image.shape[0], 2))
        order = np.argsort(obs_image, kind="stable")
        uniq, starts = np.unique(obs_image[order], return_index=True)
        bounds = np.append(starts, order.shape[0])
        for j, iid in enumerate(uniq.tolist()):
            rows = order[bounds[j]:bounds[j + 1]]
            xy[rows] = self.images[iid].keypoints[obs_kp[rows]]
        return ObservationTable(obs_point, obs_image, obs_kp, xy)

    def _project(self, obs: ObservationTable) -> np.ndarray:
        """Pixels (M, 2) of the observed points under their images' poses and cameras."""
        m = len(obs)
        if m == 0:
            return np.zeros((0, 2))
        img_ids, img_inv = np.unique(obs.image_ids, return_inverse=True)
        imgs = [self.images[i] for i in img_ids.tolist()]
        R = np.stack([im.cam_from_world.rotation for im in imgs])
        t = np.stack([im.cam_from_world.translation for im in imgs])
        cam_ids, cam_inv = np.unique([im.camera_id for im in imgs], return_inverse=True)
        general = np.stack([get_camera_model(self.cameras[c].model).expand @ self.cameras[c].params
                            for c in cam_ids.tolist()])
        pt_ids, pt_inv = np.unique(obs.point_ids, return_inverse=True)
        X = self.point_positions(pt_ids)
        pc = np.einsum("mij,mj->mi", R[img_inv], X[pt_inv]) + t[img_inv]
        return project_general(general[cam_inv[img_inv]], pc)

    def reprojection_errors(self, point_ids: Iterable[int] | None = None,
                            observations: ObservationTable | None = None) -> np.ndarray:
        """Reprojection errors (M,) in pixels, one per observation in a registered image.

        Rows follow ``observations(point_ids)``, or the rows of ``observations`` when the caller has that table
        already (point_ids is then unused). Points behind a camera are projected all the same.
        """
        obs = self.observations(point_ids) if observations is None else observations
        if len(obs) == 0:
            return np.zeros(0)
        return np.linalg.norm(self._project(obs) - obs.xy, axis=1)

    def update_point_errors(self, point_ids: Iterable[int] | None = None) -> None:
        """Set each point's ``error`` to its mean reprojection error (−1 without registered observations)."""
        pids = list(self.points) if point_ids is None else [_check_id("point", p) for p in point_ids]
        obs = self.observations(pids)
        err = np.linalg.norm(self._project(obs) - obs.xy, axis=1) if len(obs) else np.zeros(0)
        pids_arr = np.asarray(pids, dtype=np.int64)
        order = np.argsort(pids_arr, kind="stable")
        rows = order[np.searchsorted(pids_arr[order], obs.point_ids)] if len(obs) else np.zeros(0, np.int64)
        total = np.bincount(rows, weights=err, minlength=len(pids))
        count = np.bincount(rows, minlength=len(pids))
        mean = np.where(count > 0, total / np.maximum(count, 1), UNKNOWN_ERROR)
        for p, e in zip(pids, mean.tolist(), strict=True):
            self.points[p].error = e

    # ---------------------------------------------------------------------------------------- whole model
    def transform(self, sim3: Sim3 | Rigid3) -> None:
        """Apply new_world_from_world = ``sim3`` to the model in place: X' = s·R·X + t for every point.

        Poses become cam_from_new_world = (R_c·Rᵀ, s·t_c − R_c·Rᵀ·t), which images every point at the same
        pixel (the camera frame is scaled by s, which projection ignores).
        """
        if isinstance(sim3, Rigid3):
            sim3 = Sim3.from_rigid(sim3)
        if not isinstance(sim3, Sim3):
            raise TypeError(f"transform takes a Sim3 or Rigid3, got {type(sim3).__name__}")
        if self.points:
            ids = list(self.points)
            X = sim3.apply(self.point_positions(ids))
            for p, x in zip(ids, X, strict=True):
                self.points[p].xyz = x
        Rt = sim3.rotation.T
        for img in self.images.values():
            T = img.cam_from_world
            if T is not None:
                R_new = T.rotation @ Rt
                img.cam_from_world = Rigid3(R_new, sim3.scale * T.translation - R_new @ sim3.translation)

    def copy(self) -> Reconstruction:
        """A deep copy."""
        return _copy.deepcopy(self)

    def summary(self) -> str:
        """One line of counts, e.g. for logs."""
        return (f"Reconstruction: {self.num_cameras} cameras, {self.num_registered_images}/{self.num_images} "
                f"registered images, {self.num_points} points, {self.num_observations} observations, "
                f"mean track length {self.mean_track_length:.2f}")

    def __repr__(self) -> str:
        return f"<{self.summary()}>"
