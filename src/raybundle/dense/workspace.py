"""The dense workspace: COLMAP's folder layout for undistorted images, their model, depth and normal maps.

```
DENSE/images/NAME                         undistorted PINHOLE images (written by ``undistort``)
DENSE/sparse/{cameras,images,points3D}.bin the model of those images
DENSE/stereo/depth_maps/NAME.{photometric,geometric}.bin
DENSE/stereo/normal_maps/NAME.{photometric,geometric}.bin
DENSE/stereo/patch-match.cfg              per image: its name, then its source images (comma separated)
DENSE/stereo/fusion.cfg                   the images fusion reads, one name a line
DENSE/fused.ply, DENSE/fused.ply.vis      the fused cloud and the images that see each point
```
COLMAP's ``patch_match_stereo`` and ``stereo_fusion`` read this layout, and raybundle reads theirs.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from raybundle.io.atomic import atomic_write

__all__ = ["KINDS", "Workspace"]

KINDS = ("photometric", "geometric")


@dataclass(frozen=True)
class Workspace:
    """Paths inside a dense workspace folder ``root``."""

    root: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", os.fspath(self.root))

    @property
    def images_dir(self) -> str:
        return os.path.join(self.root, "images")

    @property
    def sparse_dir(self) -> str:
        return os.path.join(self.root, "sparse")

    @property
    def stereo_dir(self) -> str:
        return os.path.join(self.root, "stereo")

    @property
    def fused_ply(self) -> str:
        return os.path.join(self.root, "fused.ply")

    @property
    def fused_vis(self) -> str:
        return os.path.join(self.root, "fused.ply.vis")

    @property
    def patch_match_cfg(self) -> str:
        return os.path.join(self.stereo_dir, "patch-match.cfg")

    @property
    def fusion_cfg(self) -> str:
        return os.path.join(self.stereo_dir, "fusion.cfg")

    def image_path(self, name: str) -> str:
        return os.path.join(self.images_dir, name)

    def depth_map_path(self, name: str, kind: str) -> str:
        """``stereo/depth_maps/NAME.KIND.bin`` (kind: photometric or geometric)."""
        _check_kind(kind)
        return os.path.join(self.stereo_dir, "depth_maps", f"{name}.{kind}.bin")

    def normal_map_path(self, name: str, kind: str) -> str:
        _check_kind(kind)
        return os.path.join(self.stereo_dir, "normal_maps", f"{name}.{kind}.bin")

    def make_dirs(self) -> None:
        for sub in ("images", "sparse", os.path.join("stereo", "depth_maps"), os.path.join("stereo", "normal_maps"),
                    os.path.join("stereo", "consistency_graphs")):
            os.makedirs(os.path.join(self.root, sub), exist_ok=True)

    def write_configs(self, sources: dict[str, list[str]]) -> None:
        """Write ``patch-match.cfg`` ({reference name: source names}) and ``fusion.cfg`` (the reference names)."""
        os.makedirs(self.stereo_dir, exist_ok=True)
        with atomic_write(self.patch_match_cfg) as fh:
            for name, src in sources.items():
                fh.write(f"{name}\n{', '.join(src)}\n")
        with atomic_write(self.fusion_cfg) as fh:
            fh.write("".join(f"{name}\n" for name in sources))


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
