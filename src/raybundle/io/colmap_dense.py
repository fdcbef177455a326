"""COLMAP's dense-reconstruction files: depth and normal maps (``.bin`` arrays), fused clouds (PLY with normals) and
their visibility (``fused.ply.vis``).

Array format (COLMAP ``src/colmap/mvs/mat.h``, ``scripts/python/read_write_dense.py``): an ASCII header
``width&height&channels&`` followed by ``width·height·channels`` little-endian float32 values, channel by channel,
each channel row by row (x fastest). A depth map has one channel (depth along the optical axis, 0 where unknown);
a normal map has three (the unit normal in the camera frame, pointing towards the camera).

Pixel convention: raybundle's maps hold at index (row, col) the depth of the ray through the pixel centre (col, row)
(raybundle's convention). COLMAP's MVS (``fusion.cc``, its PatchMatch) back-projects index (row, col) through the
image point (col, row) of COLMAP's convention, in which the centre lies at (col + 0.5, row + 0.5): the two read the
same file half a pixel apart. The arrays are exchanged as they are; the shift is not resampled.

Fused PLY (COLMAP ``WriteBinaryPlyPoints``): binary little-endian vertices with float x, y, z, float nx, ny, nz and
uchar red, green, blue. Visibility (COLMAP ``WritePointsVisibility``): uint64 point count, then per point a uint32
count and that many uint32 image indices (the position of the image in the workspace's image list).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from raybundle._validation import as_array
from raybundle.errors import InputError, MissingInputError
from raybundle.io._text import read_bytes
from raybundle.io.atomic import atomic_write
from raybundle.scene.visibility import PointVisibility

__all__ = ["read_array", "read_fused_ply", "read_visibility", "write_array", "write_fused_ply", "write_visibility"]

_MAX_HEADER = 64  # three integers and three ampersands


def read_array(path: str | os.PathLike) -> np.ndarray:
    """A COLMAP ``.bin`` array: (H, W) float32 for one channel, (H, W, C) float32 otherwise.

    Raises MissingInputError for a missing file and InputError naming the file for a bad header or a size that does
    not match it.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MissingInputError(path)
    with open(path, "rb") as fh:
        data = fh.read()
    fields, offset = [], 0
    for _ in range(3):
        end = data.find(b"&", offset, offset + _MAX_HEADER)
        if end < 0:
            raise InputError(path, "not a COLMAP array: the header must read width&height&channels&")
        try:
            fields.append(int(data[offset:end]))
        except ValueError:
            raise InputError(path, f"not a COLMAP array: header field {data[offset:end]!r} is not an integer") from None
        offset = end + 1
    width, height, channels = fields
    if width <= 0 or height <= 0 or channels <= 0:
        raise InputError(path, f"not a COLMAP array: size {width}x{height}x{channels}")
    expected = width * height * channels * 4
    if len(data) - offset != expected:
        raise InputError(path, f"the header announces {width}x{height}x{channels} float32 values ({expected} bytes) "
                               f"but the file holds {len(data) - offset} bytes after it")
    planes = np.frombuffer(data, dtype="<f4", offset=offset).reshape(channels, height, width)
    array = np.ascontiguousarray(np.moveaxis(planes, 0, -1)).astype(np.float32)
    return array[:, :, 0] if channels == 1 else array


def write_array(path: str | os.PathLike, array) -> None:
    """Write (H, W) or (H, W, C) values as a COLMAP ``.bin`` array (float32), atomically."""
    a = np.asarray(array, dtype=np.float32)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or 0 in a.shape:
        raise ValueError(f"array must have shape (H, W) or (H, W, C), got {np.shape(array)}")
    height, width, channels = a.shape
    with atomic_write(path, "wb") as fh:
        fh.write(f"{width}&{height}&{channels}&".encode("ascii"))
        fh.write(np.ascontiguousarray(np.moveaxis(a, -1, 0)).astype("<f4").tobytes())


_FUSED_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"),
                         ("red", "u1"), ("green", "u1"), ("blue", "u1")])


def write_fused_ply(path: str | os.PathLike, points, normals, colors) -> None:
    """Write a fused cloud as COLMAP does: points (N, 3), normals (N, 3), colors (N, 3) uint8; binary PLY."""
    x = as_array("points", points, (None, 3))
    n = as_array("normals", normals, (x.shape[0], 3))
    c = np.asarray(colors)
    if c.shape != x.shape or np.any(c < 0) or np.any(c > 255):
        raise ValueError(f"colors must have shape {x.shape} with values in [0, 255], got {c.shape}")
    vertex = np.empty(x.shape[0], dtype=_FUSED_DTYPE)
    for i, a in enumerate(("x", "y", "z")):
        vertex[a] = x[:, i]
    for i, a in enumerate(("nx", "ny", "nz")):
        vertex[a] = n[:, i]
    for i, a in enumerate(("red", "green", "blue")):
        vertex[a] = c[:, i]
    head = ["ply", "format binary_little_endian 1.0", f"element vertex {x.shape[0]}",
            *(f"property float {a}" for a in ("x", "y", "z", "nx", "ny", "nz")),
            *(f"property uchar {a}" for a in ("red", "green", "blue")), "end_header"]
    with atomic_write(path, "wb") as fh:
        fh.write(("\n".join(head) + "\n").encode("ascii"))
        fh.write(vertex.tobytes())


