"""The match store: a SQLite database in COLMAP's ``database.db`` schema (COLMAP 4.x, as pycolmap 4.2 writes it).

Tables and blob layouts, as COLMAP's ``database.cc``: ``cameras`` (model id, width, height, params float64 blob,
prior_focal_length), ``images`` (name, camera_id) with one ``rigs`` row per camera and one ``frames`` /
``frame_data`` row per image (COLMAP 4 maps frames, not bare images), ``keypoints`` (rows × 6 float32: x, y and
the affine shape a11, a12, a21, a22 = σ·[[cos θ, −sin θ], [sin θ, cos θ]]), ``descriptors`` (rows × 128 uint8,
type 0 = SIFT: the unit descriptor × 512, rounded and clipped to 255, as COLMAP stores its own), ``matches`` and
``two_view_geometries`` (rows × 2 uint32 keypoint indices; config; F, E, H as row-major 3 × 3 float64; cam2_from_cam1
as qvec (w, x, y, z) and tvec float64). A pair (image_id1, image_id2) is stored once, under
``pair_id = min · 2147483647 + max``, with the matches' columns in the order of the ids.

Conventions converted here and nowhere else: COLMAP's pixel centres are at +0.5 (keypoints, principal points and
F and H, which act on pixels; E acts on normalised rays and is unchanged), and configurations are COLMAP's integers.

One table is raybundle's own, which COLMAP ignores: ``raybundle_two_view`` keeps each pair's median triangulation
angle (COLMAP's ``tri_angle``, which its schema does not store), so that a resumed run ranks initial pairs as the
uninterrupted one would.

Writes are transactional: ``with db.transaction():`` commits a group of rows at once or none of them, so a run that
is interrupted leaves every pair it stored whole and the next run resumes from ``stored_pairs()``.
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.camera.models import CAMERA_MODELS
from raybundle.errors import InputError
from raybundle.geometry.rigid import Rigid3
from raybundle.geometry.rotation import matrix_to_quaternion, quaternion_to_matrix
from raybundle.geometry.two_view import TwoViewConfiguration
from raybundle.scene.keypoints import Keypoints

__all__ = [
    "MAX_IMAGE_ID",
    "DatabaseImage",
    "MatchDatabase",
    "StoredTwoViewGeometry",
    "image_ids_of_pair",
    "pair_id_of",
]

# COLMAP's kMaxNumImages: pair ids are image_id1 · this + image_id2.
MAX_IMAGE_ID = 2147483647
PIXEL_SHIFT = 0.5  # COLMAP's centre of the top-left pixel, in our pixels
_SENSOR_CAMERA = 0  # COLMAP's SensorType::CAMERA
_SIFT = 0  # COLMAP's FeatureExtractorType::SIFT, the descriptors' type
_DESCRIPTOR_SCALE = 512.0  # COLMAP's FeatureDescriptorsToUnsignedByte

# TwoViewConfiguration <-> COLMAP's TwoViewGeometry::ConfigurationType. COLMAP's PLANAR_OR_PANORAMIC (6) reads as
# PLANAR; UNDEFINED (0), WATERMARK (7) and MULTIPLE (8) read as DEGENERATE (the mapper must not use them).
_CONFIG_TO_COLMAP = {TwoViewConfiguration.DEGENERATE: 1, TwoViewConfiguration.CALIBRATED: 2,
                     TwoViewConfiguration.UNCALIBRATED: 3, TwoViewConfiguration.PLANAR: 4,
                     TwoViewConfiguration.PANORAMIC: 5}
_CONFIG_FROM_COLMAP = {**{v: k for k, v in _CONFIG_TO_COLMAP.items()}, 6: TwoViewConfiguration.PLANAR}

_SCHEMA = """
CREATE TABLE IF NOT EXISTS rigs (rig_id INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL,
    ref_sensor_id INTEGER NOT NULL, ref_sensor_type INTEGER NOT NULL);
