"""PatchMatch multi-view stereo: a depth and a normal per pixel of every image of a dense workspace.

The method follows Schönberger, Zheng, Pollefeys & Frahm, "Pixelwise View Selection for Unstructured Multi-View
Stereo" (ECCV 2016; COLMAP's ``patch_match_stereo``) in its costs and passes, and Galliani, Lasinger & Schindler,
"Massively Parallel Multiview Stereopsis by Surface Normal Diffusion" (ICCV 2015, Gipuma) in its schedule:

- random initialisation (inverse depth uniform in the image's depth range, normals facing the camera), with the
  sparse points as seeds where they project;
- red–black checkerboard sweeps: all pixels of one colour update at once from the hypotheses of neighbours of
  the other colour (at distances 1 and 5 along rows and columns), which parallelises over every row;
- the cost of a hypothesis in one source view is 1 − NCC of a bilaterally weighted window (radius
  ``window_radius``, sampled every ``window_step`` pixels) warped by the homography of its plane; a view set
  cost is the mean of the ``best_k`` lowest source costs (Gipuma's selection);
- refinement by one random hypothesis and three perturbations of the best, shrinking by half each iteration;
- a second, geometric pass (COLMAP's ``geom_consistency``) adds ``geom_weight``·min(forward–backward reprojection
  error, ``geom_max_error``) against each source's photometric depth map, starting from the photometric maps;
- filtering: a pixel keeps its depth when at least ``filter_min_num_consistent`` sources see it with NCC at least
  ``filter_min_ncc``, a triangulation angle of at least ``filter_min_triangulation_angle_deg`` and (geometric
  pass) a forward–backward error of at most ``filter_geom_max_error`` px. By default (None) that is half the
  image's sources, rounded up, but at least two and at most three: three of five or six sources, COLMAP's two
  where an image has four or fewer (so that a short sequence, whose views see less of each other, is not
  emptied).

The default schedule is coarse to fine, for speed on a CPU: five iterations at half resolution, one at full
resolution from that start, then one geometric iteration. On the 16 templeSparseRing views, with the same
filter, it fuses a cloud of about the same precision and completeness as five full-resolution iterations and
two geometric ones (0.954 and 0.936 against 0.945 and 0.951), in under half the time. Three consistent sources
where there are five or more, not COLMAP's two, then trade completeness for precision: with two, a depth that
two sources happen to share at a silhouette edge or on the dark cloth behind the object survives into the
fusion (``benchmarks/results/mvs.md`` has both).

Pixels whose window has (almost) no texture (standard deviation below ``min_texture``) are never matched: NCC is
undefined there, and on the black backgrounds of turntable data they are most of the image. A pixel whose window
is textured but whose own 3×3 neighbourhood is flat (``min_local_texture``) is matched, so that it carries
hypotheses to its neighbours, but loses its depth in the final maps: its depth is the textured part's, which
beside an occluding edge is the foreground's (the "fattening" of PatchMatch's windows).

Maps are written to the workspace as soon as each is done, and a later run skips maps already on disk (resume).
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from raybundle.dense._patch_match_kernels import consistent_sources, patch_match_sweeps
from raybundle.dense.view_selection import ViewSelectionOptions, depth_ranges, select_source_views
from raybundle.dense.workspace import Workspace
from raybundle.errors import InputError
from raybundle.io.colmap import read_model
from raybundle.io.colmap_dense import read_array, write_array
from raybundle.io.images import read_image
from raybundle.scene.reconstruction import Reconstruction

__all__ = ["ImageDepthStats", "PatchMatchOptions", "PatchMatchSummary", "patch_match"]

log = logging.getLogger(__name__)

# Neighbours whose hypotheses a pixel tries: the other colour of the checkerboard, near and far.
_NEIGHBOURS = np.array([[-1, 0], [1, 0], [0, -1], [0, 1], [-5, 0], [5, 0], [0, -5], [0, 5]], dtype=np.int64)


@dataclass
class PatchMatchOptions:
    """Options of ``patch_match`` (COLMAP's names where it has one; defaults tuned for 2 CPU cores).

    window_radius, window_step: the NCC window (pixels) and its sampling; num_iterations / geom_iterations:
    red–black iterations of the photometric / geometric pass; best_k: sources averaged in the cost;
    sigma_color: bilateral weight on intensity in [0, 1] (sigma_spatial: on distance, None: window_radius);
    geom_consistency: run the geometric pass; geom_weight, geom_max_error: its cost term (px);
    filter_*: the final filtering (see the module docstring); min_texture: least window standard deviation
    (intensity in [0, 1]) to match a pixel; min_local_texture, local_texture_radius: least standard deviation of
    a pixel's own (2r + 1)² neighbourhood for it to keep its depth in the final maps (those that fusion reads;
    0: off); min_normal_cos: least cosine between a normal and the viewing ray;
    perturbation: first relative depth (and normal) perturbation; view_selection: the sources; multi_scale:
    first solve at half resolution (``num_iterations``) and start the full-resolution photometric pass from it,
    which then runs ``fine_iterations``;
    image_names: compute only these reference images (None: all); seed: of the hash that draws random
    hypotheses.
    """

    window_radius: int = 5
    window_step: int = 2
    num_iterations: int = 5
    geom_iterations: int = 1
    best_k: int = 3
    sigma_color: float = 0.2
    sigma_spatial: float | None = None
    geom_consistency: bool = True
    geom_weight: float = 0.3
    geom_max_error: float = 3.0
    filter_min_ncc: float = 0.1
    filter_min_triangulation_angle_deg: float = 3.0
    filter_min_num_consistent: int | None = None
    filter_geom_max_error: float = 1.0
    min_texture: float = 0.01
    min_local_texture: float = 0.01
    local_texture_radius: int = 1
    min_normal_cos: float = 0.1
    perturbation: float = 0.2
    view_selection: ViewSelectionOptions = field(default_factory=ViewSelectionOptions)
    multi_scale: bool = True
    fine_iterations: int = 1
    image_names: list[str] | None = None
    seed: int = 0

    def check(self) -> None:
        if self.window_radius < 1 or self.window_step < 1 or self.window_step > self.window_radius:
            raise ValueError(f"window_radius must be >= 1 and window_step in [1, window_radius], got "
                             f"{self.window_radius}, {self.window_step}")
        if self.num_iterations < 1 or self.fine_iterations < 1 or self.geom_iterations < 0 or self.best_k < 1:
            raise ValueError("num_iterations, fine_iterations and best_k must be >= 1, geom_iterations >= 0")
        if not (self.sigma_color > 0 and (self.sigma_spatial is None or self.sigma_spatial > 0)):
            raise ValueError("sigma_color and sigma_spatial must be positive")
        if not (-1 <= self.filter_min_ncc <= 1 and (self.filter_min_num_consistent is None
                                                    or self.filter_min_num_consistent >= 0)):
            raise ValueError("filter_min_ncc must lie in [-1, 1] and filter_min_num_consistent be None or >= 0")
        if not (0 <= self.min_normal_cos < 1 and 0 < self.perturbation <= 1 and self.min_texture >= 0
                and self.min_local_texture >= 0 and self.local_texture_radius >= 1):
            raise ValueError("min_normal_cos in [0, 1), perturbation in (0, 1], min_texture >= 0, "
                             "min_local_texture >= 0, local_texture_radius >= 1")
        self.view_selection.check()


@dataclass
class ImageDepthStats:
    """One reference image: its sources (names), depth range, fraction of pixels with a depth after each pass,
    seconds per pass, and ``skipped`` (why, or None)."""

    name: str
    sources: list[str]
    depth_range: tuple[float, float] | None
    valid_fraction_photometric: float = 0.0
    valid_fraction_geometric: float = 0.0
    seconds_photometric: float = 0.0
    seconds_geometric: float = 0.0
    resumed: bool = False
    skipped: str | None = None


@dataclass
class PatchMatchSummary:
    """images: {name: ImageDepthStats}; seconds: per stage (``load``, ``photometric``, ``geometric``), and inside
    the passes the kernels' share (``sweeps``: propagation and refinement, ``filter``: the consistency count)."""

    images: dict[str, ImageDepthStats]
    seconds: dict[str, float]


