"""Read and write Bundle Adjustment in the Large (BAL) problem files, plain text or bz2-compressed.

Format (Agarwal, Snavely, Seitz & Szeliski, "Bundle Adjustment in the Large", ECCV 2010): a header
``num_cameras num_points num_observations``; one line ``camera_index point_index x y`` per observation;
then 9 values per camera (Rodrigues r1 r2 r3, translation t1 t2 t3, focal f, radial k1 k2) and 3 per
point, whitespace-separated (usually one per line). BAL projects P = R·X + t, p = −P[:2]/P[2],
x = f·(1 + k1‖p‖² + k2‖p‖⁴)·p, with the origin at the image centre, +y up and the camera looking down −z.

This module is the only place that converts to raybundle's camera frame (x right, y down, z forward):
with F = diag(1, −1, −1), R = F·R_bal, t = F·t_bal and an observation (x, y) becomes (x, −y). The
projection of every point is then unchanged, so residuals are the same in both conventions.
"""

from __future__ import annotations

import os
import re
from itertools import chain

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.errors import InputError, MissingInputError
from raybundle.geometry.rotation import matrix_to_rotvec, rotvec_to_matrix
from raybundle.io._text import compression_of, decompress_bounded
from raybundle.io.atomic import atomic_write
from raybundle.scene.bundle_problem import BundleProblem, Observations

__all__ = ["read_bal", "write_bal"]

_HEADER = ("num_cameras", "num_points", "num_observations")
_OBS_FIELDS = ("camera_index", "point_index", "x", "y")
_CAMERA_FIELDS = ("r1", "r2", "r3", "t1", "t2", "t3", "f", "k1", "k2")
_POINT_FIELDS = ("x", "y", "z")
_FLIP = np.array([1.0, -1.0, -1.0])  # F = diag(1, −1, −1): BAL camera frame <-> raybundle camera frame
_BZ2_MAGIC = b"BZh"
_INTEGER = re.compile(r"[+-]?[0-9]+")


class _Tokens:
    """The whitespace-separated tokens of a text with the 1-based line of each."""

    def __init__(self, path: str, text: str) -> None:
        self.path = path
        per_line = [line.split() for line in text.split("\n")]
        self.counts = np.fromiter(map(len, per_line), dtype=np.int64, count=len(per_line))
        self.tokens: list[str] = list(chain.from_iterable(per_line))
        self.line = np.repeat(np.arange(1, len(per_line) + 1), self.counts)

    def __len__(self) -> int:
        return len(self.tokens)

    def error(self, k: int, what: str) -> InputError:
        """An InputError at the line of token ``k``."""
        return InputError(self.path, what, int(self.line[k]))


class _Layout:
    """Where each value lies in the token stream, for a header (C, P, M)."""

    def __init__(self, num_cameras: int, num_points: int, num_observations: int) -> None:
        self.C, self.P, self.M = num_cameras, num_points, num_observations
        self.obs0 = 3
        self.cam0 = self.obs0 + 4 * self.M
        self.pt0 = self.cam0 + 9 * self.C
        self.end = self.pt0 + 3 * self.P

    def describe(self, k: int) -> str:
        """Name the value that token ``k`` should hold, e.g. 'camera 3 f'."""
        if k < self.obs0:
            return f"header {_HEADER[k]}"
        if k < self.cam0:
            j = k - self.obs0
            return f"observation {j // 4} {_OBS_FIELDS[j % 4]}"
        if k < self.pt0:
            j = k - self.cam0
            return f"camera {j // 9} {_CAMERA_FIELDS[j % 9]}"
        j = k - self.pt0
        return f"point {j // 3} {_POINT_FIELDS[j % 3]}"


