"""What a run folder holds: the outputs of ``raybundle sfm`` (and ``ba``, ``calibrate``, ``mvs``, ``mesh``, ``nerf``),
read defensively.

Each stage writes its own files, and some stages are still being written, so nothing here assumes that a file is
present or well formed: every output that is absent or unreadable is recorded in ``RunOutputs.missing`` with what
was looked for (or why it could not be read), and the report marks that section missing instead of failing.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from raybundle.errors import InputError, MissingInputError
from raybundle.scene.reconstruction import Reconstruction

log = logging.getLogger(__name__)

# What each section is read from, relative to the run folder (for the messages of missing sections).
SPARSE_DIR = "sparse/0"
DENSE_CLOUD = "dense/fused.ply"
MESH_FILES = ("mesh.ply", "mesh/mesh.ply", "dense/mesh.ply")
NERF_DIRS = ("nerf", ".")
# JSON files larger than this are not outputs of a raybundle stage (a transforms.json of thousands of frames is
# not worth parsing to find out).
_MAX_JSON_BYTES = 50_000_000
_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


@dataclass
class Mesh:
    """vertices (V, 3) float64, faces (F, 3) int64, vertex colours (V, 3) uint8 or None."""

    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray | None = None


@dataclass
class RunOutputs:
    """The outputs found in one run folder; None where absent.

    sfm: the ``raybundle sfm`` report.json; model: the best sparse model (sparse/0); images_dir: the folder of
    the photographs when it can still be found (for thumbnails); bundle: a ``raybundle ba --report`` JSON;
    calibration: a ``raybundle calibrate --report`` JSON; dense: the fused cloud (points (N, 3), colours (N, 3)
    uint8 or None); mesh: the surface; nerf: a NeRF run's report (its JSON as written) and renderings (paths).
    missing: section -> what was looked for, or why it could not be read.
    """

    folder: Path
    sfm: dict | None = None
    model: Reconstruction | None = None
    images_dir: Path | None = None
    bundle: dict | None = None
    calibration: dict | None = None
    dense: tuple[np.ndarray, np.ndarray | None] | None = None
    mesh: Mesh | None = None
    nerf: dict | None = None
    nerf_renders: list[Path] = field(default_factory=list)
    missing: dict[str, str] = field(default_factory=dict)

    @property
    def is_empty(self) -> bool:
        return all(v is None for v in (self.sfm, self.model, self.bundle, self.calibration, self.dense, self.mesh,
                                       self.nerf))


def _json_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.glob("*.json") if p.is_file() and p.stat().st_size <= _MAX_JSON_BYTES)


def _read_json(path: Path) -> dict | None:
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, ValueError) as exc:
        log.warning("%s: not readable as JSON (%s); ignored", path, exc)
        return None
    return data if isinstance(data, dict) else None


def _has_psnr(data: dict) -> bool:
    return any("psnr" in str(k).lower() for k in data)


def _kind(data: dict) -> str | None:
    """Which stage wrote a JSON report, by its keys: "sfm", "bundle", "calibration", "nerf" or None."""
    if "models" in data and "match_graph" in data:
        return "sfm"
    if "per_view_rms_px" in data and "params" in data:
        return "calibration"
    if "history" in data and "final_cost" in data:
        return "bundle"
    if _has_psnr(data):
        return "nerf"
    return None


def _resolve_images_dir(folder: Path, given: str | None, absolute: str | None) -> Path | None:
    """The photographs' folder: as given to sfm (relative to the working folder), else relative to the run
    folder (a run moved with its images), else where it was when sfm ran."""
    for candidate in ([Path(given), folder / given] if given else []) + ([Path(absolute)] if absolute else []):
        if candidate.is_dir():
            return candidate
    return None


def _read_mesh(path: Path) -> Mesh:
    """A triangle mesh through Open3D (the ``dense`` extra that made it); raises InputError when unreadable."""
    try:
        import open3d as o3d
    except ImportError as exc:
        raise InputError(path, "reading a mesh needs open3d (pip install 'raybundle[dense]')") from exc
    mesh = o3d.io.read_triangle_mesh(str(path))
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.triangles, dtype=np.int64)
    if not len(vertices) or not len(faces):
        raise InputError(path, "holds no triangles")
    colors = (np.clip(np.asarray(mesh.vertex_colors) * 255.0, 0, 255).round().astype(np.uint8)
              if mesh.has_vertex_colors() else None)
    return Mesh(vertices, faces, colors)


def load_run(folder: str | os.PathLike) -> RunOutputs:
    """Read every output of the run in ``folder``.

    Raises MissingInputError when the folder does not exist or holds no output of any stage (the message lists
    what was looked for). Outputs that are absent or unreadable are noted in ``missing``.
    """
    from raybundle.io.colmap import read_model
    from raybundle.io.ply import read_ply

    root = Path(folder)
    if not root.is_dir():
        raise MissingInputError(root, "no such folder")
    run = RunOutputs(root)
    for path in _json_files(root) + [p for d in NERF_DIRS[:1] if (root / d).is_dir() for p in _json_files(root / d)]:
        data = _read_json(path)
        kind = _kind(data) if data is not None else None
        if kind is not None and getattr(run, kind) is None:
            setattr(run, kind, data)
    if run.sfm is None:
        run.missing["sfm"] = "report.json of raybundle sfm (models, match_graph)"
    sparse = root / SPARSE_DIR
    if sparse.is_dir():
        try:
            run.model = read_model(sparse)
        except (InputError, OSError) as exc:
            run.missing["model"] = f"{SPARSE_DIR}/ is unreadable: {exc}"
    else:
        run.missing["model"] = f"{SPARSE_DIR}/ (COLMAP model)"
    if run.sfm is not None:
        run.images_dir = _resolve_images_dir(root, run.sfm.get("images_dir"), run.sfm.get("images_dir_absolute"))
        if run.images_dir is None:
            run.missing["thumbnails"] = f"the images folder {run.sfm.get('images_dir')!r} named in report.json"
    dense = root / DENSE_CLOUD
    if dense.is_file():
        try:
            cloud = read_ply(dense)
            run.dense = (cloud.points, cloud.colors)
        except (InputError, OSError) as exc:
            run.missing["dense"] = f"{DENSE_CLOUD} is unreadable: {exc}"
    else:
        run.missing["dense"] = DENSE_CLOUD
    mesh = next((root / m for m in MESH_FILES if (root / m).is_file()), None)
    if mesh is not None:
        try:
            run.mesh = _read_mesh(mesh)
        except (InputError, OSError) as exc:
            run.missing["mesh"] = str(exc)
    else:
        run.missing["mesh"] = " or ".join(MESH_FILES)
    if run.calibration is None:
        run.missing["calibration"] = "a raybundle calibrate --report JSON (per_view_rms_px) in the folder"
    if run.bundle is None and run.sfm is None:
        run.missing["bundle"] = "a raybundle ba --report JSON (history) or report.json of raybundle sfm"
    nerf_dir = root / "nerf"
    renders = sorted(p for d in (nerf_dir, nerf_dir / "renders", root / "renders") if d.is_dir()
                     for p in d.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)
    run.nerf_renders = renders
    if run.nerf is None:
        run.missing["nerf"] = "a NeRF report (JSON with PSNR) in the folder or in nerf/"
    if run.is_empty:
        raise MissingInputError(root, "holds no raybundle run: looked for report.json (sfm, nerf), sparse/0/, a ba "
                                      f"or calibrate --report JSON, {DENSE_CLOUD}, {' / '.join(MESH_FILES)}")
    return run
