"""Tests for raybundle.io.ply: round trips, files written byte by byte with struct, malformed files."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from raybundle.camera.camera import Camera
from raybundle.errors import InputError, MissingInputError
from raybundle.geometry.rigid import Rigid3
from raybundle.io.ply import PointCloud, camera_frustum_wireframe, read_ply, write_ply


def _cloud(n=50, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 3)) * 1e3, rng.integers(0, 256, (n, 3), dtype=np.uint8)


@pytest.mark.parametrize("binary", [True, False])
def test_round_trip(tmp_path, binary):
    pts, rgb = _cloud()
    path = tmp_path / "c.ply"
    write_ply(path, pts, rgb, edges=[[0, 1], [1, 2]], binary=binary)
    cloud = read_ply(path)
    assert isinstance(cloud, PointCloud)
    assert cloud.points.shape == (50, 3) and cloud.points.dtype == np.float64
    assert np.array_equal(cloud.points, pts)  # doubles, and repr() in ascii, are exact
    assert cloud.colors.dtype == np.uint8 and np.array_equal(cloud.colors, rgb)
    write_ply(path, pts)
    assert read_ply(path).colors is None and np.array_equal(read_ply(path).points, pts)


def test_binary_layout(tmp_path):
    """The bytes after the header are exactly the little-endian records the header declares."""
    pts, rgb = _cloud(3)
    path = tmp_path / "c.ply"
    write_ply(path, pts, rgb, edges=[[0, 2]])
    data = path.read_bytes()
    head, body = data.split(b"end_header\n")
    assert b"format binary_little_endian 1.0" in head and b"element edge 1" in head
    expected = b"".join(struct.pack("<3d3B", *p, *c) for p, c in zip(pts, rgb, strict=True)) + struct.pack("<2i", 0, 2)
    assert body == expected


def test_reads_an_independently_written_file(tmp_path):
    """A file in the layout other writers use: float coordinates, normals and an alpha before and after the colour,
    a face element with a list property before the vertices, big-endian."""
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(4, 3)).astype(np.float32)
    rgb = rng.integers(0, 256, (4, 3))
    header = (b"ply\nformat binary_big_endian 1.0\ncomment from elsewhere\nelement face 2\n"
              b"property list uchar int vertex_indices\nelement vertex 4\nproperty float x\nproperty float y\n"
              b"property float z\nproperty float nx\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
              b"property uchar alpha\nproperty double quality\nend_header\n")
    faces = struct.pack(">B3i", 3, 0, 1, 2) + struct.pack(">B4i", 4, 0, 1, 2, 3)
    verts = b"".join(struct.pack(">4f4Bd", *p, 0.5, *c, 255, 7.0) for p, c in zip(pts, rgb, strict=True))
    (tmp_path / "x.ply").write_bytes(header + faces + verts)
    cloud = read_ply(tmp_path / "x.ply")
    assert np.array_equal(cloud.points, pts.astype(np.float64))
    assert np.array_equal(cloud.colors, rgb)


def test_reads_ascii_with_float_colours_and_crlf(tmp_path):
    text = ("ply\r\nformat ascii 1.0\r\nelement vertex 2\r\nproperty float x\r\nproperty float y\r\nproperty float z"
            "\r\nproperty float red\r\nproperty float green\r\nproperty float blue\r\nelement edge 1\r\n"
            "property int vertex1\r\nproperty int vertex2\r\nend_header\r\n"
            "1 2 3 1.0 0.5 0\r\n-1 0.25 1e3 0 0 1\r\n0 1\r\n")
    (tmp_path / "a.ply").write_bytes(text.encode())
    cloud = read_ply(tmp_path / "a.ply")
    assert np.array_equal(cloud.points, [[1, 2, 3], [-1, 0.25, 1e3]])
    assert np.array_equal(cloud.colors, [[255, 128, 0], [0, 0, 255]])


def test_frustums_in_a_ply(tmp_path):
    cam = Camera("SIMPLE_PINHOLE", [500.0, 320.0, 240.0], 640, 480)
    verts, edges = camera_frustum_wireframe(cam, Rigid3.identity(), 1.0)
    write_ply(tmp_path / "f.ply", verts, edges=edges)
    assert np.allclose(read_ply(tmp_path / "f.ply").points, verts)
    assert b"element edge 8" in (tmp_path / "f.ply").read_bytes()


def test_write_bad_input(tmp_path):
    pts, rgb = _cloud(5)
    with pytest.raises(ValueError, match="points must have shape"):
        write_ply(tmp_path / "b.ply", pts[:, :2])
    with pytest.raises(ValueError, match="non-finite"):
        write_ply(tmp_path / "b.ply", np.where(pts == pts[2, 2], np.nan, pts))
    with pytest.raises(ValueError, match="colors"):
        write_ply(tmp_path / "b.ply", pts, rgb[:4])
    with pytest.raises(ValueError, match="colors"):
        write_ply(tmp_path / "b.ply", pts, rgb.astype(int) + 200)
    with pytest.raises(ValueError, match="out of range"):
        write_ply(tmp_path / "b.ply", pts, edges=[[0, 5]])
    assert not (tmp_path / "b.ply").exists()


HEADER = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n"


@pytest.mark.parametrize(
    "content, line, match",
    [
        ("plx\n" + HEADER[4:] + "1 2 3\n4 5 6\n", 1, "not a PLY file"),
        (HEADER.replace("format ascii 1.0", "format utf8 1.0") + "1 2 3\n4 5 6\n", 2, "bad format"),
        (HEADER.replace("vertex 2", "vertex two") + "1 2 3\n4 5 6\n", 3, "bad element"),
        (HEADER.replace("float y", "float64x y") + "1 2 3\n4 5 6\n", 5, "bad property"),
        (HEADER.replace("property float z\n", "property float w\n") + "1 2 3\n4 5 6\n", 3, "no z"),
        (HEADER.replace("end_header\n", ""), 7, "end_header"),
        (HEADER + "1 2 3\n4 5\n", 9, "bad vertex row"),
        (HEADER + "1 2 3\n4 5 six\n", 9, "bad vertex row"),
        (HEADER + "1 2 3\n", 9, "end early"),
        (HEADER + "1 2 3\nnan 5 6\n", 9, "non-finite"),
        ("ply\nelement vertex 1\nproperty float x\nend_header\n1\n", 4, "no format"),
        ("ply\nformat ascii 1.0\nproperty float x\nend_header\n", 3, "before any element"),
    ],
)
def test_malformed_files_name_file_and_line(tmp_path, content, line, match):
    path = tmp_path / "bad.ply"
    path.write_text(content)
    with pytest.raises(InputError, match=match) as info:
        read_ply(path)
    assert info.value.path == str(path) and info.value.line == line
    assert str(info.value).startswith(f"{path}:{line}: ")


def test_short_binary_data_and_missing_file(tmp_path):
    path = tmp_path / "short.ply"
    write_ply(path, np.zeros((10, 3)))
    path.write_bytes(path.read_bytes()[:-5])
    with pytest.raises(InputError, match="end early: 10 rows need 240 bytes"):
        read_ply(path)
    with pytest.raises(MissingInputError):
        read_ply(tmp_path / "none.ply")
    (tmp_path / "noverts.ply").write_text("ply\nformat ascii 1.0\nelement face 0\nend_header\n")
    with pytest.raises(InputError, match="no vertex element"):
        read_ply(tmp_path / "noverts.ply")
