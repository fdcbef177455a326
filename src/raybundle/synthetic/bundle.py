"""Seeded synthetic bundle-adjustment problems with ground truth, shaped like the BAL data sets.

Cameras sit on a ring looking at its centre, or along a gently curving path looking sideways (a street or a
video). Each point is seen by a run of consecutive or nearby views whose length follows a truncated geometric
law (most tracks 2–5 views long, tail to ``max_track``), as in the BAL problems of Agarwal, Snavely, Seitz and
Szeliski, "Bundle Adjustment in the Large", ECCV 2010. A point is placed by back-projecting a pixel of the
track's middle view at a depth that grows with the track's baseline, and re-drawn (closer to a safe spot each
round) until every view of its track sees it in front of the camera and inside the image.

The ground truth keeps the true cameras, poses and points; the problem to solve starts from perturbed copies.
Both hold the same observations: the exact projections plus Gaussian noise, with an optional fraction of gross
outliers. Everything is vectorised over points and observations, so a problem of 1000 images, 100k points and
about 500k observations takes about a second.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.camera.models import CAMERA_MODELS, get_camera_model
from raybundle.camera.projection import project_general
from raybundle.geometry.rotation import matrix_to_rotvec, rotvec_to_matrix
from raybundle.scene.bundle_problem import BundleProblem, Observations

__all__ = ["LAYOUTS", "SyntheticOptions", "SyntheticScene", "make_problem"]

logger = logging.getLogger(__name__)

# Track length minus min_track follows a geometric law with this ratio, truncated to
# [0, max_track - min_track]; for 2..15 views it gives a mean of 5.1, with 65 % of tracks 2–5 views long.
_TRACK_RATIO = 0.78
# Probability that a track skips one view between two of its views ("nearby" rather than consecutive).
_SKIP_PROBABILITY = 0.1
# Random camera attitude jitter (radians, per axis; at most this fraction of the smaller half field of view)
# and height jitter (fraction of the camera spacing, scaled down alike for narrow fields of view).
_ATTITUDE_JITTER = math.radians(1.0)
_ATTITUDE_JITTER_FOV = 0.05
_HEIGHT_JITTER = 0.05
# Total change of heading along the "path" layout (radians).
_PATH_TURN = 0.5
# Ground-truth projections keep this fraction of the smaller image side away from the border.
_BORDER = 0.01
# Rounds of re-drawing points that some view of their track does not see.
_PLACEMENT_ROUNDS = 60
# Each round shrinks the sampled pixel window and pulls the depth toward its safe value by this factor.
_ROUND_SHRINK = 0.9
# Gross outliers are moved by a distance drawn uniformly from this range (pixels).
_OUTLIER_PX = (20.0, 100.0)
# Relative corner distortion k1 * r_max^2 of the ground-truth cameras is drawn from ±this.
_CORNER_DISTORTION = 0.05
# Per-camera focal lengths vary by ±this fraction when intrinsics are not shared.
_FOCAL_SPREAD = 0.03


@dataclass
class SyntheticOptions:
    """What ``make_problem`` builds.

    num_cameras: number of images (views).
    num_points: number of 3D points; at least ceil(num_cameras / min_track), so every view sees a point.
    layout: a name in ``LAYOUTS``: "ring" (cameras on a circle looking at its centre) or "path" (along a
        gently curving line, looking sideways). Cameras are one unit apart in both.
    camera_model: a name in ``raybundle.camera.CAMERA_MODELS``.
    shared_intrinsics: one camera shared by all images; else one camera per image, focal lengths ±3 %.
    image_size: (width, height) in pixels.
    focal: focal length in pixels.
    min_track, max_track: bounds on the number of views of a point (max_track is capped at num_cameras).
    noise_px: standard deviation (pixels, per coordinate) of the Gaussian noise on the observations.
    rotation_noise_deg: standard deviation (degrees, per axis) of the left rotation perturbing each pose.
    translation_noise, point_noise: standard deviation (per coordinate) of the perturbation of translations
        and points, as a fraction of the scene scale (the median depth of the observations).
    intrinsic_noise: relative standard deviation of the perturbation of focal lengths; k1 is perturbed so that
        the distortion at the image corner moves by the same relative amount.
    outlier_fraction: fraction of observations replaced by gross outliers, 20–100 px from the true projection
        in a uniformly random direction.
    seed: seed of ``numpy.random.default_rng``.
    """

    num_cameras: int = 20
    num_points: int = 2000
    layout: str = "ring"
    camera_model: str = "BAL"
    shared_intrinsics: bool = False
    image_size: tuple[int, int] = (1024, 768)
    focal: float = 800.0
    min_track: int = 2
    max_track: int = 15
    noise_px: float = 1.0
    rotation_noise_deg: float = 0.5
    translation_noise: float = 0.01
    point_noise: float = 0.01
    intrinsic_noise: float = 0.01
    outlier_fraction: float = 0.0
    seed: int = 0

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        _check_int("num_cameras", self.num_cameras, 2)
        _check_int("num_points", self.num_points, 1)
        _check_int("min_track", self.min_track, 2)
        _check_int("max_track", self.max_track, self.min_track)
        if self.min_track > self.num_cameras:
            raise ValueError(f"min_track ({self.min_track}) exceeds num_cameras ({self.num_cameras})")
        need = -(-self.num_cameras // self.min_track)
        if self.num_points < need:
            raise ValueError(
                f"num_points ({self.num_points}) must be at least ceil(num_cameras / min_track) = {need} "
                "so that every view sees a point"
            )
        if self.layout not in LAYOUTS:
            raise ValueError(f"unknown layout {self.layout!r}; known: {', '.join(LAYOUTS)}")
        if self.camera_model not in CAMERA_MODELS:
            raise ValueError(f"unknown camera model {self.camera_model!r}; known: {', '.join(CAMERA_MODELS)}")
        if not isinstance(self.shared_intrinsics, bool | np.bool_):
            raise ValueError(f"shared_intrinsics must be a bool, got {self.shared_intrinsics!r}")
        size = self.image_size
        if not isinstance(size, tuple | list) or len(size) != 2:
            raise ValueError(f"image_size must be (width, height), got {size!r}")
        _check_int("image_size[0]", size[0], 16)
        _check_int("image_size[1]", size[1], 16)
        _check_float("focal", self.focal, positive=True)
        for name in ("noise_px", "rotation_noise_deg", "translation_noise", "point_noise", "intrinsic_noise"):
            _check_float(name, getattr(self, name))
        _check_float("outlier_fraction", self.outlier_fraction)
        if self.outlier_fraction >= 1.0:
            raise ValueError(f"outlier_fraction must be in [0, 1), got {self.outlier_fraction}")
        _check_int("seed", self.seed, 0)


@dataclass
class SyntheticScene:
    """A synthetic problem and its truth.

    problem: perturbed cameras, poses and points with the noisy observations (where a solver starts).
    ground_truth: the true cameras, poses and points with the same observations (copies of the arrays).
    outlier_mask (M,) bool: True for the gross outliers.
    scene_scale: the median depth of the ground-truth observations, the unit of the pose and point noise.
    """

    problem: BundleProblem
    ground_truth: BundleProblem
    outlier_mask: np.ndarray
    scene_scale: float = 1.0


@dataclass
class _Rig:
    """Ground-truth camera poses of a layout: rotations (N, 3, 3) and centres (N, 3).

    spacing: mean distance between neighbouring cameras; closed: view indices wrap around (a ring);
    focus_depth: depth along the optical axes where every camera sees the scene centre (None: far is safe).
    """

    rotations: np.ndarray
    centres: np.ndarray
    spacing: float
    closed: bool
    focus_depth: float | None


def _frames_from_axes(x_axis: np.ndarray, y_axis: np.ndarray) -> np.ndarray:
    """Rotations cam_from_world (N, 3, 3) whose rows are the camera axes x, y and z = x × y in the world."""
    return np.stack([x_axis, y_axis, np.cross(x_axis, y_axis)], axis=1)


def _half_fov(options: SyntheticOptions) -> tuple[float, float]:
    """Half fields of view (radians) across the width and the height."""
    return tuple(math.atan(0.5 * side / options.focal) for side in options.image_size)


def _attitude_jitter(options: SyntheticOptions) -> float:
    return min(_ATTITUDE_JITTER, _ATTITUDE_JITTER_FOV * min(_half_fov(options)))


def _jitter(rotations: np.ndarray, jitter: float, rng: np.random.Generator) -> np.ndarray:
    wobble = rng.normal(0.0, jitter, size=(rotations.shape[0], 3))
    return rotvec_to_matrix(wobble) @ rotations


def _ring_rig(options: SyntheticOptions, rng: np.random.Generator) -> _Rig:
    """Cameras on a horizontal circle of circumference n (world y is down), looking at its centre."""
    n, jitter = options.num_cameras, _attitude_jitter(options)
    radius = n / (2.0 * np.pi)
    theta = 2.0 * np.pi * np.arange(n) / n
    out = np.column_stack([np.cos(theta), np.zeros(n), np.sin(theta)])
    centres = radius * out
    centres[:, 1] = rng.normal(0.0, _HEIGHT_JITTER * jitter / _ATTITUDE_JITTER, size=n)
    down = np.tile([0.0, 1.0, 0.0], (n, 1))
    x_axis = np.cross(down, -out)  # x = y × z with z = −out (towards the centre)
    rotations = _jitter(_frames_from_axes(x_axis, down), jitter, rng)
    return _Rig(rotations, centres, 2.0 * radius * math.sin(np.pi / n), True, radius)


def _path_rig(options: SyntheticOptions, rng: np.random.Generator) -> _Rig:
    """Cameras about one unit apart along a gently curving horizontal line, moving along their x axis.

    The heading turns by _PATH_TURN in all, or less where a track's views would turn by more than half the
    half field of view.
    """
    n, jitter = options.num_cameras, _attitude_jitter(options)
    turn = min(_PATH_TURN / (n - 1), 0.5 * _half_fov(options)[0] / min(options.max_track, n))
    heading = turn * (np.arange(n) - 0.5 * (n - 1))
    mid = 0.5 * (heading[1:] + heading[:-1])
    direction = np.column_stack([np.cos(mid), np.zeros(n - 1), np.sin(mid)])
    steps = rng.uniform(0.9, 1.1, size=n - 1)[:, None] * direction
    centres = np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    centres -= centres.mean(axis=0)
    centres[:, 1] = rng.normal(0.0, _HEIGHT_JITTER * jitter / _ATTITUDE_JITTER, size=n)
    x_axis = np.column_stack([np.cos(heading), np.zeros(n), np.sin(heading)])
    down = np.tile([0.0, 1.0, 0.0], (n, 1))
    rotations = _jitter(_frames_from_axes(x_axis, down), jitter, rng)
    return _Rig(rotations, centres, float(np.mean(np.linalg.norm(steps, axis=1))), False, None)


Layout = Callable[[SyntheticOptions, np.random.Generator], _Rig]
LAYOUTS: dict[str, Layout] = {"ring": _ring_rig, "path": _path_rig}


def make_problem(options: SyntheticOptions | None = None, **overrides) -> SyntheticScene:
    """Build a seeded synthetic bundle-adjustment problem and its ground truth.

    ``overrides`` replace fields of ``options`` (default ``SyntheticOptions()``), e.g.
    ``make_problem(num_cameras=100, seed=3)``. Returns a ``SyntheticScene`` whose problems hold
    ``num_cameras`` images, ``num_points`` points (P, 3) and M observations; image_camera (I,), cam_from_world
    (I, 6), outlier_mask (M,). Observations are ordered by point, then by view along the track.
    Raises ValueError for bad or unknown options.
    """
    options = SyntheticOptions() if options is None else options
    if overrides:
        known = {f.name for f in dataclasses.fields(SyntheticOptions)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown option(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        options = dataclasses.replace(options, **overrides)
    options.check()
    rng = np.random.default_rng(options.seed)
    n_img = options.num_cameras
    width, height = int(options.image_size[0]), int(options.image_size[1])

    rig = LAYOUTS[options.layout](options, rng)
    true_rotvec = matrix_to_rotvec(rig.rotations)
    rotations = rotvec_to_matrix(true_rotvec)  # re-derived so projections match the stored rotation vectors
    translations = -np.einsum("nij,nj->ni", rotations, rig.centres)

    cameras, image_camera, general = _true_cameras(options, rng)
    bounds = _image_bounds(options.camera_model, width, height)

    lengths, offsets = _draw_tracks(options, rng)
    obs_point, obs_pos, ptr = _expand_tracks(lengths)
    starts = _draw_starts(lengths, offsets, n_img, rig.closed, rng)
    obs_image = starts[obs_point] + offsets[obs_point, obs_pos]
    ref_image = starts + offsets[np.arange(lengths.shape[0]), (lengths - 1) // 2]
    if rig.closed:
        obs_image %= n_img
        ref_image %= n_img

    points = _place_points(
        options, rig, rotations, translations, general[image_camera], bounds,
        lengths, offsets, obs_point, obs_image, ptr, ref_image, rng,
    )  # fmt: skip

    obs_general = general[image_camera[obs_image]]
    pc = np.einsum("mij,mj->mi", rotations[obs_image], points[obs_point]) + translations[obs_image]
    uv = project_general(obs_general, pc)
    scene_scale = float(np.median(pc[:, 2]))

    m = uv.shape[0]
    xy = uv + rng.normal(0.0, options.noise_px, size=(m, 2))
    outlier_mask = np.zeros(m, dtype=bool)
    n_out = round(options.outlier_fraction * m)
    if n_out:
        idx = rng.choice(m, size=n_out, replace=False)
        outlier_mask[idx] = True
        dist = rng.uniform(*_OUTLIER_PX, size=n_out)
        angle = rng.uniform(0.0, 2.0 * np.pi, size=n_out)
        xy[idx] = uv[idx] + dist[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])

    true_poses = np.column_stack([true_rotvec, translations])
    truth = BundleProblem(
        cameras=cameras,
        image_camera=image_camera.copy(),
        cam_from_world=true_poses,
        points=points,
        observations=Observations(obs_image.copy(), obs_point.copy(), xy.copy()),
    )
    problem = BundleProblem(
        cameras=_perturb_cameras(cameras, options, width, height, rng),
        image_camera=image_camera.copy(),
        cam_from_world=_perturb_poses(true_rotvec, translations, options, scene_scale, rng),
        points=points + rng.normal(0.0, options.point_noise * scene_scale, size=points.shape),
        observations=Observations(obs_image, obs_point, xy),
    )
    return SyntheticScene(problem, truth, outlier_mask, scene_scale)


def _check_int(name: str, value, lower: int) -> None:
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < lower:
        raise ValueError(f"{name} must be at least {lower}, got {value}")


def _check_float(name: str, value, positive: bool = False) -> None:
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if value < 0 or (positive and value == 0):
        raise ValueError(f"{name} must be {'positive' if positive else 'non-negative'}, got {value}")


def _corner_radius2(width: int, height: int, focal: float) -> float:
    """Squared normalised radius of the image corner."""
    return ((0.5 * width) ** 2 + (0.5 * height) ** 2) / focal**2


def _principal_point(model: str, width: int, height: int) -> tuple[float, float]:
    """BAL: 0. COLMAP models: the image centre ((w − 1)/2, (h − 1)/2), pixel (0, 0) being the top-left one."""
    return (0.0, 0.0) if get_camera_model(model).colmap_id < 0 else (0.5 * (width - 1), 0.5 * (height - 1))


def _image_bounds(model: str, width: int, height: int) -> np.ndarray:
    """(2, 2) [[u_min, v_min], [u_max, v_max]] that ground-truth projections keep inside (with a border)."""
    cx, cy = _principal_point(model, width, height)
    half = np.array([0.5 * width, 0.5 * height]) - _BORDER * min(width, height)
    centre = np.array([cx, cy])
    return np.stack([centre - half, centre + half])


def _true_cameras(options: SyntheticOptions, rng: np.random.Generator):
    """Ground-truth cameras, image_camera (I,) and general parameters (C, 8) of each camera."""
    spec = get_camera_model(options.camera_model)
    width, height = int(options.image_size[0]), int(options.image_size[1])
    n_cam = 1 if options.shared_intrinsics else options.num_cameras
    image_camera = np.zeros(options.num_cameras, np.int64) if n_cam == 1 else np.arange(n_cam, dtype=np.int64)
    focal = np.full(n_cam, float(options.focal))
    if not options.shared_intrinsics:
        focal *= 1.0 + rng.uniform(-_FOCAL_SPREAD, _FOCAL_SPREAD, size=n_cam)
    corner = rng.uniform(-_CORNER_DISTORTION, _CORNER_DISTORTION, size=n_cam)
    general = np.zeros((n_cam, 8))
    general[:, 0] = general[:, 1] = focal
    general[:, 2:4] = _principal_point(options.camera_model, width, height)
    general[:, 4] = corner / np.array([_corner_radius2(width, height, f) for f in focal])
    expand = spec.expand
    general[:, 4:] *= expand[4:].any(axis=1)  # models without distortion terms keep them at 0
    # Each model parameter is a copy of the general parameters it feeds (fx = fy = f for one-focal models).
    params = (general @ expand) / expand.sum(axis=0)
    cameras = [Camera(spec.name, p, width, height) for p in params]
    return cameras, image_camera, params @ expand.T


def _draw_tracks(options: SyntheticOptions, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Track lengths (P,) and view offsets (P, L_max) from each track's first view (0, then steps 1 or 2)."""
    n_img, n_pts = options.num_cameras, options.num_points
    lo, hi = options.min_track, min(options.max_track, n_img)
    weights = _TRACK_RATIO ** np.arange(hi - lo + 1)
    lengths = lo + rng.choice(hi - lo + 1, size=n_pts, p=weights / weights.sum())
    steps = 1 + (rng.random((n_pts, hi - 1)) < _SKIP_PROBABILITY)
    steps[np.arange(hi - 1)[None, :] >= (lengths - 1)[:, None]] = 0
    # The first points tile the views one after another without skips, so that every view sees a point.
    tile = np.cumsum(lengths) - lengths < n_img
    steps[tile] = np.minimum(steps[tile], 1)
    offsets = np.concatenate([np.zeros((n_pts, 1), np.int64), np.cumsum(steps, axis=1)], axis=1)
    too_wide = offsets[:, -1] > n_img - 1
    offsets[too_wide] = np.minimum(offsets[too_wide], np.arange(hi))
    return lengths, offsets


