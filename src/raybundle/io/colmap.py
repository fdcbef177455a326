"""Read and write COLMAP sparse models: cameras, images and points3D, as text (.txt) or binary (.bin).

The formats are COLMAP's (Schönberger & Frahm, CVPR 2016; src/colmap/scene/reconstruction_io.cc and
scripts/python/read_write_model.py). Binary files are little-endian:

- cameras.bin: uint64 count; per camera int32 id, int32 model id, uint64 width, uint64 height, float64 params.
- images.bin: uint64 count; per image uint32 id, float64 qw qx qy qz tx ty tz, uint32 camera id, the name
  NUL-terminated, uint64 num_points2D, then per keypoint float64 x, float64 y, int64 point3D id (−1: none).
- points3D.bin: uint64 count; per point uint64 id, float64 x y z, uint8 r g b, float64 error, uint64 track
  length, then per observation uint32 image id, uint32 keypoint index.

This module is the one place that converts pixels: COLMAP puts the centre of the top-left pixel at
(0.5, 0.5), raybundle at (0, 0), so principal points (cx, cy) and keypoints are shifted by 0.5 on the way out
and back. Quaternions are Hamilton (qw, qx, qy, qz) of cam_from_world. COLMAP files hold registered images
only; unregistered images and the observations in them are not written. COLMAP ≥ 3.12 also writes rigs and
frames; they are ignored here (every image is its own rig), and pycolmap makes trivial ones when they are
absent.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.camera.models import CAMERA_MODELS, CameraModel
from raybundle.errors import InputError, MissingInputError
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import matrix_to_quaternion, quaternion_to_matrix
from raybundle.io._text import is_float, read_bytes
from raybundle.io.atomic import atomic_write
from raybundle.scene.reconstruction import Image, Point3D, Reconstruction

__all__ = ["COLMAP_MODEL_NAMES", "detect_model_format", "read_model", "write_model"]

# The shift from raybundle pixels (top-left pixel centre at 0) to COLMAP pixels (at 0.5).
PIXEL_SHIFT = 0.5
FILES = {"bin": ("cameras.bin", "images.bin", "points3D.bin"), "txt": ("cameras.txt", "images.txt", "points3D.txt")}
# Every COLMAP camera model id and name (colmap/sensor/models.h), so that files using a model raybundle lacks
# are rejected by name.
COLMAP_MODEL_NAMES = {
    0: "SIMPLE_PINHOLE", 1: "PINHOLE", 2: "SIMPLE_RADIAL", 3: "RADIAL", 4: "OPENCV", 5: "OPENCV_FISHEYE",
    6: "FULL_OPENCV", 7: "FOV", 8: "SIMPLE_RADIAL_FISHEYE", 9: "RADIAL_FISHEYE", 10: "THIN_PRISM_FISHEYE",
    11: "RAD_TAN_THIN_PRISM_FISHEYE", 12: "SIMPLE_DIVISION", 13: "DIVISION", 14: "SIMPLE_FISHEYE", 15: "FISHEYE",
    16: "EUCM", 17: "EQUIRECTANGULAR",
}
_SUPPORTED = {m.name: m for m in CAMERA_MODELS.values() if m.colmap_id >= 0}
_SUPPORTED_BY_ID = {m.colmap_id: m for m in _SUPPORTED.values()}
_KEYPOINT_DTYPE = np.dtype([("x", "<f8"), ("y", "<f8"), ("point3d_id", "<i8")])
_TRACK_DTYPE = np.dtype([("image_id", "<u4"), ("keypoint", "<u4")])
_CAMERA_HEAD = struct.Struct("<iiQQ")
_IMAGE_HEAD = struct.Struct("<I7dI")
_POINT_HEAD = struct.Struct("<Q3d3BdQ")
_POINT_HEAD_DTYPE = np.dtype([("id", "<u8"), ("xyz", "<f8", 3), ("rgb", "u1", 3), ("error", "<f8"), ("length", "<u8")])
_COUNT = struct.Struct("<Q")
_INT32_MAX = 2**31 - 1
_UINT32_MAX = 2**32 - 1

_TEXT_HEADERS = {
    "cameras": "# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n",
    "images": "# Image list with two lines of data per image:\n"
              "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n",
    "points": "# 3D point list with one line of data per point:\n"
              "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n",
}


def _principal_point_mask(model: CameraModel) -> np.ndarray:
    """(K,) 1.0 at cx and cy, else 0: the parameters that move with the pixel convention."""
    return np.array([1.0 if n in ("cx", "cy") else 0.0 for n in model.param_names])


def _unsupported(name: str) -> str:
    return (f"camera model {name} is not supported by raybundle; supported: {', '.join(_SUPPORTED)}")


# ------------------------------------------------------------------------------------------ parsed content


@dataclass
class _Where:
    """Locations of records in their file, for error messages: text line numbers or binary offsets."""

    path: str
    binary: bool

    def error(self, loc: int, what: str, record: int | None = None) -> InputError:
        if self.binary:
            return InputError(self.path, f"record {record} at byte {loc}: {what}")
        return InputError(self.path, what, loc)


@dataclass
class _Points:
    """Parsed points3D: ids (P,), xyz (P, 3), colors (P, 3), errors (P,), lengths (P,), track arrays (M,)."""

    ids: np.ndarray
    xyz: np.ndarray
    colors: np.ndarray
    errors: np.ndarray
    lengths: np.ndarray
    track_image_ids: np.ndarray
    track_keypoints: np.ndarray
    locs: np.ndarray  # (P,) line number or byte offset of each point
    where: _Where


@dataclass
class _Images:
    """Parsed images: per image its id, name, camera id, pose, keypoints (COLMAP pixels), point3D ids."""

    records: list[tuple[int, str, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
    locs: list[int]
    where: _Where


# ----------------------------------------------------------------------------------------------- reading




def _text_lines(path: Path):
    """(line number, stripped line) of the file's lines, comments and blank lines included."""
    text = read_bytes(path).decode("utf-8", errors="replace")
    return [(n, line.strip()) for n, line in enumerate(text.splitlines(), start=1)]


