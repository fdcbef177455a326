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


# ASCII whitespace (what bytes.split() splits on), and the bytes an integer token may hold.
_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[list(b" \t\n\r\v\f")] = True
_NOT_INTEGER = ~_WHITESPACE
_NOT_INTEGER[list(b"0123456789+-")] = False


class _Tokens:
    """The whitespace-separated tokens of a file's bytes: where each starts, and how many each line holds.

    Positions are a numpy array rather than a list of strings: a file of tiny tokens ("0 1 0 1 ...") would cost
    about 60 bytes a token as Python strings (3 GB for 88 MB of text); here it costs 4, plus 8 for its value.
    """

    _BLOCK = 1 << 23  # bytes scanned at a time, so that no temporary is as large as the file

    def __init__(self, path: str, raw: bytes) -> None:
        self.path, self.raw = path, raw
        b = np.frombuffer(raw, dtype=np.uint8)
        index = np.int32 if len(raw) < 2**31 - 1 else np.int64
        begins = []
        for a in range(0, len(b), self._BLOCK):
            ws = _WHITESPACE[b[max(a - 1, 0):a + self._BLOCK]]
            edge = ~ws[1:] & ws[:-1] if a else np.concatenate(([not ws[0]], ~ws[1:] & ws[:-1]))
            begins.append((np.flatnonzero(edge) + (a if a else 0)).astype(index))
        self.starts = np.concatenate(begins) if begins else np.zeros(0, dtype=index)
        del begins
        line_starts = np.flatnonzero(b == ord("\n")).astype(index)
        line_starts += 1
        first = np.searchsorted(self.starts, np.concatenate(([0], line_starts))).astype(index)
        del line_starts
        self.counts = np.diff(np.append(first, len(self.starts)))  # tokens on each line (0-based)

    def __len__(self) -> int:
        return len(self.starts)

    def text(self, k: int) -> str:
        start = int(self.starts[k])
        stop = start + len(self.raw[start:start + 4096].split(None, 1)[0])
        return self.raw[start:stop].decode("utf-8", errors="replace")

    def line(self, k: int) -> int:
        """The 1-based line of token ``k``."""
        return self.raw.count(b"\n", 0, int(self.starts[k])) + 1

    def error(self, k: int, what: str) -> InputError:
        """An InputError at the line of token ``k``."""
        return InputError(self.path, what, self.line(k))

    def _span(self, a: int, b: int) -> bytes:
        """The text of tokens [a, b)."""
        return self.raw[self.starts[a]:self.starts[b] if b < len(self) else len(self.raw)]

    def floats(self, first: int) -> np.ndarray | int:
        """Tokens from ``first`` on as float64, or the index of the first that is not a number."""
        stop = len(self)
        try:
            # The whole text, header included, so that no copy of it is made; the header's 3 values are dropped.
            values = np.fromstring(self.raw, dtype=np.float64, sep=" ")
            if len(values) == stop:
                return values[first:]
        except ValueError:
            pass
        values = None
        chunk = 1 << 16
        for a in range(first, stop, chunk):  # find the culprit: chunk by chunk, then token by token
            b = min(a + chunk, stop)
            try:
                if len(np.fromstring(self._span(a, b), sep=" ")) == b - a:
                    continue
            except ValueError:
                pass
            for k in range(a, b):
                try:
                    if len(np.fromstring(self._span(k, k + 1), sep=" ")) == 1:
                        continue
                except ValueError:
                    pass
                return k
        raise AssertionError("unreachable: a chunk failed but none of its tokens")

    def integer_like(self, ks: np.ndarray) -> np.ndarray:
        """Whether each token of ``ks`` (K,), none of them the last, holds only digits and signs, (K,) bool."""
        if len(ks) == 0:
            return np.zeros(0, dtype=bool)
        bad = _NOT_INTEGER[np.frombuffer(self.raw, dtype=np.uint8)]
        out = np.empty(len(ks), dtype=bool)
        for a in range(0, len(ks), 1 << 20):
            part = ks[a:a + (1 << 20)]
            # From each token's start to the next one's: the whitespace between is not "bad".
            bounds = np.empty(2 * len(part), dtype=np.int64)
            bounds[0::2], bounds[1::2] = self.starts[part], self.starts[part + 1]
            out[a:a + len(part)] = ~np.logical_or.reduceat(bad, bounds)[0::2]
        return out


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


