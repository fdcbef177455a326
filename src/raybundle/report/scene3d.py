"""The report's 3-D view: what it draws, as one JSON payload for the page's own WebGL renderer (``scene3d.js``).

plotly.js's 3-D scene cost a first visit 3-6 s before any point showed in software WebGL (SwiftShader, the
browser of a machine without a GPU): its 4.8 MB script compiles first, then its scene sets up a dozen WebGL
programs, and it draws each marker as the triangles of a glyph. The view here is a few hundred lines of WebGL 1
that draw each point as one ``gl.POINTS`` vertex, each frustum edge as one ``gl.LINES`` pair and the mesh as
indexed triangles, and it runs before plotly.js is parsed, so the 3-D view is up while the 2-D figures' library
still compiles.

Arrays travel as base64 blocks of little-endian float32 (positions, relative to ``origin`` so that float32 keeps
millimetres in a city-sized model), uint8 (RGB colours) and uint32 (mesh faces).
"""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np

from raybundle.camera.camera import Camera
from raybundle.geometry.rigid import Rigid3
from raybundle.report.plots import PLASMA, SCENE_BACKGROUND, frusta_segments, frustum_size, scene_up

__all__ = ["RENDERER_JS", "order_colors", "point_size", "scene_payload"]

# Vertical field of view of the page's camera, degrees.
FIELD_OF_VIEW_DEG = 45.0


def _renderer() -> str:
    return (Path(__file__).with_name("scene3d.js")).read_text(encoding="utf-8")


def _b64(values, dtype) -> str:
    return base64.b64encode(np.ascontiguousarray(values, dtype=dtype).tobytes()).decode("ascii")


def point_size(count: int) -> float:
    """Pixels per point of a cloud of ``count``: larger dots for sparser clouds, so that a few thousand points
    still read as a shape."""
    return 3.0 if count < 20_000 else 2.0 if count < 100_000 else 1.5


def order_colors(count: int) -> np.ndarray:
    """(count, 3) uint8: the plasma colour scale sampled at registration order 0 … count − 1."""
    stops = np.array([s for s, _ in PLASMA])
    rgb = np.array([[int(c[k:k + 2], 16) for k in (1, 3, 5)] for _, c in PLASMA], dtype=np.float64)
    where = np.linspace(0.0, 1.0, count) if count > 1 else np.zeros(count)
    return np.round(np.column_stack([np.interp(where, stops, rgb[:, k]) for k in range(3)])).astype(np.uint8)


def _shuffled(arrays: list[np.ndarray | None]) -> list[np.ndarray | None]:
    """The arrays (each (N, ...)) in one seeded random order, so that any prefix of the cloud is a uniform
    sample: the page draws a prefix first."""
    order = np.random.default_rng(0).permutation(len(arrays[0]))
    return [None if a is None else a[order] for a in arrays]


def _cloud(key: str, label: str, xyz: np.ndarray, colors: np.ndarray | None, default: list[int], origin: np.ndarray,
           first: int) -> dict:
    xyz, colors = _shuffled([xyz, colors])
    return {"id": key, "label": label, "count": len(xyz), "first": int(min(first, len(xyz))),
            "positions": _b64(xyz - origin, "<f4"), "colors": None if colors is None else _b64(colors, "u1"),
            "color": default, "size": point_size(len(xyz))}