@dataclass
class _View:
    """An image ready for the kernels: gray (H, W) float32 in [0, 1], K (3, 3), cam_from_world (R, t)."""

    name: str
    gray: np.ndarray
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray


def _load_views(ws: Workspace, rec: Reconstruction) -> tuple[dict[int, _View], dict[int, str]]:
    views, failed = {}, {}
    for iid in rec.registered_image_ids():
        img = rec.images[iid]
        cam = rec.cameras[img.camera_id]
        if cam.model not in ("PINHOLE", "SIMPLE_PINHOLE"):
            raise InputError(ws.sparse_dir, f"camera {img.camera_id} is {cam.model}: run the undistortion first")
        fx, fy, cx, cy = (cam.params[0], cam.params[0], *cam.params[1:3]) if cam.model == "SIMPLE_PINHOLE" else \
            cam.params
        try:
            gray = read_image(ws.image_path(img.name), grayscale=True).astype(np.float32) / 255.0
        except InputError as exc:
            log.warning("skipping image %s: %s", img.name, exc)
            failed[iid] = str(exc)
            continue
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
        views[iid] = _View(img.name, gray, K, img.cam_from_world.rotation, img.cam_from_world.translation)
    return views, failed


def _window_offsets(radius: int, step: int) -> np.ndarray:
    r = np.arange(-radius, radius + 1, step)
    return np.array([(dx, dy) for dy in r for dx in r], dtype=np.int64)


