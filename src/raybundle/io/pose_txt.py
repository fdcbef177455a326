"""Camera-pose text files: one line per image ``NAME QW QX QY QZ TX TY TZ``, cam_from_world, '#' comments.

The quaternion (Hamilton, w first) and translation follow COLMAP's images.txt: x_cam = R(q)·x_world + t.
"""

from __future__ import annotations

import os

import numpy as np

from raybundle.errors import InputError
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import matrix_to_quaternion, quaternion_to_matrix
from raybundle.io._text import read_lines
from raybundle.io.atomic import atomic_write

__all__ = ["read_pose_txt", "write_pose_txt"]


def read_pose_txt(path) -> dict[str, Rigid3]:
    """Image name -> cam_from_world ``Rigid3`` from a pose text file (quaternions are normalised).

    Raises MissingInputError for a missing file and InputError naming the file and line for a line without
    8 fields, a non-numeric or non-finite value, a zero quaternion or a repeated name.
    """
    path = os.fspath(path)
    lines = read_lines(path)
    poses: dict[str, Rigid3] = {}
    for number, line in enumerate(lines, start=1):
        words = line.split()
        if not words or words[0].startswith("#"):
            continue
        if len(words) != 8:
            raise InputError(path, f"expected 'NAME QW QX QY QZ TX TY TZ' (8 fields), got {len(words)}", line=number)
        try:
            values = np.array(words[1:], dtype=np.float64)
        except ValueError:
            raise InputError(path, f"non-numeric pose value in {line.strip()[:60]!r}", line=number) from None
        if not np.all(np.isfinite(values)):
            raise InputError(path, "non-finite pose value", line=number)
        if not np.linalg.norm(values[:4]) > 1e-12:
            raise InputError(path, "zero quaternion", line=number)
        if words[0] in poses:
            raise InputError(path, f"image {words[0]!r} appears twice", line=number)
        poses[words[0]] = Rigid3(quaternion_to_matrix(values[:4]), values[4:])
    return poses


def write_pose_txt(path, poses: dict[str, Rigid3]) -> None:
    """Write image name -> cam_from_world ``Rigid3`` as a pose text file (atomically), names in sorted order.

    Raises ValueError for a name with whitespace (the format splits on it) and TypeError for a non-Rigid3.
    """
    rows = ["# NAME QW QX QY QZ TX TY TZ (cam_from_world, x_cam = R(q)·x_world + t)"]
    for name in sorted(poses):
        pose = poses[name]
        if not isinstance(pose, Rigid3):
            raise TypeError(f"poses[{name!r}] must be a Rigid3, got {type(pose).__name__}")
        if not name or any(ch.isspace() for ch in name):
            raise ValueError(f"image name {name!r} is empty or contains whitespace")
        values = [*matrix_to_quaternion(pose.rotation), *pose.translation]
        rows.append(name + "".join(f" {float(v)!r}" for v in values))
    with atomic_write(path, "w") as fh:
        fh.write("\n".join(rows) + "\n")
