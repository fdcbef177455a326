"""The dense stage end to end: undistortion, PatchMatch depth maps, fusion, pictures and the report.

``reconstruct_dense`` is what ``raybundle mvs`` and ``raybundle sfm --dense`` run. A workspace that already holds
the undistorted images and some depth maps is resumed: the undistortion is skipped when its model and images are
all there, and finished depth maps are kept.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from raybundle.dense.fusion import FusionOptions, FusionSummary, fuse
from raybundle.dense.patch_match import PatchMatchOptions, PatchMatchSummary, patch_match
from raybundle.dense.pictures import depth_picture, write_overview, write_picture
from raybundle.dense.undistort import UndistortOptions, undistort
from raybundle.dense.workspace import Workspace
from raybundle.errors import InputError
from raybundle.io.colmap import detect_model_format, read_model
from raybundle.io.colmap_dense import read_array
from raybundle.io.images import read_image
from raybundle.scene.reconstruction import Reconstruction

__all__ = ["DenseResult", "MvsOptions", "reconstruct_dense"]

log = logging.getLogger(__name__)


@dataclass
class MvsOptions:
    """undistort, patch_match, fusion: the stages' options; pictures: write the depth pictures and overview."""

    undistort: UndistortOptions = field(default_factory=UndistortOptions)
    patch_match: PatchMatchOptions = field(default_factory=PatchMatchOptions)
    fusion: FusionOptions = field(default_factory=FusionOptions)
    pictures: bool = True

    def check(self) -> None:
        self.undistort.check()
        self.patch_match.check()
        self.fusion.check()


@dataclass
class DenseResult:
    """workspace; depth: PatchMatchSummary; fusion: FusionSummary; skipped: {image: why} (undistortion);
    seconds per stage; pictures written."""

    workspace: Workspace
    depth: PatchMatchSummary
    fusion: FusionSummary
    skipped: dict[str, str]
    seconds: dict[str, float]
    pictures: list[str] = field(default_factory=list)

    def report(self) -> dict:
        """The JSON report: per image its valid-pixel fraction, depth range and seconds; the fusion's point
        count; seconds per stage (finite values only)."""
        images = {}
        for name, st in self.depth.images.items():
            images[name] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(st).items()}
        for name, why in self.skipped.items():
            images.setdefault(name, {"skipped": why})
        return {"workspace": self.workspace.root, "images": images,
                "fusion": {"points": self.fusion.num_points, "seconds": self.fusion.seconds,
                           "free_space_dropped": self.fusion.free_space_dropped,
                           "ply": self.fusion.ply_path, "vis": self.fusion.vis_path},
                "seconds": self.seconds, "total_seconds": sum(self.seconds.values()),
                "pictures": self.pictures}


def _undistorted(ws: Workspace, reconstruction: Reconstruction) -> bool:
    """Whether the workspace holds the undistorted images of ``reconstruction``: a model with the same images and
    poses, and every one of its image files."""
    try:
        detect_model_format(ws.sparse_dir)
        rec = read_model(ws.sparse_dir)
    except InputError:
        return False
    names = {reconstruction.images[i].name: reconstruction.images[i] for i in reconstruction.registered_image_ids()}
    for iid in rec.registered_image_ids():
        img = rec.images[iid]
        theirs = names.get(img.name)
        if theirs is None or not np.allclose(img.cam_from_world.matrix(), theirs.cam_from_world.matrix(),
                                             atol=1e-9):
            return False
        if not os.path.isfile(ws.image_path(img.name)):
            return False
    return bool(rec.images)


def reconstruct_dense(reconstruction: Reconstruction, images_dir: str | os.PathLike, output_dir: str | os.PathLike,
                      options: MvsOptions | None = None,
                      progress: Callable[[int, int], None] | None = None) -> DenseResult:
    """Write the dense workspace ``output_dir`` of a sparse model and its images: images/, sparse/, stereo/ (depth
    and normal maps, configs, depth pictures), fused.ply, fused.ply.vis and depth_overview.png.

    InputError for a model without registered images or points, or when no image can be read.
    """
    options = options or MvsOptions()
    options.check()
    if not reconstruction.registered_image_ids():
        raise InputError(os.fspath(images_dir), "the sparse model has no registered image")
    if not reconstruction.points:
        raise InputError(os.fspath(images_dir), "the sparse model has no points: depth ranges and source views "
                                                "need them (triangulate it first)")
    ws = Workspace(output_dir)
    seconds = {}
    skipped: dict[str, str] = {}
    t0 = time.perf_counter()
    if _undistorted(ws, reconstruction):
        log.info("resuming: %s already holds the undistorted images", ws.root)
    else:
        if os.path.isdir(ws.stereo_dir):
            # Maps of another model (a new SfM run into the same folder) must not be resumed from.
            import shutil

            log.warning("%s holds the maps of another model; computing them again", ws.root)
            shutil.rmtree(ws.stereo_dir)
        summary = undistort(reconstruction, images_dir, ws.root, options.undistort)
        skipped = summary.skipped
    seconds["undistortion"] = time.perf_counter() - t0
    depth = patch_match(ws, options.patch_match, progress)
    seconds["load"] = depth.seconds["load"]
    seconds["photometric"] = depth.seconds["photometric"]
    seconds["geometric"] = depth.seconds["geometric"]
    fusion = fuse(ws, options.fusion)
    seconds["fusion"] = fusion.seconds
    result = DenseResult(ws, depth, fusion, skipped, seconds)
    if options.pictures:
        t1 = time.perf_counter()
        result.pictures = _pictures(ws, depth, options)
        seconds["pictures"] = time.perf_counter() - t1
    return result


def _pictures(ws: Workspace, depth: PatchMatchSummary, options: MvsOptions) -> list[str]:
    folder = os.path.join(ws.stereo_dir, "depth_pictures")
    os.makedirs(folder, exist_ok=True)
    kind = "geometric" if options.patch_match.geom_consistency else "photometric"
    pictures, written = [], []
    for name, st in depth.images.items():
        path = ws.depth_map_path(name, kind)
        if st.skipped or not os.path.isfile(path):
            continue
        pic = depth_picture(read_image(ws.image_path(name), grayscale=False), read_array(path), st.depth_range)
        out = os.path.join(folder, name.replace(os.sep, "_") + ".png")
        write_picture(out, pic)
        pictures.append(pic)
        written.append(out)
    if pictures:
        overview = os.path.join(ws.root, "depth_overview.png")
        write_overview(overview, pictures)
        written.append(overview)
    return written


