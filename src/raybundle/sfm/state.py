"""What the incremental mapper knows while it grows one model: the reconstruction and its link to the tracks."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.scene.reconstruction import Reconstruction
from raybundle.scene.tracks import Tracks


@dataclass
class MapperImage:
    """One input photograph: name, camera id (a key of the cameras dict), keypoints (N, 2) pixels and their
    colours (N, 3) uint8 (None: grey)."""

    name: str
    camera_id: int
    keypoints: np.ndarray
    colors: np.ndarray | None = None


class MapperState:
    """A model under construction. Image index i of the inputs is image id i + 1 of ``rec``; track t has the 3D
    point ``track_point[t]`` (−1 while it has none). A point may hold several tracks once coincident points have
    been merged (``point_tracks``)."""

    def __init__(self, cameras: dict[int, Camera], images: list[MapperImage], tracks: Tracks) -> None:
        self.rec = Reconstruction()
        for cid, cam in cameras.items():
            self.rec.add_camera(Camera(cam.model, cam.params.copy(), cam.width, cam.height), camera_id=cid)
        for i, im in enumerate(images):
            self.rec.add_image(im.name, im.camera_id, im.keypoints, image_id=i + 1)
        self.images = images
        self.tracks = tracks
        # Every image's keypoints end to end, indexed like the tracks' global keypoints.
        self.keypoint_xy = np.concatenate([im.keypoints for im in images]) if images else np.zeros((0, 2))
        self.track_point = np.full(tracks.num_tracks, -1, dtype=np.int64)
        # Registered members a track had when its triangulation last failed (−1: never tried).
        self.tried_with = np.full(tracks.num_tracks, -1, dtype=np.int64)
        self.point_tracks: dict[int, list[int]] = {}
        # The summary of every global adjustment, in order: the report draws the convergence from them.
        self.global_adjustments: list = []
        # Camera id -> registered images when refining its intrinsics last made it implausible (see
        # MapperOptions.implausible_retry_ratio).
        self.implausible_at: dict[int, int] = {}

    def registered(self) -> list[int]:
        """Input indices of the registered images."""
        return [i - 1 for i in self.rec.registered_image_ids()]

    def is_registered(self, image: int) -> bool:
        return self.rec.images[image + 1].registered

    def color(self, image: int, keypoint: int) -> np.ndarray:
        colors = self.images[image].colors
        return np.full(3, 128, np.uint8) if colors is None else colors[keypoint]

    def add_point(self, track: int, xyz: np.ndarray, members: list[tuple[int, int]]) -> int:
        """Create the 3D point of ``track`` from input (image, keypoint) members."""
        image, keypoint = members[0]
        pid = self.rec.add_point(xyz, [(i + 1, k) for i, k in members], color=self.color(image, keypoint))
        self.track_point[track] = pid
        self.point_tracks[pid] = [track]
        return pid

    def link(self, track: int, pid: int) -> None:
        """Make ``pid`` the point of ``track`` too (the track had none)."""
        self.track_point[track] = pid
        self.point_tracks[pid].append(track)

    def merge_points(self, keep: int, gone: int) -> None:
        """Merge point ``gone`` into ``keep`` (``Reconstruction.merge_points``); its tracks follow."""
        self.rec.merge_points(keep, gone)
        tracks = self.point_tracks.pop(gone)
        self.track_point[tracks] = keep
        self.point_tracks[keep].extend(tracks)

    def forget_deleted_points(self) -> None:
        """Unlink tracks whose point the reconstruction has deleted (e.g. by losing observations)."""
        gone = [p for p in self.point_tracks if p not in self.rec.points]
        for p in gone:
            self.track_point[self.point_tracks.pop(p)] = -1
