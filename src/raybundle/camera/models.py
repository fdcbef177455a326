"""Camera models, COLMAP-compatible names and parameter order, plus BAL's (Snavely's) model.

Every model is a special case of one general projection with the eight parameters
``fx, fy, cx, cy, k1, k2, p1, p2`` (COLMAP's OPENCV model): pinhole projection, radial distortion
1 + k1·r² + k2·r⁴, tangential distortion (p1, p2), then focal lengths and principal point. A model is
therefore described by a linear map ``expand`` (8, K) from its own parameters to the general ones, so a
single kernel projects every model and its Jacobian is ``J_general @ expand``.

The BAL model (f, k1, k2) is RADIAL with the principal point at 0; the −z/y-up convention of BAL files is
converted in ``raybundle.io.bal`` and nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GENERAL_PARAMS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")


@dataclass(frozen=True)
class CameraModel:
    """A camera model: its name, COLMAP id (-1 if COLMAP lacks it) and parameter names."""

    name: str
    colmap_id: int
    param_names: tuple[str, ...]
    # For each general parameter, the model parameter it equals (None: fixed at 0).
    sources: tuple[str | None, ...]

    @property
    def num_params(self) -> int:
        return len(self.param_names)

    @property
    def expand(self) -> np.ndarray:
        """(8, K) 0/1 matrix: general parameters = expand @ model parameters."""
        m = np.zeros((8, self.num_params))
        for g, src in enumerate(self.sources):
            if src is not None:
                m[g, self.param_names.index(src)] = 1.0
        return m

    def focal_indices(self) -> list[int]:
        return [i for i, n in enumerate(self.param_names) if n in ("f", "fx", "fy")]


def _model(name, colmap_id, params, sources) -> CameraModel:
    return CameraModel(name, colmap_id, tuple(params), tuple(sources))


CAMERA_MODELS: dict[str, CameraModel] = {
    m.name: m
    for m in (
        _model("SIMPLE_PINHOLE", 0, ["f", "cx", "cy"], ["f", "f", "cx", "cy", None, None, None, None]),
        _model("PINHOLE", 1, ["fx", "fy", "cx", "cy"], ["fx", "fy", "cx", "cy", None, None, None, None]),
        _model("SIMPLE_RADIAL", 2, ["f", "cx", "cy", "k"], ["f", "f", "cx", "cy", "k", None, None, None]),
        _model("RADIAL", 3, ["f", "cx", "cy", "k1", "k2"], ["f", "f", "cx", "cy", "k1", "k2", None, None]),
        _model("OPENCV", 4, list(GENERAL_PARAMS), list(GENERAL_PARAMS)),
        _model("BAL", -1, ["f", "k1", "k2"], ["f", "f", None, None, "k1", "k2", None, None]),
    )
}


def get_camera_model(name: str) -> CameraModel:
    """Look a model up by name; raise ValueError listing the known ones."""
    try:
        return CAMERA_MODELS[name]
    except KeyError:
        raise ValueError(f"unknown camera model {name!r}; known: {', '.join(CAMERA_MODELS)}") from None


def camera_model_from_colmap_id(colmap_id: int) -> CameraModel:
    """The model with this COLMAP id; ValueError for ids raybundle lacks (−1 is COLMAP's invalid id)."""
    for m in CAMERA_MODELS.values():
        if colmap_id >= 0 and m.colmap_id == colmap_id:
            return m
    raise ValueError(f"COLMAP camera model id {colmap_id} is not supported")
