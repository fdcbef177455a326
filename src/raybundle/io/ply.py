"""PLY point clouds: write binary little-endian (or ascii) vertices with colours and edges, read ascii / binary.

Format: Greg Turk, "The PLY Polygon File Format" (1994; http://paulbourke.net/dataformats/ply/). The writer
stores x, y, z as ``double`` (float64, the package's precision; MeshLab, CloudCompare, Open3D and Blender read
it), colours as ``uchar`` red, green, blue, and an optional ``edge`` element (``int`` vertex1, vertex2) for line
drawings such as camera frustums. The reader takes the vertex element's x, y, z and optional red, green, blue
from any of the three formats and skips every other property and element by its declared type.
``camera_frustum_wireframe`` draws a camera's viewing pyramid as such edges.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from raybundle._validation import as_array, check_indices
from raybundle.camera.camera import Camera
from raybundle.camera.projection import unproject
from raybundle.errors import InputError
from raybundle.geometry.rigid import Rigid3
from raybundle.io._text import read_bytes
from raybundle.io.atomic import atomic_write

__all__ = ["PointCloud", "Wireframe", "camera_frustum_wireframe", "read_ply", "write_ply"]

# PLY scalar type names (both spellings of the 1994 spec and of later writers) -> numpy kind and size.
_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_XYZ, _RGB, _NORMAL = ("x", "y", "z"), ("red", "green", "blue"), ("nx", "ny", "nz")


@dataclass(eq=False)
class PointCloud:
    """points (N, 3) float64; colors (N, 3) uint8 or None; normals (N, 3) float64 or None (from nx, ny, nz)."""

    points: np.ndarray
    colors: np.ndarray | None = None
    normals: np.ndarray | None = None


# Centre (vertex 0) to each corner, then around the image border (corners 1..4 clockwise from top-left).
_FRUSTUM_EDGES = np.array([[0, 1], [0, 2], [0, 3], [0, 4], [1, 2], [2, 3], [3, 4], [4, 1]], dtype=np.int64)


class Wireframe(NamedTuple):
    """vertices (V, 3) world points; edges (E, 2) int indices into them (unpacks as ``vertices, edges``)."""

    vertices: np.ndarray
    edges: np.ndarray


def camera_frustum_wireframe(camera: Camera, cam_from_world: Rigid3, size: float) -> Wireframe:
    """The viewing pyramid of a camera: vertices (5, 3), edges (8, 2).

    Vertex 0 is the camera centre; vertices 1–4 are the outer corners of the image (pixel coordinates −0.5 and
    width − 0.5, height − 0.5, as pixel centres sit at integers), top-left, top-right, bottom-right, bottom-left,
    back-projected through the camera model (distortion included) to depth ``size`` (z = size in the camera
    frame, world units). Raises ValueError for a camera without an image size, a non-positive or non-finite
    size; TypeError for arguments of the wrong type.
    """
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a Camera, got {type(camera).__name__}")
    if not isinstance(cam_from_world, Rigid3):
        raise TypeError(f"cam_from_world must be a Rigid3, got {type(cam_from_world).__name__}")
    if not (isinstance(size, int | float | np.number) and np.isfinite(size) and size > 0):
        raise ValueError(f"size must be positive and finite, got {size!r}")
    if camera.width <= 0 or camera.height <= 0:
        raise ValueError(f"the camera has no image size ({camera.width} x {camera.height}): the corners are unknown")
    w, h = camera.width - 0.5, camera.height - 0.5
    corners = np.array([[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]])
    xy = unproject(camera, corners)
    cam = np.vstack([np.zeros(3), float(size) * np.column_stack([xy, np.ones(4)])])
    return Wireframe(cam_from_world.inverse().apply(cam), _FRUSTUM_EDGES.copy())


def write_ply(path, points, colors=None, *, edges=None, binary: bool = True) -> None:
    """Write points (N, 3) with optional colors (N, 3) uint8 and edges (E, 2) vertex indices as PLY.

    binary: binary little-endian (default) or ascii. Coordinates are written as double. The file is written
    atomically. Raises ValueError for bad shapes, non-finite points, colours outside 0–255 or edge indices
    outside [0, N).
    """
    x = as_array("points", points, (None, 3))
    n = x.shape[0]
    rgb = None
    if colors is not None:
        c = np.asarray(colors)
        if c.shape != (n, 3) or not (np.issubdtype(c.dtype, np.integer) or np.issubdtype(c.dtype, np.floating)):
            raise ValueError(f"colors must have shape ({n}, 3) and a numeric type, got {c.shape} {c.dtype}")
        if c.size and (np.any(c < 0) or np.any(c > 255) or np.any(c != np.round(c))):
            raise ValueError("colors must be integers in [0, 255]")
        rgb = c.astype(np.uint8)
    e = None
    if edges is not None:
        e = as_array("edges", edges, (None, 2), dtype=np.int64)
        check_indices("edges", e.ravel(), n)
    vertex = np.empty(n, dtype=[(a, "<f8") for a in _XYZ] + ([(a, "u1") for a in _RGB] if rgb is not None else []))
    for i, a in enumerate(_XYZ):
        vertex[a] = x[:, i]
    if rgb is not None:
        for i, a in enumerate(_RGB):
            vertex[a] = rgb[:, i]
    head = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0", "comment written by raybundle",
            f"element vertex {n}", *(f"property double {a}" for a in _XYZ)]
    if rgb is not None:
        head += [f"property uchar {a}" for a in _RGB]
    if e is not None:
        head += [f"element edge {e.shape[0]}", "property int vertex1", "property int vertex2"]
    head.append("end_header")
    with atomic_write(path, "wb") as fh:
        fh.write(("\n".join(head) + "\n").encode("ascii"))
        if binary:
            fh.write(vertex.tobytes())
            if e is not None:
                fh.write(e.astype("<i4").tobytes())
        else:
            rows = [" ".join(repr(float(v)) for v in r[:3]) + "".join(f" {int(v)}" for v in r[3:]) for r in
                    vertex.tolist()]
            rows += [f"{a} {b}" for a, b in ([] if e is None else e.tolist())]
            fh.write("".join(r + "\n" for r in rows).encode("ascii"))


@dataclass
class _Element:
    name: str
    count: int
    line: int
    props: list[tuple[str, str, str | None]]  # (name, value type, list count type or None)


def _parse_header(path: str, data: bytes) -> tuple[str, list[_Element], int, int]:
    """(format, elements, offset of the body in bytes, 1-based line number of the body's first line)."""
    elements: list[_Element] = []
    fmt, offset, line = None, 0, 0
    while True:
        end = data.find(b"\n", offset)
        if end < 0:
            raise InputError(path, "the header has no end_header line", line=line + 1)
        line += 1
        text = data[offset:end].decode("ascii", errors="replace").strip()
        offset = end + 1
        words = text.split()
        if line == 1:
            if text != "ply":
                raise InputError(path, f"not a PLY file: the first line is {text[:40]!r}, expected 'ply'", line=1)
            continue
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "end_header":
            break
        if words[0] == "format":
            if len(words) != 3 or words[1] not in _FORMATS:
                raise InputError(path, f"bad format line {text!r}; expected 'format ascii|binary_little_endian|"
                                 "binary_big_endian 1.0'", line=line)
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise InputError(path, f"bad element line {text!r}; expected 'element NAME COUNT'", line=line)
            elements.append(_Element(words[1], int(words[2]), line, []))
        elif words[0] == "property":
            if not elements:
                raise InputError(path, "a property comes before any element", line=line)
            if len(words) == 5 and words[1] == "list" and words[2] in _TYPES and words[3] in _TYPES:
                elements[-1].props.append((words[4], words[3], words[2]))
            elif len(words) == 3 and words[1] in _TYPES:
                elements[-1].props.append((words[2], words[1], None))
            else:
                raise InputError(path, f"bad property line {text!r}; expected 'property TYPE NAME' or "
                                 f"'property list TYPE TYPE NAME' with TYPE one of {sorted(set(_TYPES))}", line=line)
        else:
            raise InputError(path, f"unknown header keyword {words[0]!r}", line=line)
    if fmt is None:
        raise InputError(path, "the header has no format line", line=line)
    return fmt, elements, offset, line + 1


def _vertex_columns(path: str, el: _Element) -> tuple[list[int], list[int] | None]:
    names = [p[0] for p in el.props]
    missing = [a for a in _XYZ if a not in names]
    if missing:
        raise InputError(path, f"the vertex element has no {', '.join(missing)} property", line=el.line)
    rgb = [names.index(a) for a in _RGB] if all(a in names for a in _RGB) else None
    return [names.index(a) for a in _XYZ], rgb


def _normal_columns(el: _Element) -> list[int] | None:
    names = [p[0] for p in el.props]
    return [names.index(a) for a in _NORMAL] if all(a in names for a in _NORMAL) else None


def _read_binary(path: str, data: bytes, offset: int, elements: list[_Element], order: str) -> list:
    """The vertex element's rows as a list of per-property arrays."""
    for el in elements:
        if all(p[2] is None for p in el.props):
            dtype = np.dtype([(f"p{i}", order + _TYPES[p[1]]) for i, p in enumerate(el.props)])
            need = el.count * dtype.itemsize
            if len(data) - offset < need:
                raise InputError(path, f"the {el.name} data end early: {el.count} rows need {need} bytes after the "
                                 f"header, the file has {len(data) - offset}")
            if el.name == "vertex":
                rows = np.frombuffer(data, dtype=dtype, count=el.count, offset=offset)
                return [rows[f"p{i}"] for i in range(len(el.props))]
            offset += need
            continue
        cols: list[list] = [[] for _ in el.props]
        try:
            for _ in range(el.count):
                for i, (_name, kind, count_kind) in enumerate(el.props):
                    k = 1
                    if count_kind is not None:
                        k = int(np.frombuffer(data, order + _TYPES[count_kind], 1, offset)[0])
                        offset += np.dtype(_TYPES[count_kind]).itemsize
                    value = np.frombuffer(data, order + _TYPES[kind], k, offset)
                    offset += value.nbytes
                    cols[i].append(value if count_kind is not None else value[0])
        except ValueError:
            raise InputError(path, f"the {el.name} data end early (element declared on header line "
                             f"{el.line})") from None
        if el.name == "vertex":
            return [np.asarray(c) for c in cols]
    raise InputError(path, "the file has no vertex element")


def _read_ascii(path: str, data: bytes, offset: int, first_line: int, elements: list[_Element]) -> list:
    lines = data[offset:].decode("ascii", errors="replace").splitlines()
    row = 0
    for el in elements:
        if el.name != "vertex":
            row += el.count
            continue
        if len(lines) < row + el.count:
            raise InputError(path, f"the vertex data end early: {el.count} rows declared, "
                             f"{max(0, len(lines) - row)} found", line=first_line + len(lines))
        cols: list[list] = [[] for _ in el.props]
        for r in range(row, row + el.count):
            words = lines[r].split()
            pos = 0
            try:
                for i, (_name, _kind, count_kind) in enumerate(el.props):
                    if count_kind is None:
                        cols[i].append(float(words[pos]))
                        pos += 1
                    else:
                        k = int(words[pos])
                        cols[i].append(words[pos + 1 : pos + 1 + k])
                        pos += 1 + k
                if pos != len(words):
                    raise IndexError
            except (IndexError, ValueError):
                raise InputError(path, f"bad vertex row {lines[r][:60]!r}: expected values for "
                                 f"{', '.join(p[0] for p in el.props)}", line=first_line + r) from None
        return [np.asarray(c, dtype=np.float64) if el.props[i][2] is None else c for i, c in enumerate(cols)]
    raise InputError(path, "the file has no vertex element")


def read_ply(path) -> PointCloud:
    """Read the vertices of a PLY file (ascii, binary little- or big-endian) as a ``PointCloud``.

    points (N, 3) float64 from x, y, z; colors (N, 3) uint8 from red, green, blue when all three are present
    (uchar as stored, float colours taken as 0–1 and scaled to 0–255, other integers clipped to 0–255), else None;
    normals (N, 3) float64 from nx, ny, nz when all three are present (as stored, e.g. COLMAP's fused.ply), else
    None.
    Other properties and elements are skipped. Raises MissingInputError for a missing file and InputError naming
    the file (and the line, where there is one) for a malformed header, short or malformed data, no vertex element
    or non-finite coordinates.
    """
    path = os.fspath(path)
    data = read_bytes(path)
    fmt, elements, offset, first_line = _parse_header(path, data)
    vertex = next((el for el in elements if el.name == "vertex"), None)
    if vertex is None:
        raise InputError(path, "the file has no vertex element")
    xyz, rgb = _vertex_columns(path, vertex)
    order = _FORMATS[fmt]
    cols = (_read_ascii(path, data, offset, first_line, elements) if order is None
            else _read_binary(path, data, offset, elements, order))
    points = np.column_stack([np.asarray(cols[i], dtype=np.float64) for i in xyz]) if vertex.count else np.zeros((0, 3))
    if not np.all(np.isfinite(points)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(points), axis=1))[0])
        raise InputError(path, f"vertex {bad} has a non-finite coordinate",
                         line=first_line + bad if order is None and elements[0] is vertex else None)
    colors = None
    if rgb is not None:
        c = np.column_stack([np.asarray(cols[i]) for i in rgb]) if vertex.count else np.zeros((0, 3))
        kinds = {_TYPES[vertex.props[i][1]] for i in rgb}
        if kinds <= {"f4", "f8"}:
            c = np.round(np.asarray(c, dtype=np.float64) * 255.0)
        colors = np.clip(np.nan_to_num(np.asarray(c, dtype=np.float64)), 0, 255).astype(np.uint8)
    normals = None
    nxyz = _normal_columns(vertex)
    if nxyz is not None:
        normals = (np.column_stack([np.asarray(cols[i], dtype=np.float64) for i in nxyz]) if vertex.count
                   else np.zeros((0, 3)))
    return PointCloud(points, colors, normals)
