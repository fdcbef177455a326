"""Input checks shared by the meshers: a cloud they can work with, or a clear error before Qhull or Open3D sees
it."""

from __future__ import annotations

import numpy as np

from raybundle._validation import as_array
from raybundle.errors import DegenerateConfigurationError


def check_cloud(points, colors=None) -> tuple[np.ndarray, np.ndarray | None]:
    """points (N, 3) float64 and colors (N, 3) uint8 or None, checked: ValueError for an empty cloud or bad shapes,
    DegenerateConfigurationError for fewer than 4 distinct points or points that all lie in one plane."""
    x = as_array("points", points, (None, 3))
    if len(x) == 0:
        raise ValueError("the point cloud is empty: there is no surface to reconstruct")
    c = None
    if colors is not None:
        c = np.asarray(colors)
        if c.shape != x.shape:
            raise ValueError(f"colors must have shape {x.shape}, got {c.shape}")
        c = np.clip(c, 0, 255).astype(np.uint8)
    check_spread(x)
    return x, c


def check_spread(x: np.ndarray) -> None:
    """DegenerateConfigurationError unless x (N, 3) holds 4 or more distinct points spanning three dimensions."""
    distinct = len(np.unique(x, axis=0)) if len(x) < 1000 else len(x)  # the SVD below catches a large cloud
    if distinct < 4:
        raise DegenerateConfigurationError(
            f"the cloud has {distinct} distinct point(s); a surface needs at least 4 that do not lie in one plane"
        )
    s = np.linalg.svd(x - x.mean(axis=0), compute_uv=False)
    if s[0] == 0:
        raise DegenerateConfigurationError(f"all {len(x)} points coincide: they bound no volume")
    if s[2] <= 1e-9 * s[0]:
        what = "on one line" if s[1] <= 1e-9 * s[0] else "in one plane"
        raise DegenerateConfigurationError(
            f"all {len(x)} points lie {what}: they bound no volume, so there is no closed surface to reconstruct"
        )
