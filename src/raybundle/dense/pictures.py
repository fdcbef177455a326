"""Pictures of depth maps: each image beside its colour-mapped depth, and one overview of them all."""

from __future__ import annotations

import os

import numpy as np

__all__ = ["depth_picture", "write_overview", "write_picture"]


def depth_picture(rgb: np.ndarray, depth: np.ndarray, depth_range: tuple[float, float] | None = None) -> np.ndarray:
    """(H, 2W, 3) uint8 RGB: the image (H, W, 3) and its depth (H, W) colour-mapped (turbo, near = red; black
    where there is none) over ``depth_range`` (default: the 2nd to 98th percentile of the valid depths)."""
    import cv2

    valid = depth > 0
    if depth_range is None:
        lo, hi = np.percentile(depth[valid], [2, 98]) if valid.any() else (0.0, 1.0)
    else:
        lo, hi = depth_range
    scaled = np.clip((hi - depth) / max(hi - lo, 1e-12), 0, 1)
    coloured = cv2.applyColorMap(np.rint(scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[:, :, ::-1]
    coloured[~valid] = 0
    if rgb.shape[:2] != depth.shape:
        rgb = cv2.resize(rgb, (depth.shape[1], depth.shape[0]), interpolation=cv2.INTER_AREA)
    return np.hstack([rgb, coloured])


def write_picture(path: str | os.PathLike, picture: np.ndarray) -> None:
    """Write an RGB picture as PNG, atomically."""
    import cv2

    from raybundle.io.atomic import atomic_write

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(picture[:, :, ::-1]))
    if not ok:
        raise ValueError(f"cannot encode {path}")
    with atomic_write(path, "wb") as fh:
        fh.write(buf.tobytes())


def write_overview(path: str | os.PathLike, pictures: list[np.ndarray], width: int = 1600) -> None:
    """Tile the pictures (each shrunk to ``width`` / columns wide) in a grid of up to four columns; write PNG."""
    import cv2

    if not pictures:
        raise ValueError("no pictures to tile")
    cols = min(4, len(pictures))
    tile_w = width // cols
    tiles = [cv2.resize(p, (tile_w, max(1, round(p.shape[0] * tile_w / p.shape[1]))), interpolation=cv2.INTER_AREA)
             for p in pictures]
    tile_h = max(t.shape[0] for t in tiles)
    rows = -(-len(tiles) // cols)
    canvas = np.zeros((rows * tile_h, cols * tile_w, 3), np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, cols)
        canvas[r * tile_h:r * tile_h + t.shape[0], c * tile_w:(c + 1) * tile_w] = t
    write_picture(path, canvas)