CREATE UNIQUE INDEX IF NOT EXISTS rig_ref_sensor_assignment ON rigs(ref_sensor_id, ref_sensor_type);
CREATE TABLE IF NOT EXISTS rig_sensors (rig_id INTEGER NOT NULL, sensor_id INTEGER NOT NULL,
    sensor_type INTEGER NOT NULL, sensor_from_rig BLOB,
    FOREIGN KEY(rig_id) REFERENCES rigs(rig_id) ON DELETE CASCADE);
CREATE UNIQUE INDEX IF NOT EXISTS rig_sensor_assignment ON rig_sensors(sensor_id, sensor_type);
CREATE TABLE IF NOT EXISTS cameras (camera_id INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL, model INTEGER NOT NULL,
    width INTEGER NOT NULL, height INTEGER NOT NULL, params BLOB, prior_focal_length INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS frames (frame_id INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL, rig_id INTEGER NOT NULL,
    FOREIGN KEY(rig_id) REFERENCES rigs(rig_id) ON DELETE CASCADE);
CREATE TABLE IF NOT EXISTS frame_data (frame_id INTEGER NOT NULL, data_id INTEGER NOT NULL,
    sensor_id INTEGER NOT NULL, sensor_type INTEGER NOT NULL,
    FOREIGN KEY(frame_id) REFERENCES frames(frame_id) ON DELETE CASCADE);
CREATE UNIQUE INDEX IF NOT EXISTS frame_sensor_assignment ON frame_data(data_id, sensor_type);
CREATE TABLE IF NOT EXISTS images (image_id INTEGER PRIMARY KEY AUTOINCREMENT NOT NULL, name TEXT NOT NULL UNIQUE,
    camera_id INTEGER NOT NULL,
    CONSTRAINT image_id_check CHECK(image_id >= 0 and image_id < 2147483647),
    FOREIGN KEY(camera_id) REFERENCES cameras(camera_id));
CREATE UNIQUE INDEX IF NOT EXISTS index_name ON images(name);
CREATE TABLE IF NOT EXISTS pose_priors (pose_prior_id INTEGER PRIMARY KEY NOT NULL, corr_data_id INTEGER NOT NULL,
    corr_sensor_id INTEGER NOT NULL, corr_sensor_type INTEGER NOT NULL, position BLOB, position_covariance BLOB,
    gravity BLOB, coordinate_system INTEGER NOT NULL);
CREATE UNIQUE INDEX IF NOT EXISTS pose_prior_data_assignment
    ON pose_priors(corr_data_id, corr_sensor_id, corr_sensor_type);
CREATE TABLE IF NOT EXISTS keypoints (image_id INTEGER PRIMARY KEY NOT NULL, rows INTEGER NOT NULL,
    cols INTEGER NOT NULL, data BLOB, FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);
CREATE TABLE IF NOT EXISTS descriptors (image_id INTEGER PRIMARY KEY NOT NULL, type INTEGER NOT NULL,
    rows INTEGER NOT NULL, cols INTEGER NOT NULL, data BLOB,
    FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);
CREATE TABLE IF NOT EXISTS matches (pair_id INTEGER PRIMARY KEY NOT NULL, rows INTEGER NOT NULL,
    cols INTEGER NOT NULL, data BLOB);
CREATE TABLE IF NOT EXISTS two_view_geometries (pair_id INTEGER PRIMARY KEY NOT NULL, rows INTEGER NOT NULL,
    cols INTEGER NOT NULL, data BLOB, config INTEGER NOT NULL, F BLOB, E BLOB, H BLOB, qvec BLOB, tvec BLOB,
    camera1 BLOB, camera2 BLOB);
CREATE TABLE IF NOT EXISTS raybundle_two_view (pair_id INTEGER PRIMARY KEY NOT NULL, tri_angle REAL);
"""

_SHIFT = np.array([[1.0, 0.0, PIXEL_SHIFT], [0.0, 1.0, PIXEL_SHIFT], [0.0, 0.0, 1.0]])  # colmap px <- our px
_UNSHIFT = np.linalg.inv(_SHIFT)


def pair_id_of(image_id1: int, image_id2: int) -> int:
    """COLMAP's pair id of two image ids (either order). Raises ValueError for equal or out-of-range ids."""
    a, b = int(image_id1), int(image_id2)
    if a == b or not (0 <= a < MAX_IMAGE_ID and 0 <= b < MAX_IMAGE_ID):
        raise ValueError(f"image ids ({a}, {b}) must differ and lie in [0, {MAX_IMAGE_ID})")
    return min(a, b) * MAX_IMAGE_ID + max(a, b)


def image_ids_of_pair(pair_id: int) -> tuple[int, int]:
    """The two image ids (smaller first) of a pair id."""
    return int(pair_id) // MAX_IMAGE_ID, int(pair_id) % MAX_IMAGE_ID


@dataclass(frozen=True)
class DatabaseImage:
    """One row of ``images``: image_id, name (relative to the image folder), camera_id."""

    image_id: int
    name: str
    camera_id: int


@dataclass(eq=False)
class StoredTwoViewGeometry:
    """One row of ``two_view_geometries``, in our conventions, for the pair (image_id1 < image_id2).

    matches (K, 2) int64: inlier keypoint indices (image1, image2). configuration: ``TwoViewConfiguration``.
    F, H (3, 3) in our pixels, E (3, 3), or None where not stored. cam2_from_cam1: ``Rigid3`` or None.
    tri_angle_deg: the median triangulation angle raybundle stored with the pair, NaN when none.
    """

    image_id1: int
    image_id2: int
    matches: np.ndarray
    configuration: TwoViewConfiguration
    F: np.ndarray | None = None
    E: np.ndarray | None = None
    H: np.ndarray | None = None
    cam2_from_cam1: Rigid3 | None = None
    tri_angle_deg: float = float("nan")


def _blob(array: np.ndarray, dtype) -> bytes:
    return np.ascontiguousarray(array, dtype=dtype).tobytes()


def _matrix(blob: bytes | None) -> np.ndarray | None:
    if blob is None or len(blob) != 72:
        return None
    return np.frombuffer(blob, np.float64).reshape(3, 3).copy()


class MatchDatabase:
    """A COLMAP ``database.db`` opened for reading and writing (created with COLMAP's tables when missing).

    Use as a context manager, or call ``close()``. Every ``write_*`` outside ``transaction()`` commits at once;
    inside, at the end of the block (or not at all when the block raises). Raises InputError naming the file when
    it is not a SQLite database or lacks COLMAP's tables.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = os.fspath(path)
        self._depth = 0
        try:
            self._db = sqlite3.connect(self.path, isolation_level=None)  # transactions are explicit, below
            self._db.executescript(_SCHEMA)
        except sqlite3.DatabaseError as exc:
            raise InputError(self.path, f"is not a COLMAP database ({exc})") from None

    # -- life cycle ------------------------------------------------------------------------------------------

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> MatchDatabase:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def begin(self) -> None:
        """Start a transaction that lasts until ``commit()`` (for writes that are not one block of code)."""
        self._db.execute("BEGIN")

    def commit(self) -> None:
        self._db.execute("COMMIT")

    @contextlib.contextmanager
    def transaction(self) -> Iterator[None]:
        """Group writes: all are committed at the end of the outermost block, or rolled back when it raises."""
        if self._depth == 0:
            self._db.execute("BEGIN")
        self._depth += 1
        try:
            yield
        except BaseException:
            self._depth -= 1
            if self._depth == 0:
                self._db.execute("ROLLBACK")
            raise
        self._depth -= 1
        if self._depth == 0:
            self._db.execute("COMMIT")

    # -- cameras and images ----------------------------------------------------------------------------------

    def add_camera(self, camera: Camera, prior_focal_length: bool = False) -> int:
        """Store a camera (principal point moved to COLMAP's pixels) and its rig; its new camera_id. Raises
        ValueError for a model COLMAP does not have."""
        model = CAMERA_MODELS[camera.model]
        if model.colmap_id < 0:
            raise ValueError(f"camera model {camera.model} has no COLMAP id")
        params = camera.params + PIXEL_SHIFT * np.array([n in ("cx", "cy") for n in model.param_names], float)
        with self.transaction():
            cur = self._db.execute("INSERT INTO cameras (model, width, height, params, prior_focal_length) "
                                   "VALUES (?, ?, ?, ?, ?)", (model.colmap_id, int(camera.width),
                                                              int(camera.height), _blob(params, np.float64),
                                                              int(bool(prior_focal_length))))
            camera_id = int(cur.lastrowid)
            self._db.execute("INSERT INTO rigs (ref_sensor_id, ref_sensor_type) VALUES (?, ?)",
                             (camera_id, _SENSOR_CAMERA))
        return camera_id

    def read_cameras(self) -> dict[int, Camera]:
        """{camera_id: Camera} in our pixel convention. Raises InputError for a model raybundle lacks."""
        from raybundle.camera.models import camera_model_from_colmap_id

        out = {}
        for cid, model_id, w, h, params in self._db.execute(
                "SELECT camera_id, model, width, height, params FROM cameras ORDER BY camera_id"):
            try:
                model = camera_model_from_colmap_id(int(model_id))
            except (KeyError, ValueError):
                raise InputError(self.path, f"camera {cid} has COLMAP model id {model_id}, which raybundle "
                                            f"does not support") from None
            p = np.frombuffer(params, np.float64).copy()
            p -= PIXEL_SHIFT * np.array([n in ("cx", "cy") for n in model.param_names], float)
            out[int(cid)] = Camera(model.name, p, int(w), int(h))
        return out

    def add_image(self, name: str, camera_id: int) -> int:
        """Store an image of ``camera_id`` (and its frame in the camera's rig); its new image_id."""
        with self.transaction():
            cur = self._db.execute("INSERT INTO images (name, camera_id) VALUES (?, ?)", (name, int(camera_id)))
            image_id = int(cur.lastrowid)
            rig = self._db.execute("SELECT rig_id FROM rigs WHERE ref_sensor_id = ? AND ref_sensor_type = ?",
                                   (int(camera_id), _SENSOR_CAMERA)).fetchone()
            if rig is not None:
                cur = self._db.execute("INSERT INTO frames (rig_id) VALUES (?)", (rig[0],))
                self._db.execute("INSERT INTO frame_data (frame_id, data_id, sensor_id, sensor_type) "
                                 "VALUES (?, ?, ?, ?)", (cur.lastrowid, image_id, int(camera_id), _SENSOR_CAMERA))
        return image_id

    def read_images(self) -> list[DatabaseImage]:
        """Every image, by image_id."""
        return [DatabaseImage(int(i), str(n), int(c)) for i, n, c in
                self._db.execute("SELECT image_id, name, camera_id FROM images ORDER BY image_id")]

    # -- features --------------------------------------------------------------------------------------------

    def write_keypoints(self, image_id: int, keypoints: Keypoints) -> None:
        """Store positions (to COLMAP's pixels) and the affine shape of scale and orientation; replaces any."""
        c, s = np.cos(keypoints.orientation), np.sin(keypoints.orientation)
        sig = keypoints.scale
        rows = np.column_stack([keypoints.xy + PIXEL_SHIFT, sig * c, -sig * s, sig * s, sig * c])
        self._db.execute("INSERT OR REPLACE INTO keypoints (image_id, rows, cols, data) VALUES (?, ?, 6, ?)",
                         (int(image_id), len(rows), _blob(rows, np.float32)))

    def write_descriptors(self, image_id: int, descriptors: np.ndarray) -> None:
        """Store unit descriptors (N, 128) as COLMAP's uint8 SIFT descriptors; replaces any."""
        d = np.clip(np.rint(np.asarray(descriptors, np.float32) * _DESCRIPTOR_SCALE), 0, 255)
        self._db.execute("INSERT OR REPLACE INTO descriptors (image_id, type, rows, cols, data) "
                         "VALUES (?, ?, ?, 128, ?)", (int(image_id), _SIFT, len(d), _blob(d, np.uint8)))

    def read_keypoints(self, image_id: int) -> Keypoints | None:
        """The image's keypoints (descriptors from ``descriptors`` when stored, unit L2, else zeros), or None.

        Scale and orientation come from the affine shape (COLMAP's 2-, 4- and 6-column layouts); rows as stored.
        """
        row = self._db.execute("SELECT rows, cols, data FROM keypoints WHERE image_id = ?",
                               (int(image_id),)).fetchone()
        if row is None:
            return None
        n, cols, data = row
        kp = np.frombuffer(data, np.float32).reshape(n, cols).astype(np.float64) if n else np.zeros((0, cols))
        xy = kp[:, :2] - PIXEL_SHIFT
        if cols >= 6:
            scale = np.hypot(kp[:, 2], kp[:, 4])
            orientation = np.mod(np.arctan2(kp[:, 4], kp[:, 2]), 2 * np.pi)
        elif cols == 4:
            scale, orientation = kp[:, 2], np.mod(kp[:, 3], 2 * np.pi)
        else:
            scale, orientation = np.ones(n), np.zeros(n)
        desc = self.read_descriptors(image_id)
        if desc is None or len(desc) != n:
            desc = np.zeros((n, 128), np.float32)
        return Keypoints(xy, scale, orientation, desc)

    def read_descriptors(self, image_id: int) -> np.ndarray | None:
        """The image's descriptors (N, 128) float32 with unit L2 norm (zero rows stay zero), or None."""
        row = self._db.execute("SELECT rows, cols, data FROM descriptors WHERE image_id = ?",
                               (int(image_id),)).fetchone()
        if row is None:
            return None
        n, cols, data = row
        if cols != 128:
            raise InputError(self.path, f"image {image_id} has {cols}-dimensional descriptors, not SIFT's 128")
        d = np.frombuffer(data, np.uint8).reshape(n, 128).astype(np.float32)
        norms = np.linalg.norm(d, axis=1, keepdims=True)
        return np.divide(d, norms, out=np.zeros_like(d), where=norms > 0)

    def has_keypoints(self, image_id: int) -> bool:
        return self._db.execute("SELECT 1 FROM keypoints WHERE image_id = ?", (int(image_id),)).fetchone() is not None

    # -- matches and geometries ------------------------------------------------------------------------------

    def write_matches(self, image_id1: int, image_id2: int, matches: np.ndarray) -> None:
        """Store putative matches (K, 2) (keypoint in image1, keypoint in image2), under COLMAP's pair id."""
        m = _ordered(image_id1, image_id2, matches)
        self._db.execute("INSERT OR REPLACE INTO matches (pair_id, rows, cols, data) VALUES (?, ?, 2, ?)",
                         (pair_id_of(image_id1, image_id2), len(m), _blob(m, np.uint32)))

    def read_matches(self) -> dict[tuple[int, int], np.ndarray]:
        """{(image_id1, image_id2): (K, 2) int64} of every stored putative-match row, image_id1 < image_id2."""
        return {image_ids_of_pair(p): _rows(n, data) for p, n, data in
                self._db.execute("SELECT pair_id, rows, data FROM matches ORDER BY pair_id")}

    def write_two_view_geometry(self, image_id1: int, image_id2: int, matches: np.ndarray,
                                configuration: TwoViewConfiguration, F: np.ndarray | None = None,
                                E: np.ndarray | None = None, H: np.ndarray | None = None,
                                cam2_from_cam1: Rigid3 | None = None, tri_angle_deg: float | None = None) -> None:
        """Store a verified (or rejected: DEGENERATE, no matches) pair in our conventions; replaces any. F, H act on
        our pixels and are moved to COLMAP's. When image_id1 > image_id2 everything is stored the other way round."""
        if image_id1 > image_id2:
            image_id1, image_id2 = image_id2, image_id1
            matches = np.asarray(matches).reshape(-1, 2)[:, ::-1]
            F = None if F is None else F.T
            E = None if E is None else E.T
            H = None if H is None else np.linalg.inv(H)
            cam2_from_cam1 = None if cam2_from_cam1 is None else cam2_from_cam1.inverse()
        m = np.asarray(matches, np.int64).reshape(-1, 2)
        Fc = None if F is None else _UNSHIFT.T @ F @ _UNSHIFT
        Hc = None if H is None else _SHIFT @ H @ _UNSHIFT
        q = t = None
        if cam2_from_cam1 is not None:
            q = _blob(matrix_to_quaternion(cam2_from_cam1.rotation), np.float64)
            t = _blob(cam2_from_cam1.translation, np.float64)
        self._db.execute(
            "INSERT OR REPLACE INTO two_view_geometries (pair_id, rows, cols, data, config, F, E, H, qvec, tvec) "
            "VALUES (?, ?, 2, ?, ?, ?, ?, ?, ?, ?)",
            (pair_id_of(image_id1, image_id2), len(m), _blob(m, np.uint32), _CONFIG_TO_COLMAP[configuration],
             None if Fc is None else _blob(Fc, np.float64), None if E is None else _blob(E, np.float64),
             None if Hc is None else _blob(Hc, np.float64), q, t))
        if tri_angle_deg is not None and np.isfinite(tri_angle_deg):
            self._db.execute("INSERT OR REPLACE INTO raybundle_two_view (pair_id, tri_angle) VALUES (?, ?)",
                             (pair_id_of(image_id1, image_id2), float(tri_angle_deg)))

    def read_two_view_geometries(self) -> dict[tuple[int, int], StoredTwoViewGeometry]:
        """{(image_id1, image_id2): ``StoredTwoViewGeometry``} of every stored pair (rejected ones included)."""
        out = {}
        angles = dict(self._db.execute("SELECT pair_id, tri_angle FROM raybundle_two_view"))
        for p, n, data, config, F, E, H, q, t in self._db.execute(
                "SELECT pair_id, rows, data, config, F, E, H, qvec, tvec FROM two_view_geometries "
                "ORDER BY pair_id"):
            i, j = image_ids_of_pair(p)
            Fc, Hc = _matrix(F), _matrix(H)
            pose = None
            if q is not None and t is not None and len(q) == 32 and len(t) == 24:
                pose = Rigid3(quaternion_to_matrix(np.frombuffer(q, np.float64)), np.frombuffer(t, np.float64).copy())
            out[(i, j)] = StoredTwoViewGeometry(
                i, j, _rows(n, data), _CONFIG_FROM_COLMAP.get(int(config), TwoViewConfiguration.DEGENERATE),
                None if Fc is None else _SHIFT.T @ Fc @ _SHIFT, _matrix(E),
                None if Hc is None else _UNSHIFT @ Hc @ _SHIFT, pose, float(angles.get(p, float("nan"))))
        return out

    def stored_pairs(self) -> set[tuple[int, int]]:
        """The pairs (image_id1 < image_id2) whose verification is stored: a resumed run skips them."""
        return {image_ids_of_pair(p) for (p,) in self._db.execute("SELECT pair_id FROM two_view_geometries")}


def _ordered(image_id1: int, image_id2: int, matches) -> np.ndarray:
    m = np.asarray(matches, np.int64).reshape(-1, 2)
    return m[:, ::-1] if image_id1 > image_id2 else m


def _rows(n: int, data: bytes | None) -> np.ndarray:
    if not n or data is None:
        return np.zeros((0, 2), np.int64)
    return np.frombuffer(data, np.uint32).reshape(n, 2).astype(np.int64)