def _textured(gray: np.ndarray, radius: int, min_std: float) -> np.ndarray:
    """Pixels whose (2r+1)² window has a standard deviation above min_std."""
    import cv2

    k = (2 * radius + 1, 2 * radius + 1)
    mean = cv2.blur(gray, k, borderType=cv2.BORDER_REFLECT)
    sq = cv2.blur(gray * gray, k, borderType=cv2.BORDER_REFLECT)
    return (sq - mean * mean) > min_std * min_std


def _stack(arrays: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Pad (H_i, W_i) float32 arrays into (S, H, W) and return it with their sizes (S, 2)."""
    hh = max(a.shape[0] for a in arrays)
    ww = max(a.shape[1] for a in arrays)
    out = np.zeros((len(arrays), hh, ww), dtype=np.float32)
    for k, a in enumerate(arrays):
        out[k, : a.shape[0], : a.shape[1]] = a
    return out, np.array([a.shape for a in arrays], dtype=np.int64)


def _relative(ref: _View, src: _View) -> tuple[np.ndarray, np.ndarray]:
    """src_from_ref: (R (3, 3), t (3,))."""
    R = src.R @ ref.R.T
    return R, src.t - R @ ref.t


def _seeds(rec: Reconstruction, iid: int, view: _View, active: np.ndarray, depth_range) -> tuple[np.ndarray,
                                                                                                 np.ndarray]:
    """Initial depth (H, W) float32 (0 = draw at random) and normal maps: the sparse points where they project."""
    h, w = view.gray.shape
    depth = np.zeros((h, w), np.float32)
    normal = np.zeros((h, w, 3), np.float32)
    img = rec.images[iid]
    pids = img.point3d_ids[img.point3d_ids >= 0]
    if pids.size:
        xyz = np.array([rec.points[int(p)].xyz for p in pids.tolist()])
        pc = xyz @ view.R.T + view.t
        ok = (pc[:, 2] > depth_range[0]) & (pc[:, 2] < depth_range[1])
        uv = pc[ok] @ view.K.T
        u = np.rint(uv[:, 0] / uv[:, 2]).astype(np.int64)
        v = np.rint(uv[:, 1] / uv[:, 2]).astype(np.int64)
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        u, v, z = u[inside], v[inside], pc[ok][inside, 2]
        keep = active[v, u]
        u, v, z = u[keep], v[keep], z[keep]
        depth[v, u] = z
        ray = np.column_stack([u, v, np.ones_like(u)]) @ np.linalg.inv(view.K).T
        normal[v, u] = -ray / np.linalg.norm(ray, axis=1, keepdims=True)
    return depth, normal


def _run_pass(ref: _View, srcs: list[_View], active, depth, normal, depth_range, options: PatchMatchOptions,
              geom: bool, src_depths: list[np.ndarray] | None, iterations: int, initialise: bool,
              timings: dict | None = None):
    """Sweeps then filtering; returns filtered (depth, normal) and the unfiltered cost."""
    offs = _window_offsets(options.window_radius, options.window_step)
    images, hw = _stack([s.gray for s in srcs])
    rel = [_relative(ref, s) for s in srcs]
    rs = np.ascontiguousarray(np.stack([r for r, _ in rel]))
    ts = np.ascontiguousarray(np.stack([t for _, t in rel]))
    ks = np.ascontiguousarray(np.stack([s.K for s in srcs]))
    kinv_s = np.ascontiguousarray(np.stack([np.linalg.inv(s.K) for s in srcs]))
    kinv = np.linalg.inv(ref.K)
    if geom:
        sd, _ = _stack(src_depths)
    else:
        sd = np.zeros((len(srcs), 1, 1), np.float32)
    sigma_spatial = options.sigma_spatial or float(options.window_radius)
    fparams = np.array([options.sigma_color, sigma_spatial, depth_range[0], depth_range[1], options.perturbation,
                        options.geom_weight, options.geom_max_error, options.min_normal_cos])
    iparams = np.array([iterations, min(options.best_k, len(srcs)), options.seed, int(initialise)], dtype=np.int64)
    cost = np.full(depth.shape, 2.0, np.float32)
    t0 = time.perf_counter()
    patch_match_sweeps(ref.gray, active, images, hw, ref.K, kinv, ks, rs, ts, kinv_s, sd, geom, depth, normal, cost,
                       _NEIGHBOURS, offs, fparams, iparams)
    t1 = time.perf_counter()
    centres = np.stack([-(r.T @ t) for r, t in rel])
    ffilter = np.array([options.sigma_color, sigma_spatial, 1.0 - options.filter_min_ncc,
                        math.cos(math.radians(options.filter_min_triangulation_angle_deg)),
                        options.filter_geom_max_error])
    counts = np.zeros(depth.shape, np.int32)
    consistent_sources(ref.gray, active, images, hw, ref.K, kinv, ks, rs, ts, kinv_s, sd, geom, depth, normal, offs,
                       centres, ffilter, counts)
    if timings is not None:
        timings["sweeps"] = timings.get("sweeps", 0.0) + t1 - t0
        timings["filter"] = timings.get("filter", 0.0) + time.perf_counter() - t1
    keep = active & (counts >= _required_sources(options.filter_min_num_consistent, len(srcs))) & (depth > 0)
    return np.where(keep, depth, 0).astype(np.float32), np.where(keep[:, :, None], normal, 0).astype(np.float32), cost


def _required_sources(min_consistent: int | None, num_sources: int) -> int:
    """Consistent sources a pixel needs: ``min_consistent`` when given, else half the sources (rounded up),
    clamped to [2, 3] and to the number of sources."""
    if min_consistent is not None:
        return min_consistent
    return min(num_sources, max(2, min(3, (num_sources + 1) // 2)))


def _downscale_view(v: _View) -> _View:
    import cv2

    h, w = v.gray.shape
    small = cv2.resize(v.gray, ((w + 1) // 2, (h + 1) // 2), interpolation=cv2.INTER_AREA)
    sx, sy = small.shape[1] / w, small.shape[0] / h
    K = v.K.copy()
    K[0] *= sx
    K[1] *= sy
    K[0, 2] = (v.K[0, 2] + 0.5) * sx - 0.5
    K[1, 2] = (v.K[1, 2] + 0.5) * sy - 0.5
    return _View(v.name, small, K, v.R, v.t)


def patch_match(workspace: Workspace | str | os.PathLike, options: PatchMatchOptions | None = None,
                progress: Callable[[int, int], None] | None = None) -> PatchMatchSummary:
    """Compute (or resume) the photometric and, with ``geom_consistency``, the geometric depth and normal maps of
    every image of the workspace, writing them into ``stereo/`` with ``patch-match.cfg`` and ``fusion.cfg``.

    progress(done, total) is called after each map. InputError for a workspace without a model, without points or
    with distorted cameras. An image that cannot be read, or that has no source view or depth range, is skipped
    with a warning and reported in the summary.
    """
    options = options or PatchMatchOptions()
    options.check()
    ws = workspace if isinstance(workspace, Workspace) else Workspace(workspace)
    seconds = {"load": 0.0, "photometric": 0.0, "geometric": 0.0, "sweeps": 0.0, "filter": 0.0}
    t0 = time.perf_counter()
    rec = read_model(ws.sparse_dir)
    if not rec.points:
        raise InputError(ws.sparse_dir, "the sparse model has no points: depth ranges and source views need them")
    ws.make_dirs()
    views, failed = _load_views(ws, rec)
    ranges = depth_ranges(rec)
    sources = select_source_views(rec, options.view_selection)
    stats: dict[str, ImageDepthStats] = {}
    todo = []
    for iid in rec.registered_image_ids():
        name = rec.images[iid].name
        src = [s for s in sources.get(iid, []) if s in views]
        if options.image_names is not None and name not in options.image_names:
            continue
        st = stats[name] = ImageDepthStats(name, [views[s].name for s in src], ranges.get(iid))
        if iid in failed:
            st.skipped = failed[iid]
        elif not src:
            st.skipped = "no source view shares enough sparse points at a sufficient triangulation angle"
        elif iid not in ranges:
            st.skipped = "no sparse point in front of the camera: no depth range"
        else:
            todo.append((iid, src))
            continue
        log.warning("skipping image %s: %s", name, st.skipped)
    ws.write_configs({stats[rec.images[i].name].name: stats[rec.images[i].name].sources for i, _ in todo})
    seconds["load"] = time.perf_counter() - t0
    passes = ["photometric", "geometric"] if options.geom_consistency else ["photometric"]
    total, done = len(todo) * len(passes), 0
    maps: dict[int, np.ndarray] = {}
    for kind in passes:
        for iid, src in todo:
            view = views[iid]
            st = stats[view.name]
            dpath, npath = ws.depth_map_path(view.name, kind), ws.normal_map_path(view.name, kind)
            os.makedirs(os.path.dirname(dpath), exist_ok=True)
            os.makedirs(os.path.dirname(npath), exist_ok=True)
            if os.path.isfile(dpath) and os.path.isfile(npath):
                try:
                    depth = read_array(dpath)
                    if depth.shape == view.gray.shape:
                        if kind == "photometric":
                            maps[iid] = depth
                        setattr(st, f"valid_fraction_{kind}", float(np.mean(depth > 0)))
                        st.resumed = True
                        done += 1
                        if progress is not None:
                            progress(done, total)
                        continue
                except InputError:
                    pass  # a broken map from an interrupted run: compute it again
            t1 = time.perf_counter()
            active = _textured(view.gray, options.window_radius, options.min_texture)
            if kind == "photometric":
                depth, normal = _seeds(rec, iid, view, active, ranges[iid])
                if options.multi_scale:
                    depth, normal = _coarse(view, [views[s] for s in src], active, depth, normal, ranges[iid], options)
                iterations = options.fine_iterations if options.multi_scale else options.num_iterations
                depth, normal, _ = _run_pass(view, [views[s] for s in src], active, depth, normal, ranges[iid],
                                             options, False, None, iterations, True, seconds)
                maps[iid] = depth
            else:
                depth = maps[iid].copy()
                normal = read_array(ws.normal_map_path(view.name, "photometric")).copy()
                src_depths = [_source_depth(ws, s, views[s], maps) for s in src]
                depth, normal, _ = _run_pass(view, [views[s] for s in src], active, depth, normal, ranges[iid],
                                             options, True, src_depths, options.geom_iterations, True, seconds)
            if kind == passes[-1] and options.min_local_texture > 0:
                # The maps that fusion reads keep no pixel whose own neighbourhood is flat: its depth came from the
                # textured part of its window, which at an occluding edge is the foreground beside it.
                local = _textured(view.gray, options.local_texture_radius, options.min_local_texture)
                depth = np.where(local, depth, 0).astype(np.float32)
                normal = np.where(local[:, :, None], normal, 0).astype(np.float32)
            write_array(npath, normal)
            write_array(dpath, depth)  # last: its presence marks the pair as finished
            dt = time.perf_counter() - t1
            seconds[kind] += dt
            setattr(st, f"seconds_{kind}", dt)
            setattr(st, f"valid_fraction_{kind}", float(np.mean(depth > 0)))
            done += 1
            if progress is not None:
                progress(done, total)
    return PatchMatchSummary(stats, seconds)


def _source_depth(ws: Workspace, iid: int, view: _View, maps: dict) -> np.ndarray:
    """A source's photometric depth map: computed in this run, else from disk, else none (all zero)."""
    if iid in maps:
        return maps[iid]
    path = ws.depth_map_path(view.name, "photometric")
    if os.path.isfile(path):
        depth = read_array(path)
        if depth.shape == view.gray.shape:
            return depth
    return np.zeros((1, 1), np.float32)


def _coarse(view: _View, srcs: list[_View], active, depth, normal, depth_range, options: PatchMatchOptions):
    """Solve at half resolution and upsample (nearest) into the full-resolution start, keeping full-size seeds."""
    import cv2

    small = _downscale_view(view)
    small_srcs = [_downscale_view(s) for s in srcs]
    h, w = small.gray.shape
    act = _textured(small.gray, max(1, options.window_radius // 2), options.min_texture)
    d0 = cv2.resize(depth, (w, h), interpolation=cv2.INTER_NEAREST)
    n0 = cv2.resize(normal, (w, h), interpolation=cv2.INTER_NEAREST)
    import dataclasses

    half = dataclasses.replace(options, window_radius=max(1, options.window_radius // 2), window_step=1)
    d, n, _ = _run_pass(small, small_srcs, act, d0, n0, depth_range, half, False, None, options.num_iterations, True)
    H, W = view.gray.shape
    up_d = cv2.resize(d, (W, H), interpolation=cv2.INTER_NEAREST)
    up_n = cv2.resize(n, (W, H), interpolation=cv2.INTER_NEAREST)
    start = np.where(depth > 0, depth, up_d * active).astype(np.float32)
    start_n = np.where((depth > 0)[:, :, None], normal, up_n).astype(np.float32)
    return start, start_n
