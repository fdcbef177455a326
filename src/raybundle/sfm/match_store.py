"""The pipeline's side of the match store (``raybundle.io.database``): images and features in, stored pairs out,
verified pairs written as they come.

``MatchStore.open`` puts every image of a ``FeatureSet`` in the database (its camera, keypoints and descriptors),
or finds it there by name. An image the database already holds with other keypoints than ours (a database that
COLMAP made, say) keeps the database's keypoints and descriptors, so that its stored matches stay valid.
``stored_pairs`` gives the pairs whose verification the database holds, as ``VerifiedPair``s, so that a run
resumes where an interrupted one stopped; ``write`` stores one more pair and commits every ``batch`` pairs (an
interrupted run loses at most that many).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.features.extract import FeatureSet, ImageFeatures
from raybundle.features.verify import VerifiedPair
from raybundle.geometry.two_view import TwoViewConfiguration, TwoViewGeometry
from raybundle.io.database import MatchDatabase, StoredTwoViewGeometry

__all__ = ["MatchStore"]

log = logging.getLogger(__name__)

# Pairs per commit: a commit syncs the file (~ms); a batch bounds what an interruption loses.
_BATCH = 64
# Keypoints agree with the database's when their positions agree to this (float32 storage of pixels).
_XY_TOL = 1e-2


def _same_keypoints(ours, theirs) -> bool:
    return len(ours) == len(theirs) and (len(ours) == 0 or float(np.abs(ours.xy - theirs.xy).max()) < _XY_TOL)


def _verified_pair(i: int, j: int, stored: StoredTwoViewGeometry) -> VerifiedPair:
    n = len(stored.matches)
    config = stored.configuration if n else TwoViewConfiguration.DEGENERATE
    geometry = TwoViewGeometry(config, stored.F, stored.E, stored.H, np.ones(n, bool), stored.cam2_from_cam1, n,
                               "stored in the database", stored.tri_angle_deg)
    return VerifiedPair(i, j, stored.matches, config, n, stored.cam2_from_cam1, geometry, "stored in the database")


@dataclass(eq=False)
class MatchStore:
    """An open database and the image id of each feature-set image (index i -> image_ids[i])."""

    db: MatchDatabase
    image_ids: list[int]
    num_replaced_keypoints: int = 0
    _pending: int = field(default=0, repr=False)

    @classmethod
    def open(cls, path: str, features: FeatureSet, names: list[str], cameras: dict[int, Camera],
             camera_ids: list[int]) -> MatchStore:
        """Open (or create) the database at ``path`` and add the images named ``names`` (one per feature-set
        image) with their cameras ``cameras[camera_ids[i]]``. Replaces, in ``features``, the keypoints of images
        the database already holds with others."""
        db = MatchDatabase(path)
        known = {im.name: im for im in db.read_images()}
        db_camera: dict[int, int] = {}
        ids = []
        replaced = 0
        with db.transaction():
            for k, (name, im) in enumerate(zip(names, features.images, strict=True)):
                if name in known:
                    iid = known[name].image_id
                    stored = db.read_keypoints(iid)
                    if stored is not None and not _same_keypoints(im.keypoints, stored):
                        features.images[k] = ImageFeatures(im.path, im.width, im.height, im.focal_length_prior_px,
                                                           stored, im.from_cache)
                        replaced += 1
                    elif stored is None:
                        db.write_keypoints(iid, im.keypoints)
                        db.write_descriptors(iid, im.keypoints.descriptors)
                else:
                    cid = camera_ids[k]
                    if cid not in db_camera:
                        db_camera[cid] = db.add_camera(cameras[cid], prior_focal_length=im.focal_length_prior_px
                                                       is not None)
                    iid = db.add_image(name, db_camera[cid])
                    db.write_keypoints(iid, im.keypoints)
                    db.write_descriptors(iid, im.keypoints.descriptors)
                ids.append(iid)
        if replaced:
            log.info("%s: %d image(s) keep the database's keypoints, which differ from the extracted ones", path,
                     replaced)
        return cls(db, ids, replaced)

    def stored_pairs(self, pairs: np.ndarray) -> dict[tuple[int, int], VerifiedPair]:
        """The verifications the database holds among ``pairs`` (P, 2) image indices, by (i, j), i < j."""
        index = {iid: k for k, iid in enumerate(self.image_ids)}
        wanted = {(int(min(a, b)), int(max(a, b))) for a, b in np.asarray(pairs).reshape(-1, 2)}
        out = {}
        for (id1, id2), stored in self.db.read_two_view_geometries().items():
            if id1 not in index or id2 not in index:
                continue
            i, j = index[id1], index[id2]
            if i > j:  # the database's id order is not ours: flip the pair
                stored = StoredTwoViewGeometry(id2, id1, stored.matches[:, ::-1], stored.configuration,
                                               None if stored.F is None else stored.F.T,
                                               None if stored.E is None else stored.E.T,
                                               None if stored.H is None else np.linalg.inv(stored.H),
                                               None if stored.cam2_from_cam1 is None
                                               else stored.cam2_from_cam1.inverse(), stored.tri_angle_deg)
                i, j = j, i
            if (i, j) in wanted:
                out[(i, j)] = _verified_pair(i, j, stored)
        return out

    def write(self, result: VerifiedPair, putative: np.ndarray) -> None:
        """Store one pair's putative matches and verification (rejected pairs too, with no inliers)."""
        if self._pending == 0:
            self.db.begin()
        a, b = self.image_ids[result.image1], self.image_ids[result.image2]
        g = result.geometry
        self.db.write_matches(a, b, putative)
        self.db.write_two_view_geometry(
            a, b, result.matches, result.configuration, F=None if g is None else g.F, E=None if g is None else g.E,
            H=None if g is None else g.H, cam2_from_cam1=result.cam2_from_cam1,
            tri_angle_deg=None if g is None else g.median_triangulation_angle_deg)
        self._pending += 1
        if self._pending >= _BATCH:
            self.commit()

    def commit(self) -> None:
        if self._pending:
            self.db.commit()
            self._pending = 0

    def close(self) -> None:
        """Commit what is pending and close the database."""
        self.commit()
        self.db.close()