def _data_lines(lines):
    return [(n, s) for n, s in lines if s and not s.startswith("#")]


def _int(tok: str, what: str, where: _Where, line: int) -> int:
    try:
        return int(tok)
    except ValueError:
        raise where.error(line, f"expected an integer {what}, found {tok!r}") from None


def _floats(toks: list[str], what: str, where: _Where, line: int) -> np.ndarray:
    try:
        out = np.array(toks, dtype=np.float64)
    except ValueError:
        bad = next(t for t in toks if not is_float(t))
        raise where.error(line, f"expected a number for {what}, found {bad!r}") from None
    if not np.all(np.isfinite(out)):
        raise where.error(line, f"{what} must be finite, found {toks}")
    return out



def _model_by_name(name: str, where: _Where, loc: int, record=None) -> CameraModel:
    if name in _SUPPORTED:
        return _SUPPORTED[name]
    if name in COLMAP_MODEL_NAMES.values():
        raise where.error(loc, _unsupported(name), record)
    raise where.error(loc, f"unknown camera model {name!r}; COLMAP's are {', '.join(COLMAP_MODEL_NAMES.values())}",
                      record)


def _make_camera(model: CameraModel, params: np.ndarray, width: int, height: int, where: _Where, loc: int,
                 record=None) -> Camera:
    if width < 0 or height < 0:
        raise where.error(loc, f"width and height must be non-negative, found {width} x {height}", record)
    return Camera(model.name, params - PIXEL_SHIFT * _principal_point_mask(model), width, height)