def _expand_tracks(lengths: np.ndarray):
    """Per observation its point (M,) and position in its track (M,); ptr (P,): each point's first one."""
    ptr = np.cumsum(lengths) - lengths
    obs_point = np.repeat(np.arange(lengths.shape[0]), lengths)
    obs_pos = np.arange(obs_point.shape[0]) - ptr[obs_point]
    return obs_point, obs_pos, ptr


def _draw_starts(lengths, offsets, n_img: int, closed: bool, rng: np.random.Generator) -> np.ndarray:
    """First view of each track (P,): the first points tile the views, the others start at random."""
    span = offsets[np.arange(lengths.shape[0]), lengths - 1]
    tile_start = np.cumsum(lengths) - lengths
    tile = tile_start < n_img
    if closed:
        starts = rng.integers(0, n_img, size=lengths.shape[0])
    else:
        # Drawn from [-span, n) then clipped, so that the end views are seen about as often as the others.
        starts = np.clip(rng.integers(-span, n_img), 0, n_img - 1 - span)
    starts[tile] = np.minimum(tile_start[tile], n_img - 1 - span[tile]) if not closed else tile_start[tile]
    return starts


def _segments(ptr: np.ndarray, lengths: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """Indices of the observations of the selected points, concatenated."""
    lens = lengths[sel]
    first = np.repeat(ptr[sel] - (np.cumsum(lens) - lens), lens)
    return first + np.arange(lens.sum())


def _place_points(
    options, rig, rotations, translations, image_general, bounds,
    lengths, offsets, obs_point, obs_image, ptr, ref_image, rng,
) -> np.ndarray:  # fmt: skip
    """World points (P, 3), each in front of and inside the image of every view of its track.

    A point is a pixel of its track's middle view back-projected (pinhole) to a depth of 3–10 camera spacings,
    more for long baselines; points some view misses are re-drawn with a smaller pixel window and a depth
    pulled toward the layout's safe depth (the ring's centre, or far away for a path).
    """
    width, height = int(options.image_size[0]), int(options.image_size[1])
    n_pts = lengths.shape[0]
    focal = image_general[:, :2]
    half_tan = 0.5 * (bounds[1] - bounds[0]) / focal  # (I, 2) half field of view, as tangents
    span = offsets[np.arange(n_pts), lengths - 1] * rig.spacing
    # Depth at which the views at the ends of the track see the middle at 60 % of the half-width.
    fov_depth = span / (1.2 * half_tan[ref_image, 0])
    r2_limit = 2.0 * _corner_radius2(width, height, float(np.min(focal)))

    points = np.empty((n_pts, 3))
    pending = np.arange(n_pts)
    for k in range(_PLACEMENT_ROUNDS):
        ref = ref_image[pending]
        depth = rig.spacing * rng.uniform(3.0, 10.0, size=pending.shape[0])
        depth = np.maximum(depth, fov_depth[pending] * rng.uniform(1.0, 1.5, size=pending.shape[0]))
        shrink = _ROUND_SHRINK**k
        if rig.focus_depth is None:
            depth /= shrink
        else:
            depth = np.minimum(depth, rig.focus_depth * rng.uniform(0.5, 1.5, size=pending.shape[0]))
            depth = rig.focus_depth + (depth - rig.focus_depth) * shrink
        # Leave room for the other views' shift of span/2 at this depth.
        room = 0.9 * half_tan[ref]
        room[:, 0] -= 0.5 * span[pending] / depth
        room = np.maximum(room, 0.05 * half_tan[ref]) * shrink
        xy = rng.uniform(-1.0, 1.0, size=(pending.shape[0], 2)) * room
        cam = depth[:, None] * np.column_stack([xy, np.ones(pending.shape[0])])
        points[pending] = np.einsum("nji,nj->ni", rotations[ref], cam - translations[ref])

        obs = _segments(ptr, lengths, pending)
        img = obs_image[obs]
        pc = np.einsum("mij,mj->mi", rotations[img], points[obs_point[obs]]) + translations[img]
        z = pc[:, 2]
        safe_z = np.where(z > 0, z, 1.0)
        r2 = (pc[:, 0] ** 2 + pc[:, 1] ** 2) / safe_z**2
        uv = project_general(image_general[img], pc)
        inside = np.all((uv >= bounds[0]) & (uv <= bounds[1]), axis=1)
        ok = (z > 1e-3 * rig.spacing) & (r2 < r2_limit) & inside
        bad = np.zeros(n_pts, dtype=bool)
        bad[obs_point[obs[~ok]]] = True
        pending = np.flatnonzero(bad)
        logger.debug("placement round %d: %d points to re-draw", k, pending.size)
        if pending.size == 0:
            return points
    raise RuntimeError(f"could not place {pending.size} points inside every view of their tracks")


def _perturb_cameras(cameras, options: SyntheticOptions, width: int, height: int, rng: np.random.Generator):
    """Initial cameras: focal lengths scaled by 1 + N(0, σ); k1 moved so the corner distortion moves alike."""
    out = []
    for cam in cameras:
        spec = get_camera_model(cam.model)
        params = cam.params.copy()
        focal_idx = spec.focal_indices()
        params[focal_idx] *= 1.0 + rng.normal(0.0, options.intrinsic_noise, size=len(focal_idx))
        k1_idx = np.flatnonzero(spec.expand[4])
        if k1_idx.size:
            f = float(np.mean(cam.params[focal_idx]))
            r2 = _corner_radius2(width, height, f)
            params[k1_idx] += rng.normal(0.0, options.intrinsic_noise) / r2
        out.append(Camera(cam.model, params, width, height))
    return out


def _perturb_poses(rotvec, translations, options: SyntheticOptions, scale: float, rng: np.random.Generator):
    """Initial poses (I, 6): R ← exp(δ)·R with δ ~ N(0, σ_rot) per axis, t ← t + N(0, σ_t·scale)."""
    n = rotvec.shape[0]
    delta = rng.normal(0.0, math.radians(options.rotation_noise_deg), size=(n, 3))
    rot = matrix_to_rotvec(rotvec_to_matrix(delta) @ rotvec_to_matrix(rotvec))
    trans = translations + rng.normal(0.0, options.translation_noise * scale, size=(n, 3))
    return np.column_stack([rot, trans])