def _read_text(path: str) -> str:
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        raise MissingInputError(path, "no such file") from None
    except IsADirectoryError:
        raise InputError(path, "is a directory, expected a BAL file") from None
    except OSError as e:
        raise InputError(path, f"cannot read: {e.strerror or e}") from e
    if compression_of(path, raw):
        raw = decompress_bounded(path, raw, _implied_size)
    return raw.decode("utf-8", errors="replace")


# No BAL value needs more than this many characters with its separator (a %.17g double takes 24).
_MAX_VALUE_CHARS = 40


def _implied_size(head: bytes) -> int | None:
    """The most bytes a BAL file whose text begins with ``head`` can hold, from its header; None without one."""
    words = head[:4096].split(None, 3)
    try:
        C, P, M = (int(w) for w in words[:3])
    except ValueError:
        return len(head)  # no header: the first MiB is enough for the parser to say so
    if min(C, P, M) < 0:
        return len(head)
    return _MAX_VALUE_CHARS * (3 + 4 * M + 9 * C + 3 * P) + 4096


def _parse_header(tok: _Tokens) -> _Layout:
    path = tok.path
    if len(tok) == 0:
        raise InputError(path, "empty file: expected a header 'num_cameras num_points num_observations'")
    header_line = int(tok.line[0])
    n_fields = int(tok.counts[header_line - 1])
    if n_fields != 3:
        raise InputError(
            path,
            f"header: expected 3 fields 'num_cameras num_points num_observations', found {n_fields}",
            header_line,
        )
    counts = []
    for name, s in zip(_HEADER, tok.tokens[:3], strict=True):
        if not _INTEGER.fullmatch(s):
            raise InputError(path, f"header: expected an integer {name}, found {s!r}", header_line)
        if int(s) < 0:
            raise InputError(path, f"header: {name} must be non-negative, found {s!r}", header_line)
        counts.append(int(s))
    return _Layout(*counts)


def _check_observation_lines(tok: _Tokens, lay: _Layout) -> None:
    """When the observations are laid out one per line (most of their lines hold 4 fields), check each."""
    if lay.M == 0 or len(tok) <= lay.obs0:
        return
    first = int(tok.line[lay.obs0]) - 1  # 0-based index of the first observation line
    following = tok.counts[first:]
    line_idx = first + np.flatnonzero(following > 0)[: lay.M]
    fields = tok.counts[line_idx]
    if np.count_nonzero(fields == 4) * 2 <= len(fields):
        return  # free layout: values are only whitespace-separated
    bad = np.flatnonzero(fields != 4)
    if bad.size:
        j = int(bad[0])
        raise InputError(
            tok.path,
            f"observation {j} of {lay.M}: expected 4 fields 'camera_index point_index x y', "
            f"found {int(fields[j])}",
            int(line_idx[j]) + 1,
        )


def _check_count(tok: _Tokens, lay: _Layout) -> None:
    n = len(tok)
    implied = (
        f"{lay.end} values (3 header, 4×{lay.M} observation, 9×{lay.C} camera and 3×{lay.P} point values)"
    )
    if n < lay.end:
        raise tok.error(
            n - 1,
            f"truncated file: the header implies {implied}, found {n}; "
            f"the first missing value is {lay.describe(n)}",
        )
    if n > lay.end:
        raise tok.error(
            lay.end,
            f"unexpected value {tok.tokens[lay.end]!r} after the last point: the header implies {implied}, "
            f"found {n}",
        )


def _parse_indices(tok: _Tokens, lay: _Layout, field: int, upper: int) -> np.ndarray:
    start = lay.obs0 + field
    strs = tok.tokens[start : lay.cam0 : 4]
    name = _OBS_FIELDS[field].replace("_", " ")
    try:
        idx = np.array(strs, dtype=np.int64)
    except (ValueError, OverflowError):
        for j, s in enumerate(strs):
            try:
                np.int64(int(s))
            except (ValueError, OverflowError):
                what = f"observation {j}: expected an integer {name}, found {s!r}"
                raise tok.error(start + 4 * j, what) from None
        raise
    bad = np.flatnonzero((idx < 0) | (idx >= upper))
    if bad.size:
        j = int(bad[0])
        raise tok.error(start + 4 * j, f"observation {j}: {name} {int(idx[j])} is out of range [0, {upper})")
    return idx


