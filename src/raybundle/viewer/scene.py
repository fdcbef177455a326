"""The viser scene of a run folder and the server that holds it.

viser draws a camera frustum in OpenCV's convention (x right, y down, z forward), raybundle's own, so a frustum is
placed by the camera-to-world pose and needs no axis flip. Everything the viewer shows is read once, at start.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from raybundle.report.plots import frustum_size, scene_up, subsample
from raybundle.report.run import RunOutputs, load_run

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ViewerOptions:
    """max_points: sparse points shown (a seeded sample above it; 1M). max_dense_points: dense points (1M).
    texture_px: long side of the images on the frusta (256); image_px: of the image shown on a click (1024).
    point_size: in world units, None for a size from the camera spacing."""

    max_points: int = 1_000_000
    max_dense_points: int = 1_000_000
    texture_px: int = 256
    image_px: int = 1024
    point_size: float | None = None

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        for name in ("max_points", "max_dense_points", "texture_px", "image_px"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.point_size is not None and not self.point_size > 0:
            raise ValueError(f"point_size must be positive, got {self.point_size!r}")


@dataclass
class Viewer:
    """A running viewer: the viser server, its URL, and the scene's handles (frusta by image name, the point
    clouds, the mesh). ``stop()`` shuts the server down."""

    server: object
    url: str
    frusta: dict[str, object] = field(default_factory=dict)
    points: object | None = None
    dense: object | None = None
    mesh: object | None = None
    selected: list[str] = field(default_factory=list)

    def stop(self) -> None:
        self.server.stop()


def _image(path: Path | None, size: int) -> np.ndarray | None:
    """An RGB image (H, W, 3) uint8 with its long side at most ``size`` px, None when it cannot be read."""
    if path is None:
        return None
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im.draft("RGB", (size, size))
            im = im.convert("RGB")
            im.thumbnail((size, size))
            return np.asarray(im)
    except (OSError, UnidentifiedImageError, ValueError):
        return None


def start_viewer(folder: str | os.PathLike, port: int = 8080, host: str = "127.0.0.1",
                 options: ViewerOptions | None = None) -> Viewer:
    """Start a viser server showing the run in ``folder`` and return at once (the server runs in its own
    threads). Raises MissingInputError when the folder holds no run, ImportError without viser (the ``viewer``
    extra), OSError when the port is taken."""
    import viser

    from raybundle.geometry.rotation import matrix_to_quaternion

    options = options or ViewerOptions()
    options.check()
    run = load_run(folder)
    server = viser.ViserServer(host=host, port=port, verbose=False)
    viewer = Viewer(server, f"http://{'localhost' if host in ('127.0.0.1', '0.0.0.0') else host}:{port}")
    try:
        _populate(viewer, run, options, matrix_to_quaternion)
    except BaseException:
        server.stop()
        raise
    return viewer


def _populate(viewer: Viewer, run: RunOutputs, options: ViewerOptions, matrix_to_quaternion) -> None:
    from raybundle.camera.models import get_camera_model

    server = viewer.server
    rec = run.model
    pts = np.zeros((0, 3))
    centers = np.zeros((0, 3))
    poses = []
    if rec is not None:
        ids = rec.registered_image_ids()
        poses = [rec.images[i].cam_from_world for i in ids]
        centers = np.array([p.inverse().translation for p in poses]) if poses else centers
        if rec.num_points:
            points = list(rec.points.values())
            keep = subsample(len(points), options.max_points)
            pts = np.array([points[k].xyz for k in keep])
            colors = np.array([points[k].color for k in keep], dtype=np.uint8)
    size = frustum_size(pts, centers)
    point_size = options.point_size or 0.04 * size
    server.scene.set_up_direction(tuple(scene_up(poses).tolist()))
    if len(pts):
        viewer.points = server.scene.add_point_cloud("/sparse", pts, colors, point_size=point_size,
                                                     precision="float32")
    if run.dense is not None:
        dpts, dcol = run.dense
        keep = subsample(len(dpts), options.max_dense_points)
        viewer.dense = server.scene.add_point_cloud(
            "/dense", dpts[keep], dcol[keep] if dcol is not None else (160, 180, 200), point_size=0.5 * point_size,
            precision="float32")
    if run.mesh is not None:
        mesh = run.mesh
        viewer.mesh = server.scene.add_mesh_simple("/mesh", mesh.vertices.astype(np.float32),
                                                   mesh.faces.astype(np.uint32), color=(190, 200, 210),
                                                   side="double")
    if rec is None:
        return
    shown = server.gui.add_markdown("Click a camera to see its image.")
    picture = server.gui.add_image(np.zeros((8, 8, 3), np.uint8), label="image", visible=False)
    for iid, pose in zip(rec.registered_image_ids(), poses, strict=True):
        im = rec.images[iid]
        cam = rec.cameras[im.camera_id]
        names = get_camera_model(cam.model).param_names
        fy = float(cam.params[names.index("fy" if "fy" in names else "f")])
        fov = 2.0 * float(np.arctan2(0.5 * cam.height, fy))  # viser takes the vertical field of view
        path = run.images_dir / im.name if run.images_dir is not None else None
        world_from_cam = pose.inverse()
        handle = server.scene.add_camera_frustum(
            f"/cameras/{iid:05d}", fov=fov, aspect=cam.width / max(cam.height, 1), scale=size,
            image=_image(path, options.texture_px), format="jpeg", color=(230, 90, 60),
            wxyz=matrix_to_quaternion(world_from_cam.rotation), position=world_from_cam.translation)
        viewer.frusta[im.name] = handle

        def show(event, name=im.name, image_path=path) -> None:
            viewer.selected.append(name)
            full = _image(image_path, options.image_px)
            shown.content = f"**{name}**" + ("" if full is not None else " (image not found)")
            if full is not None:
                picture.image = full
                picture.visible = True

        handle.on_click(show)