def read_fused_ply(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points (N, 3) float64, normals (N, 3) float64, colors (N, 3) uint8) of a PLY written by
    ``write_fused_ply`` or COLMAP's stereo fusion; InputError for another layout."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MissingInputError(path)
    with open(path, "rb") as fh:
        data = fh.read()
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        raise InputError(path, "not a PLY file")
    lines = data[:end].decode("ascii", "replace").splitlines()
    props = [ln.split()[-1] for ln in lines if ln.startswith("property")]
    counts = [int(ln.split()[-1]) for ln in lines if ln.startswith("element vertex")]
    if "format binary_little_endian 1.0" not in lines or props != list(_FUSED_DTYPE.names) or len(counts) != 1:
        raise InputError(path, "expected COLMAP's fused layout (binary: float x y z nx ny nz, uchar red green blue)")
    body = data[end + len(b"end_header\n"):]
    if len(body) != counts[0] * _FUSED_DTYPE.itemsize:
        raise InputError(path, f"the header announces {counts[0]} vertices, the body holds {len(body)} bytes")
    v = np.frombuffer(body, dtype=_FUSED_DTYPE)
    points = np.column_stack([v["x"], v["y"], v["z"]]).astype(np.float64)
    normals = np.column_stack([v["nx"], v["ny"], v["nz"]]).astype(np.float64)
    return points, normals, np.column_stack([v["red"], v["green"], v["blue"]])


def write_visibility(path: str | os.PathLike, visibility: PointVisibility | Sequence[np.ndarray]) -> None:
    """Write ``visibility`` (a PointVisibility, or per point the (K_i,) indices of the images that see it) in
    COLMAP's ``fused.ply.vis`` layout, atomically."""
    if not isinstance(visibility, PointVisibility):
        visibility = PointVisibility.from_lists(visibility)  # checks for negative indices
    counts = visibility.counts()
    n = len(visibility)
    words = np.empty(n + len(visibility.image_indices), dtype="<u4")
    heads = visibility.offsets[:-1] + np.arange(n)
    words[heads] = counts
    body = np.ones(len(words), dtype=bool)
    body[heads] = False
    words[body] = visibility.image_indices
    with atomic_write(path, "wb") as fh:
        fh.write(np.uint64(n).astype("<u8").tobytes())
        fh.write(words.tobytes())


def read_visibility(path: str | os.PathLike, num_points: int | None = None) -> PointVisibility:
    """Read COLMAP's ``fused.ply.vis``: the images that see each fused point.

    num_points: the number of points of the cloud the file belongs to, checked against its header when given.
    Raises MissingInputError for a missing file and InputError naming the file for a short or inconsistent one.
    """
    path = os.fspath(path)
    data = read_bytes(path)
    if len(data) < 8:
        raise InputError(path, f"too short for the uint64 point count ({len(data)} bytes)")
    n = int(np.frombuffer(data, "<u8", 1)[0])
    if num_points is not None and n != num_points:
        raise InputError(path, f"lists {n} points, but the cloud has {num_points}")
    words = np.frombuffer(data, "<u4", (len(data) - 8) // 4, 8)
    if (len(data) - 8) % 4:
        raise InputError(path, "the body is not a whole number of uint32 words")
    if n > len(words):  # every point takes at least its count word; also bounds the arrays below
        raise InputError(path, f"announces {n} points, but holds only {len(words)} uint32 words")
    # Walk the counts: each point's block is its count followed by that many indices.
    offsets = np.zeros(n + 1, dtype=np.int64)
    starts = np.empty(n, dtype=np.int64)
    pos = 0
    for i in range(n):
        if pos >= len(words):
            raise InputError(path, f"ends early: point {i} of {n} has no count")
        k = int(words[pos])
        starts[i] = pos + 1
        offsets[i + 1] = offsets[i] + k
        pos += 1 + k
    if pos != len(words):
        raise InputError(path, f"ends early or has trailing data: {len(words)} words, the counts need {pos}")
    counts = np.diff(offsets)
    take = np.repeat(starts, counts) + (np.arange(offsets[-1]) - np.repeat(offsets[:-1], counts))
    return PointVisibility(offsets, words[take].astype(np.int64))