def _parse_values(tok: _Tokens, lay: _Layout) -> np.ndarray:
    """All tokens after the header as floats, (end - 3,); rejects non-numbers, NaN and inf."""
    strs = tok.tokens[lay.obs0 : lay.end]
    try:
        values = np.array(strs, dtype=np.float64)
    except ValueError:
        for j, s in enumerate(strs):
            try:
                float(s)
            except ValueError:
                k = lay.obs0 + j
                raise tok.error(k, f"expected a number for {lay.describe(k)}, found {s!r}") from None
        raise
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        k = lay.obs0 + int(bad[0])
        raise tok.error(k, f"non-finite value {tok.tokens[k]!r} for {lay.describe(k)}")
    return values


def _check_all_observed(tok: _Tokens, lay: _Layout, cam_idx: np.ndarray, pt_idx: np.ndarray) -> None:
    unseen = np.flatnonzero(np.bincount(cam_idx, minlength=lay.C) == 0)
    if unseen.size:
        c = int(unseen[0])
        raise tok.error(lay.cam0 + 9 * c, f"camera {c} has no observation")
    unseen = np.flatnonzero(np.bincount(pt_idx, minlength=lay.P) == 0)
    if unseen.size:
        p = int(unseen[0])
        raise tok.error(lay.pt0 + 3 * p, f"point {p} has no observation")


def _check_duplicates(tok: _Tokens, lay: _Layout, cam_idx, pt_idx, values) -> None:
    """Two observations of one point in one camera at different pixels contradict each other: an error at the line
    of the second. Exact repeats are let through (they only weigh the measurement twice)."""
    if lay.M < 2:
        return
    key = cam_idx * np.int64(lay.P) + pt_idx
    order = np.argsort(key, kind="stable")
    same = np.flatnonzero(key[order][1:] == key[order][:-1])
    if same.size == 0:
        return
    xy = values[: 4 * lay.M].reshape(lay.M, 4)[:, 2:4]
    first, second = order[same], order[same + 1]
    conflict = np.flatnonzero(np.any(xy[first] != xy[second], axis=1))
    if conflict.size:
        a, b = int(first[conflict[0]]), int(second[conflict[0]])
        a, b = min(a, b), max(a, b)
        raise tok.error(lay.obs0 + 4 * b, f"observation {b} repeats camera {int(cam_idx[b])} and point "
                        f"{int(pt_idx[b])} of observation {a} (line {int(tok.line[lay.obs0 + 4 * a])}) at another "
                        f"pixel ({xy[b, 0]:g}, {xy[b, 1]:g} against {xy[a, 0]:g}, {xy[a, 1]:g})")