def _read_cameras_text(path: Path) -> dict[int, Camera]:
    where = _Where(str(path), False)
    cameras: dict[int, Camera] = {}
    for n, line in _data_lines(_text_lines(path)):
        tok = line.split()
        if len(tok) < 4:
            raise where.error(n, f"expected 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]', found {len(tok)} fields")
        cid = _int(tok[0], "CAMERA_ID", where, n)
        model = _model_by_name(tok[1], where, n)
        width, height = _int(tok[2], "WIDTH", where, n), _int(tok[3], "HEIGHT", where, n)
        if len(tok) - 4 != model.num_params:
            raise where.error(n, f"camera model {model.name} takes {model.num_params} parameters "
                                 f"({', '.join(model.param_names)}), found {len(tok) - 4}")
        if cid in cameras:
            raise where.error(n, f"camera {cid} is defined twice")
        cameras[cid] = _make_camera(model, _floats(tok[4:], "PARAMS", where, n), width, height, where, n)
    return cameras


def _read_images_text(path: Path) -> _Images:
    where = _Where(str(path), False)
    lines = _text_lines(path)
    records, locs = [], []
    k = 0
    while k < len(lines):
        n, line = lines[k]
        k += 1
        if not line or line.startswith("#"):
            continue
        tok = line.split()
        if len(tok) < 10:
            raise where.error(n, "expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME', "
                                 f"found {len(tok)} fields")
        iid = _int(tok[0], "IMAGE_ID", where, n)
        pose = _floats(tok[1:8], "QW QX QY QZ TX TY TZ", where, n)
        cid = _int(tok[8], "CAMERA_ID", where, n)
        # COLMAP names may hold spaces: the name is the rest of the line.
        name = line.split(None, 9)[9]
        # The keypoint line follows directly; it is blank for an image without keypoints.
        if k < len(lines):
            n2, pts_line = lines[k]
            k += 1
        else:
            n2, pts_line = n + 1, ""
        ptok = pts_line.split()
        if len(ptok) % 3:
            raise where.error(n2, f"image {iid}: POINTS2D must be triples (X, Y, POINT3D_ID), found {len(ptok)} values")
        xy = _floats(ptok[0::3] + ptok[1::3], "POINTS2D X Y", where, n2).reshape(2, -1).T.copy()
        try:
            ids = np.array(ptok[2::3], dtype=np.int64) if ptok else np.zeros(0, np.int64)
        except ValueError:
            bad = next(t for t in ptok[2::3] if not _is_int(t))
            raise where.error(n2, f"image {iid}: expected an integer POINT3D_ID, found {bad!r}") from None
        records.append((iid, name, cid, pose[:4], pose[4:], xy, ids))
        locs.append(n)
    return _Images(records, locs, where)


def _is_int(tok: str) -> bool:
    try:
        int(tok)
    except ValueError:
        return False
    return True