def scene_payload(points: np.ndarray, colors: np.ndarray | None, cameras: list[Camera], poses: list[Rigid3],
                  names: list[str], dense: tuple[np.ndarray, np.ndarray | None] | None = None, mesh=None,
                  first: int = 10_000) -> dict:
    """What the 3-D view draws: camera frusta coloured by registration order (cameras, poses and names in that
    order), the sparse points (N, 3) in their colours (N, 3) uint8 (or grey), and the dense cloud (M, 3) and mesh
    when given (already subsampled by the caller). ``first``: points of the two clouds together that the first
    frame draws, shared in proportion to their sizes (a uniform sample of each); the next frame draws them all.

    Returns a JSON-ready dict: origin (3,) and the positions relative to it, radius (the robust half-extent of
    the points and cameras), view {eye: unit vector from the target to the eye, up: the photographs' up,
    fov_deg}, background, clouds [{id, label, count, first, positions, colors, color, size}], mesh {label, count,
    positions, faces, colors} or None, cameras {label, count, names, segments (two vertices an edge),
    segment_colors, centres, centre_colors, scale (the colour bar's stops)} or None.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    centers = np.array([p.inverse().translation for p in poses]) if poses else np.zeros((0, 3))
    parts = [a for a in (points, centers, None if dense is None else np.asarray(dense[0]).reshape(-1, 3),
                         None if mesh is None else np.asarray(mesh.vertices)) if a is not None and len(a)]
    everything = np.vstack(parts) if parts else np.zeros((1, 3))
    origin = np.median(everything, axis=0)
    spread = np.percentile(everything, 98, axis=0) - np.percentile(everything, 2, axis=0)
    radius = float(max(0.5 * np.linalg.norm(spread), np.max(np.linalg.norm(centers - origin, axis=1))
                       if len(centers) else 0.0, 1e-9))
    up = scene_up(poses)
    # Look from behind the mean camera, raised a little: the scene as the photographs saw it.
    out = centers.mean(axis=0) - origin if len(centers) else np.array([1.0, -1.0, 0.5])
    if np.linalg.norm(out) < 1e-9 * radius and len(centers):  # a ring around the scene: from its first camera
        out = centers[0] - origin
    out = out / max(np.linalg.norm(out), 1e-12)
    eye = out + 0.5 * up
    eye = eye / np.linalg.norm(eye)
    clouds_total = len(points) + (len(dense[0]) if dense is not None else 0)

    def share(n: int) -> int:
        return n if clouds_total <= first else max(1, first * n // clouds_total)

    clouds = []
    if dense is not None and len(dense[0]):
        dpts = np.asarray(dense[0], dtype=np.float64)
        clouds.append(_cloud("dense", f"dense cloud ({len(dpts):,} shown)", dpts, dense[1], [159, 179, 200],
                             origin, share(len(dpts))))
    if len(points):
        clouds.append(_cloud("sparse", f"sparse points ({len(points):,} shown)", points, colors, [208, 208, 208],
                             origin, share(len(points))))
    payload = {"origin": origin.tolist(), "radius": radius, "background": SCENE_BACKGROUND,
               "view": {"eye": eye.tolist(), "up": up.tolist(), "fov_deg": FIELD_OF_VIEW_DEG},
               "clouds": clouds, "mesh": None, "cameras": None}
    if mesh is not None and len(mesh.faces):
        payload["mesh"] = {"label": f"mesh ({len(mesh.faces):,} triangles)", "count": len(mesh.faces),
                           "positions": _b64(np.asarray(mesh.vertices) - origin, "<f4"),
                           "faces": _b64(mesh.faces, "<u4"),
                           "colors": None if mesh.colors is None else _b64(mesh.colors, "u1")}
    if poses:
        size = frustum_size(points if len(points) else centers, centers)
        rows, owner = frusta_segments(cameras, poses, size)
        keep = ~np.isnan(rows[:, 0])  # the plotly-style gaps between segments: here every pair is a segment
        palette = order_colors(len(poses))
        payload["cameras"] = {
            "label": "cameras (colour: registration order)", "count": len(poses),
            "names": [f"#{k + 1} {name}" for k, name in enumerate(names)],
            "segments": _b64(rows[keep] - origin, "<f4"), "segment_colors": _b64(palette[owner[keep]], "u1"),
            "centres": _b64(centers - origin, "<f4"), "centre_colors": _b64(palette, "u1"),
            "scale": [c for _, c in PLASMA]}
    return payload


RENDERER_JS = _renderer()