def _read_bytes(path: str) -> bytes:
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
    return raw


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
    header_line = tok.line(0)
    n_fields = int(tok.counts[header_line - 1])
    if n_fields != 3:
        raise InputError(
            path,
            f"header: expected 3 fields 'num_cameras num_points num_observations', found {n_fields}",
            header_line,
        )
    counts = []
    for name, s in zip(_HEADER, (tok.text(k) for k in range(min(3, len(tok)))), strict=True):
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
    first = tok.line(lay.obs0) - 1  # 0-based index of the first observation line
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
            f"unexpected value {tok.text(lay.end)!r} after the last point: the header implies {implied}, "
            f"found {n}",
        )


def _parse_values(tok: _Tokens, lay: _Layout) -> np.ndarray:
    """All tokens after the header as floats, (end - 3,); rejects non-numbers (an index that is not a number as
    an integer expected), NaN and inf."""
    values = tok.floats(lay.obs0)
    if not isinstance(values, np.ndarray):
        k, s = values, tok.text(values)
        if k < lay.cam0 and (k - lay.obs0) % 4 < 2:
            j, field = divmod(k - lay.obs0, 4)
            name = _OBS_FIELDS[field].replace("_", " ")
            raise tok.error(k, f"observation {j}: expected an integer {name}, found {s!r}")
        raise tok.error(k, f"expected a number for {lay.describe(k)}, found {s!r}")
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        k = lay.obs0 + int(bad[0])
        raise tok.error(k, f"non-finite value {tok.text(k)!r} for {lay.describe(k)}")
    return values


def _parse_indices(tok: _Tokens, lay: _Layout, values: np.ndarray, field: int, upper: int) -> np.ndarray:
    """The camera (field 0) or point (field 1) index of each observation, (M,) int64, from the parsed values."""
    start = lay.obs0 + field
    name = _OBS_FIELDS[field].replace("_", " ")
    raw = values[field : 4 * lay.M : 4]
    ks = np.arange(start, lay.cam0, 4)
    bad = np.flatnonzero(~tok.integer_like(ks) | (raw != np.floor(raw)))
    if bad.size:
        j = int(bad[0])
        found = tok.text(start + 4 * j)
        raise tok.error(start + 4 * j, f"observation {j}: expected an integer {name}, found {found!r}")
    bad = np.flatnonzero((raw < 0) | (raw >= upper))
    if bad.size:
        j = int(bad[0])
        raise tok.error(start + 4 * j, f"observation {j}: {name} {int(raw[j])} is out of range [0, {upper})")
    return raw.astype(np.int64)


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
    found = None
    for c in range(0, len(same), 1 << 20):  # in blocks: a file of nothing but repeats must not double its memory
        first, second = order[same[c:c + (1 << 20)]], order[same[c:c + (1 << 20)] + 1]
        conflict = np.flatnonzero(np.any(xy[first] != xy[second], axis=1))
        if conflict.size:
            found = int(first[conflict[0]]), int(second[conflict[0]])
            break
    if found is not None:
        a, b = found
        a, b = min(a, b), max(a, b)
        raise tok.error(lay.obs0 + 4 * b, f"observation {b} repeats camera {int(cam_idx[b])} and point "
                        f"{int(pt_idx[b])} of observation {a} (line {tok.line(lay.obs0 + 4 * a)}) at another "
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
    tok = _Tokens(path, _read_bytes(path))
    lay = _parse_header(tok)
    _check_observation_lines(tok, lay)
    _check_count(tok, lay)
    values = _parse_values(tok, lay)
    cam_idx = _parse_indices(tok, lay, values, 0, lay.C)
    pt_idx = _parse_indices(tok, lay, values, 1, lay.P)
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