def _read_points_text(path: Path) -> _Points:
    where = _Where(str(path), False)
    ids, head, colors, lengths, tracks, locs = [], [], [], [], [], []
    for n, line in _data_lines(_text_lines(path)):
        tok = line.split()
        if len(tok) < 8 or (len(tok) - 8) % 2:
            raise where.error(n, "expected 'POINT3D_ID X Y Z R G B ERROR' and (IMAGE_ID, POINT2D_IDX) pairs, "
                                 f"found {len(tok)} fields")
        ids.append(_int(tok[0], "POINT3D_ID", where, n))
        head.append(_floats(tok[1:4] + tok[7:8], "X Y Z ERROR", where, n))
        rgb = [_int(t, "R G B", where, n) for t in tok[4:7]]
        if not all(0 <= c <= 255 for c in rgb):
            raise where.error(n, f"R G B must lie in [0, 255], found {rgb}")
        colors.append(rgb)
        try:
            tr = np.array(tok[8:], dtype=np.int64)
        except ValueError:
            bad = next(t for t in tok[8:] if not _is_int(t))
            raise where.error(n, f"expected integer TRACK entries, found {bad!r}") from None
        tracks.append(tr)
        lengths.append(len(tr) // 2)
        locs.append(n)
    flat = np.concatenate(tracks) if tracks else np.zeros(0, np.int64)
    head_arr = np.array(head).reshape(-1, 4)
    return _Points(np.array(ids, dtype=np.int64), head_arr[:, :3], np.array(colors, dtype=np.uint8).reshape(-1, 3),
                   head_arr[:, 3], np.array(lengths, dtype=np.int64), flat[0::2], flat[1::2],
                   np.array(locs, dtype=np.int64), where)


class _Reader:
    """A cursor over the bytes of a binary file that names the file, record and offset when data run out."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)
        self.data = read_bytes(path)
        self.pos = 0
        self.where = _Where(self.path, True)

    def need(self, size: int, what: str, record) -> None:
        if self.pos + size > len(self.data):
            where = "header" if record is None else f"record {record}"
            raise InputError(self.path, f"{where} at byte {self.pos}: truncated file, expected {size} more bytes "
                                        f"for {what} but only {len(self.data) - self.pos} remain")

    def unpack(self, st: struct.Struct, what: str, record=None) -> tuple:
        self.need(st.size, what, record)
        out = st.unpack_from(self.data, self.pos)
        self.pos += st.size
        return out

    def array(self, dtype: np.dtype, count: int, what: str, record) -> np.ndarray:
        self.need(dtype.itemsize * count, what, record)  # Python ints: no overflow for a corrupt count
        out = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.pos)
        self.pos += dtype.itemsize * count
        return out

    def count(self, what: str, record_size: int = 1) -> int:
        """A record count, checked against the bytes left: each record takes at least ``record_size`` bytes, so a
        corrupt count fails here instead of allocating for billions of records."""
        start = self.pos
        (n,) = self.unpack(_COUNT, f"the number of {what}")
        if n * record_size > len(self.data) - self.pos:
            raise InputError(self.path, f"header at byte {start}: {n} {what} need at least {n * record_size} bytes, "
                                        f"but only {len(self.data) - self.pos} remain")
        return n

    def string(self, what: str, record) -> str:
        end = self.data.find(b"\0", self.pos)
        if end < 0:
            raise InputError(self.path, f"record {record} at byte {self.pos}: truncated file, {what} has no "
                                        "terminating NUL byte")
        s = self.data[self.pos:end].decode("utf-8", errors="replace")
        self.pos = end + 1
        return s

    def finish(self) -> None:
        if self.pos != len(self.data):
            raise InputError(self.path, f"byte {self.pos}: {len(self.data) - self.pos} unexpected bytes after the "
                                        "last record")


def _read_cameras_binary(path: Path) -> dict[int, Camera]:
    r = _Reader(path)
    cameras: dict[int, Camera] = {}
    for rec in range(r.count("cameras", _CAMERA_HEAD.size)):
        start = r.pos
        cid, model_id, width, height = r.unpack(_CAMERA_HEAD, "camera id, model, width and height", rec)
        if model_id not in _SUPPORTED_BY_ID:
            name = COLMAP_MODEL_NAMES.get(model_id)
            what = _unsupported(name) if name else f"unknown camera model id {model_id}"
            raise r.where.error(start, what, rec)
        model = _SUPPORTED_BY_ID[model_id]
        params = r.array(np.dtype("<f8"), model.num_params, f"{model.name} parameters", rec).astype(np.float64)
        if not np.all(np.isfinite(params)):
            raise r.where.error(start, f"camera {cid} has non-finite parameters {params}", rec)
        if cid in cameras:
            raise r.where.error(start, f"camera {cid} is defined twice", rec)
        cameras[cid] = _make_camera(model, params, width, height, r.where, start, rec)
    r.finish()
    return cameras


def _read_images_binary(path: Path) -> _Images:
    r = _Reader(path)
    records, locs = [], []
    for rec in range(r.count("images", _IMAGE_HEAD.size + 1 + _COUNT.size)):
        start = r.pos
        iid, qw, qx, qy, qz, tx, ty, tz, cid = r.unpack(_IMAGE_HEAD, "image id, pose and camera id", rec)
        name = r.string("the image name", rec)
        (n_kp,) = r.unpack(_COUNT, "the number of keypoints", rec)
        kp = r.array(_KEYPOINT_DTYPE, n_kp, f"{n_kp} keypoints", rec)
        xy = np.column_stack([kp["x"], kp["y"]]).astype(np.float64)
        pose = np.array([qw, qx, qy, qz, tx, ty, tz])
        if not np.all(np.isfinite(pose)) or not np.all(np.isfinite(xy)):
            raise r.where.error(start, f"image {iid} has a non-finite pose or keypoint", rec)
        records.append((iid, name, cid, pose[:4], pose[4:], xy, kp["point3d_id"].astype(np.int64)))
        locs.append(start)
    r.finish()
    return _Images(records, locs, r.where)


def _read_points_binary(path: Path) -> _Points:
    r = _Reader(path)
    n = r.count("points", _POINT_HEAD.size)
    ids = np.empty(n, np.int64)
    head = np.empty((n, 4))
    colors = np.empty((n, 3), np.uint8)
    lengths = np.empty(n, np.int64)
    locs = np.empty(n, np.int64)
    tracks = []
    for rec in range(n):
        locs[rec] = r.pos
        pid, x, y, z, cr, cg, cb, err, length = r.unpack(_POINT_HEAD, "point id, xyz, colour, error and length", rec)
        if pid > np.iinfo(np.int64).max:
            raise r.where.error(int(locs[rec]), f"point id {pid} does not fit in int64", rec)
        r.need(_TRACK_DTYPE.itemsize * length, f"a track of {length} observations", rec)
        ids[rec], head[rec], colors[rec], lengths[rec] = pid, (x, y, z, err), (cr, cg, cb), length
        tracks.append(r.array(_TRACK_DTYPE, length, f"a track of {length} observations", rec))
    r.finish()
    if not np.all(np.isfinite(head)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(head), axis=1))[0])
        raise r.where.error(int(locs[bad]), f"point {ids[bad]} has a non-finite coordinate or error", bad)
    flat = np.concatenate(tracks) if tracks else np.zeros(0, _TRACK_DTYPE)
    return _Points(ids, head[:, :3], colors, head[:, 3], lengths, flat["image_id"].astype(np.int64),
                   flat["keypoint"].astype(np.int64), locs, r.where)


def _pose(q: np.ndarray, t: np.ndarray, where: _Where, loc: int, record) -> Rigid3:
    if np.linalg.norm(q) < 1e-12:
        raise where.error(loc, "quaternion QW QX QY QZ is zero", record)
    return Rigid3(quaternion_to_matrix(q), t)


def _assemble(cameras: dict[int, Camera], images: _Images, points: _Points) -> Reconstruction:
    """Build the reconstruction, checking ids and indices across the three files."""
    rec = Reconstruction()
    for cid, cam in cameras.items():
        rec.add_camera(cam, camera_id=cid)
    iw = images.where
    for j, (iid, name, cid, q, t, xy, _) in enumerate(images.records):
        loc, record = images.locs[j], j
        if iid in rec.images:
            raise iw.error(loc, f"image {iid} is defined twice", record)
        if cid not in rec.cameras:
            raise iw.error(loc, f"image {iid} uses camera {cid}, which the cameras file does not define", record)
        if name in rec._image_names:
            raise iw.error(loc, f"image name {name!r} is used twice", record)
        rec.add_image(name, cid, xy - PIXEL_SHIFT, image_id=iid, cam_from_world=_pose(q, t, iw, loc, record))

    pw = points.where
    n_pts = len(points.ids)
    owner = np.repeat(np.arange(n_pts), points.lengths)

    def fail(row: int, what: str):
        raise pw.error(int(points.locs[row]), f"point {points.ids[row]}: {what}", row)

    uniq, first = np.unique(points.ids, return_index=True)
    if len(uniq) != n_pts:
        dup = np.setdiff1d(np.arange(n_pts), first)[0]
        fail(int(dup), "defined twice")
    bad = np.flatnonzero(points.ids < 0)
    if bad.size:
        fail(int(bad[0]), "point ids must be non-negative")
    image_ids = np.array(sorted(rec.images), dtype=np.int64)
    num_kp = np.array([rec.images[i].num_keypoints for i in image_ids.tolist()], dtype=np.int64)
    tid, tkp = points.track_image_ids, points.track_keypoints
    slot = np.searchsorted(image_ids, tid)
    known = (slot < len(image_ids)) & (image_ids[np.minimum(slot, max(len(image_ids) - 1, 0))] == tid) \
        if len(image_ids) else np.zeros(len(tid), bool)
    if not np.all(known):
        e = int(np.flatnonzero(~known)[0])
        fail(int(owner[e]), f"track names image {tid[e]}, which the images file does not define")
    n_of = num_kp[slot]
    out = (tkp < 0) | (tkp >= n_of)
    if np.any(out):
        e = int(np.flatnonzero(out)[0])
        fail(int(owner[e]), f"track names keypoint {tkp[e]} of image {tid[e]}, out of range [0, {n_of[e]})")
    key = tid * (int(num_kp.max(initial=0)) + 1) + tkp
    keys, counts = np.unique(key, return_counts=True)
    if np.any(counts > 1):
        dup_key = keys[counts > 1][0]
        e = int(np.flatnonzero(key == dup_key)[1])
        fail(int(owner[e]), f"keypoint {tkp[e]} of image {tid[e]} is observed by two points")

    ptr = np.concatenate([[0], np.cumsum(points.lengths)])
    for row, pid in enumerate(points.ids.tolist()):
        s, e = ptr[row], ptr[row + 1]
        rec.points[pid] = Point3D._trusted(points.xyz[row].copy(), points.colors[row].copy(),
                                           float(points.errors[row]), tid[s:e].copy(), tkp[s:e].copy())
    rec._next_point_id = int(points.ids.max(initial=0)) + 1
    obs_pid = points.ids[owner]
    order = np.argsort(slot, kind="stable")
    bounds = np.searchsorted(slot[order], np.arange(len(image_ids) + 1))
    for s_i, iid in enumerate(image_ids.tolist()):
        rows = order[bounds[s_i]:bounds[s_i + 1]]
        rec.images[iid].point3d_ids[tkp[rows]] = obs_pid[rows]

    # The images file repeats each keypoint's point id; it must agree with the tracks.
    for j, (iid, *_rest, file_ids) in enumerate(images.records):
        got = rec.images[iid].point3d_ids
        mismatch = np.flatnonzero(np.where(file_ids < 0, -1, file_ids) != got)
        if mismatch.size:
            k = int(mismatch[0])
            raise iw.error(images.locs[j] + (0 if iw.binary else 1),
                           f"image {iid} keypoint {k} has POINT3D_ID {file_ids[k]}, but the points3D file "
                           f"{'gives point ' + str(got[k]) if got[k] >= 0 else 'has no track through it'}", j)
    return rec


def detect_model_format(folder: str | os.PathLike) -> str:
    """"bin" or "txt": the format of the COLMAP model in ``folder`` (binary when both are complete, as
    COLMAP prefers). MissingInputError when neither set of three files is there."""
    folder = Path(folder)
    if not folder.is_dir():
        raise MissingInputError(folder, "no such folder (expected a COLMAP sparse model)")
    for fmt in ("bin", "txt"):
        if all((folder / f).is_file() for f in FILES[fmt]):
            return fmt
    raise MissingInputError(folder, "no COLMAP model: expected cameras, images and points3D as .bin or .txt")


def read_model(folder: str | os.PathLike, fmt: str | None = None) -> Reconstruction:
    """Read a COLMAP sparse model (cameras, images, points3D) from ``folder``.

    fmt: "bin", "txt" or None to detect (binary preferred, as in COLMAP). Principal points and keypoints are
    shifted by −0.5 px into raybundle's convention. Every image read is registered. Raises InputError naming
    the file and line (text) or record and byte offset (binary) for malformed content, unsupported camera
    models, ids that do not resolve and keypoint indices out of range; MissingInputError for missing files.
    """
    if fmt is None:
        fmt = detect_model_format(folder)
    if fmt not in FILES:
        raise ValueError(f"fmt must be 'bin', 'txt' or None, got {fmt!r}")
    folder = Path(folder)
    cams_f, imgs_f, pts_f = (folder / f for f in FILES[fmt])
    if fmt == "bin":
        return _assemble(_read_cameras_binary(cams_f), _read_images_binary(imgs_f), _read_points_binary(pts_f))
    return _assemble(_read_cameras_text(cams_f), _read_images_text(imgs_f), _read_points_text(pts_f))


# ----------------------------------------------------------------------------------------------- writing


def _colmap_camera(cid: int, cam: Camera) -> tuple[CameraModel, np.ndarray]:
    if cam.model not in _SUPPORTED:
        raise ValueError(f"camera {cid} has model {cam.model}, which COLMAP files cannot hold; "
                         f"supported: {', '.join(_SUPPORTED)}")
    if not 0 <= cid <= _INT32_MAX:
        raise ValueError(f"camera id {cid} does not fit COLMAP's 32-bit ids")
    model = _SUPPORTED[cam.model]
    return model, cam.params + PIXEL_SHIFT * _principal_point_mask(model)


def _registered(rec: Reconstruction) -> list[Image]:
    imgs = [rec.images[i] for i in rec.registered_image_ids()]
    for img in imgs:
        if not 0 <= img.image_id <= _UINT32_MAX:
            raise ValueError(f"image id {img.image_id} does not fit COLMAP's 32-bit ids")
        if "\0" in img.name or "\n" in img.name:
            raise ValueError(f"image {img.image_id} name {img.name!r} holds a NUL or newline")
    return imgs


def _written_tracks(rec: Reconstruction, registered: set[int]):
    """Per point (id, point, image ids, keypoints) with the observations in unregistered images dropped."""
    pts = list(rec.points.items())
    if len(registered) == rec.num_images:
        return [(pid, p, p.track_image_ids, p.track_keypoints) for pid, p in pts]
    lengths = np.array([p.track_length for _, p in pts], dtype=np.int64)
    tid = np.concatenate([p.track_image_ids for _, p in pts]) if pts else np.zeros(0, np.int64)
    tkp = np.concatenate([p.track_keypoints for _, p in pts]) if pts else np.zeros(0, np.int64)
    keep = np.isin(tid, np.array(sorted(registered), dtype=np.int64))
    ptr = np.concatenate([[0], np.cumsum(lengths)])
    out = []
    for row, (pid, p) in enumerate(pts):
        s, e = ptr[row], ptr[row + 1]
        k = keep[s:e]
        out.append((pid, p, tid[s:e][k], tkp[s:e][k]))
    return out


def _r(v: float) -> str:
    return repr(float(v))


def _write_text(rec: Reconstruction, folder: Path) -> None:
    images = _registered(rec)
    cams = [(cid, *_colmap_camera(cid, cam), cam) for cid, cam in rec.cameras.items()]
    with atomic_write(folder / "cameras.txt", "w") as f:
        f.write(_TEXT_HEADERS["cameras"] + f"# Number of cameras: {len(cams)}\n")
        for cid, model, params, cam in cams:
            f.write(f"{cid} {model.name} {cam.width} {cam.height} {' '.join(map(_r, params))}\n")
    tracks = _written_tracks(rec, {img.image_id for img in images})
    with atomic_write(folder / "images.txt", "w") as f:
        f.write(_TEXT_HEADERS["images"] + f"# Number of images: {len(images)}\n")
        for img in images:
            q = matrix_to_quaternion(img.cam_from_world.rotation)
            t = img.cam_from_world.translation
            f.write(f"{img.image_id} {' '.join(map(_r, q))} {' '.join(map(_r, t))} {img.camera_id} {img.name}\n")
            xy = img.keypoints + PIXEL_SHIFT
            f.write(" ".join(f"{x!r} {y!r} {p}" for x, y, p in
                             zip(xy[:, 0].tolist(), xy[:, 1].tolist(), img.point3d_ids.tolist(), strict=True)))
            f.write("\n")
    with atomic_write(folder / "points3D.txt", "w") as f:
        f.write(_TEXT_HEADERS["points"] + f"# Number of points: {len(tracks)}\n")
        for pid, p, tid, tkp in tracks:
            track = " ".join(f"{i} {k}" for i, k in zip(tid.tolist(), tkp.tolist(), strict=True))
            c = p.color.tolist()
            f.write(f"{pid} {' '.join(map(_r, p.xyz))} {c[0]} {c[1]} {c[2]} {_r(p.error)} {track}".rstrip() + "\n")


def _write_binary(rec: Reconstruction, folder: Path) -> None:
    images = _registered(rec)
    cams = [(cid, *_colmap_camera(cid, cam), cam) for cid, cam in rec.cameras.items()]
    with atomic_write(folder / "cameras.bin", "wb") as f:
        f.write(_COUNT.pack(len(cams)))
        for cid, model, params, cam in cams:
            f.write(_CAMERA_HEAD.pack(cid, model.colmap_id, cam.width, cam.height))
            f.write(np.asarray(params, "<f8").tobytes())
    tracks = _written_tracks(rec, {img.image_id for img in images})
    with atomic_write(folder / "images.bin", "wb") as f:
        f.write(_COUNT.pack(len(images)))
        for img in images:
            q = matrix_to_quaternion(img.cam_from_world.rotation)
            f.write(_IMAGE_HEAD.pack(img.image_id, *q.tolist(), *img.cam_from_world.translation.tolist(),
                                     img.camera_id))
            f.write(img.name.encode("utf-8") + b"\0")
            kp = np.empty(img.num_keypoints, _KEYPOINT_DTYPE)
            kp["x"], kp["y"] = img.keypoints[:, 0] + PIXEL_SHIFT, img.keypoints[:, 1] + PIXEL_SHIFT
            kp["point3d_id"] = img.point3d_ids
            f.write(_COUNT.pack(img.num_keypoints) + kp.tobytes())
    with atomic_write(folder / "points3D.bin", "wb") as f:
        f.write(_COUNT.pack(len(tracks)))
        # Fixed-size heads and the tracks are built as two arrays, then interleaved record by record.
        head = np.empty(len(tracks), _POINT_HEAD_DTYPE)
        if tracks:
            head["id"] = [pid for pid, *_ in tracks]
            head["xyz"] = np.stack([p.xyz for _, p, _, _ in tracks])
            head["rgb"] = np.stack([p.color for _, p, _, _ in tracks])
            head["error"] = [p.error for _, p, _, _ in tracks]
            head["length"] = [len(t) for _, _, t, _ in tracks]
        tr = np.empty(int(head["length"].sum()), _TRACK_DTYPE)
        if tracks:
            tr["image_id"] = np.concatenate([t for _, _, t, _ in tracks])
            tr["keypoint"] = np.concatenate([k for _, _, _, k in tracks])
        head_bytes, tr_bytes = memoryview(head.tobytes()), memoryview(tr.tobytes())
        ptr = (np.concatenate([[0], np.cumsum(head["length"].astype(np.int64))]) * _TRACK_DTYPE.itemsize).tolist()
        hs = _POINT_HEAD_DTYPE.itemsize
        f.write(b"".join(part for row in range(len(tracks))
                         for part in (head_bytes[row * hs:(row + 1) * hs], tr_bytes[ptr[row]:ptr[row + 1]])))


def write_model(rec: Reconstruction, folder: str | os.PathLike, binary: bool = True) -> None:
    """Write ``rec`` as a COLMAP sparse model into ``folder`` (created if missing), each file atomically.

    binary: cameras.bin/images.bin/points3D.bin, else the .txt files. Only registered images are written (as
    COLMAP does); keypoints without a point get POINT3D_ID −1, and observations in unregistered images are left
    out of the tracks. Principal points and keypoints are shifted by +0.5 px. ValueError for a camera model
    COLMAP lacks (BAL) or an id outside COLMAP's ranges.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (_write_binary if binary else _write_text)(rec, folder)