def read_bal(path: str | os.PathLike) -> BundleProblem:
    """Read a BAL problem file (``.txt``, or bz2-compressed by ``.bz2`` suffix or content).

    Returns a BundleProblem in raybundle's convention with C BAL cameras ``params (3,) = (f, k1, k2)``,
    one image per camera (``image_camera = arange(C)``), ``cam_from_world (C, 6)``, ``points (P, 3)`` and
    M observations with ``xy (M, 2)`` (origin at the image centre, +y down).

    Raises InputError ("{path}:{line}: {what}") for a malformed file (conflicting duplicate observations
    included), and MissingInputError (an InputError and a FileNotFoundError) for a missing one. Compressed input
    is decompressed in a stream, refused past what its header implies (a decompression bomb fails fast).
    """
    path = os.fspath(path)
    tok = _Tokens(path, _read_text(path))
    lay = _parse_header(tok)
    _check_observation_lines(tok, lay)
    _check_count(tok, lay)
    cam_idx = _parse_indices(tok, lay, 0, lay.C)
    pt_idx = _parse_indices(tok, lay, 1, lay.P)
    values = _parse_values(tok, lay)
    _check_all_observed(tok, lay, cam_idx, pt_idx)
    _check_duplicates(tok, lay, cam_idx, pt_idx, values)

    n_obs = 4 * lay.M
    xy = values[:n_obs].reshape(lay.M, 4)[:, 2:4] * np.array([1.0, -1.0])
    cams = values[n_obs : n_obs + 9 * lay.C].reshape(lay.C, 9)
    points = values[n_obs + 9 * lay.C :].reshape(lay.P, 3)

    R = rotvec_to_matrix(cams[:, 0:3]) * _FLIP[:, None]  # F·R_bal: flip rows 1 and 2
    cam_from_world = np.hstack([matrix_to_rotvec(R).reshape(lay.C, 3), cams[:, 3:6] * _FLIP])
    return BundleProblem(
        cameras=[Camera("BAL", p) for p in cams[:, 6:9]],
        image_camera=np.arange(lay.C),
        cam_from_world=cam_from_world,
        points=points,
        observations=Observations(image=cam_idx, point=pt_idx, xy=xy),
    )


def _check_writable(problem: BundleProblem) -> None:
    for c, cam in enumerate(problem.cameras):
        if cam.model != "BAL":
            raise ValueError(
                f"write_bal: camera {c} has model {cam.model!r}; "
                "BAL files hold only 'BAL' cameras (f, k1, k2)"
            )
    ic = np.asarray(problem.image_camera)
    if ic.shape != (problem.num_cameras,) or np.any(ic != np.arange(problem.num_cameras)):
        raise ValueError(
            "write_bal: BAL files hold one camera per image, so image_camera must be "
            f"arange({problem.num_cameras}); got {problem.num_images} images with image_camera {ic}"
        )
    sigma = problem.observations.sigma
    if sigma is not None and np.any(sigma != 1.0):
        raise ValueError(
            "write_bal: BAL files cannot store observation sigmas; set observations.sigma = None"
        )


def _lines(values: np.ndarray) -> str:
    return "".join(f"{v!r}\n" for v in values.ravel().tolist())


def write_bal(path: str | os.PathLike, problem: BundleProblem) -> None:
    """Write ``problem`` as a BAL file, atomically; bz2-compressed when ``path`` ends in ``.bz2``.

    The inverse of ``read_bal``: R_bal = F·R, t_bal = F·t, y_bal = −y, values printed with full
    (round-trip) precision. Raises ValueError unless every camera has model "BAL" and image_camera is
    arange(C) (BAL ties one camera to each image), or if observations carry non-unit sigmas.
    """
    _check_writable(problem)
    obs = problem.observations
    C = problem.num_cameras
    pose = np.asarray(problem.cam_from_world, dtype=np.float64).reshape(C, 6)
    R_bal = rotvec_to_matrix(pose[:, 0:3]).reshape(C, 3, 3) * _FLIP[:, None]
    cams = np.hstack(
        [
            matrix_to_rotvec(R_bal).reshape(C, 3),
            pose[:, 3:6] * _FLIP,
            np.array([cam.params for cam in problem.cameras]).reshape(C, 3),
        ]
    )
    xy = np.asarray(obs.xy, dtype=np.float64)
    header = f"{C} {problem.num_points} {len(obs)}\n"
    obs_text = "".join(
        f"{c} {p} {x!r} {y!r}\n"
        for c, p, x, y in zip(
            obs.image.tolist(), obs.point.tolist(), xy[:, 0].tolist(), (-xy[:, 1]).tolist(), strict=True
        )
    )
    with atomic_write(path, "w") as f:
        f.write(header)
        f.write(obs_text)
        f.write(_lines(cams))
        f.write(_lines(np.asarray(problem.points, dtype=np.float64)))
