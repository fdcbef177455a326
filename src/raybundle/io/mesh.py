"""Triangle meshes and point visibility on disk: PLY and Wavefront OBJ writers, COLMAP's ``fused.ply.vis``.

PLY (Turk 1994): binary little-endian or ascii; vertices as double x, y, z, optional float nx, ny, nz and uchar
red, green, blue; faces as ``property list uchar int vertex_indices``, the layout MeshLab, Open3D, Blender and
COLMAP read. OBJ: ``v x y z [r g b]`` (colours as 0–1 floats, the extension MeshLab and tinyobjloader read),
``vn`` for normals, ``f a b c`` (1-based; ``a//a`` when normals are written).

``fused.ply.vis`` (COLMAP, ``src/colmap/mvs/fusion.cc``, ``WritePointsVisibility``): little-endian uint64 point
count, then per point a uint32 count n and n uint32 image indices.
"""

from __future__ import annotations

import os

import numpy as np

from raybundle.io.atomic import atomic_write
from raybundle.scene.mesh import Mesh

__all__ = ["write_mesh", "write_mesh_obj", "write_mesh_ply"]


def write_mesh(path, mesh: Mesh, *, binary: bool = True) -> None:
    """Write ``mesh`` as PLY or OBJ, chosen by the file's extension (.ply, .obj); atomically.

    Raises ValueError for another extension; TypeError if ``mesh`` is not a Mesh.
    """
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext == ".ply":
        write_mesh_ply(path, mesh, binary=binary)
    elif ext == ".obj":
        write_mesh_obj(path, mesh)
    else:
        raise ValueError(f"{os.fspath(path)}: unknown mesh format {ext!r}; expected .ply or .obj")


def _check(mesh) -> Mesh:
    if not isinstance(mesh, Mesh):
        raise TypeError(f"mesh must be a Mesh, got {type(mesh).__name__}")
    return mesh


def write_mesh_ply(path, mesh: Mesh, *, binary: bool = True) -> None:
    """Write vertices (with normals and colours where the mesh has them) and faces as PLY, atomically."""
    mesh = _check(mesh)
    fields = [(a, "<f8") for a in "xyz"]
    if mesh.normals is not None:
        fields += [(a, "<f4") for a in ("nx", "ny", "nz")]
    if mesh.colors is not None:
        fields += [(a, "u1") for a in ("red", "green", "blue")]
    vertex = np.empty(mesh.num_vertices, dtype=fields)
    for i, a in enumerate("xyz"):
        vertex[a] = mesh.vertices[:, i]
    if mesh.normals is not None:
        for i, a in enumerate(("nx", "ny", "nz")):
            vertex[a] = mesh.normals[:, i]
    if mesh.colors is not None:
        for i, a in enumerate(("red", "green", "blue")):
            vertex[a] = mesh.colors[:, i]
    kinds = {"<f8": "double", "<f4": "float", "u1": "uchar"}
    head = [
        "ply",
        f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
        "comment written by raybundle",
        f"element vertex {mesh.num_vertices}",
        *(f"property {kinds[t]} {a}" for a, t in fields),
        f"element face {mesh.num_faces}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    face = np.empty(mesh.num_faces, dtype=[("n", "u1"), ("v", "<i4", (3,))])
    face["n"] = 3
    face["v"] = mesh.faces
    with atomic_write(path, "wb") as fh:
        fh.write(("\n".join(head) + "\n").encode("ascii"))
        if binary:
            fh.write(vertex.tobytes())
            fh.write(face.tobytes())
        else:
            rows = [
                " ".join(repr(float(v)) if isinstance(v, float) else str(int(v)) for v in r) for r in vertex.tolist()
            ]
            rows += [f"3 {a} {b} {c}" for a, b, c in mesh.faces.tolist()]
            fh.write("".join(r + "\n" for r in rows).encode("ascii"))


def write_mesh_obj(path, mesh: Mesh) -> None:
    """Write the mesh as Wavefront OBJ (vertex colours as 0–1 floats after x y z), atomically."""
    mesh = _check(mesh)
    cols = [mesh.vertices]
    if mesh.colors is not None:
        cols.append(mesh.colors / 255.0)
    v = np.hstack(cols)
    fmt = " ".join(["%.17g"] * 3 + ["%.6g"] * (v.shape[1] - 3))
    with atomic_write(path, "w") as fh:
        fh.write("# written by raybundle\n")
        np.savetxt(fh, v, fmt="v " + fmt)
        if mesh.normals is not None:
            np.savetxt(fh, mesh.normals, fmt="vn %.7g %.7g %.7g")
            f = mesh.faces + 1
            np.savetxt(fh, np.repeat(f, 2, axis=1), fmt="f %d//%d %d//%d %d//%d")
        else:
            np.savetxt(fh, mesh.faces + 1, fmt="f %d %d %d")
