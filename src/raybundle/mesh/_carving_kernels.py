"""The hot loops of the visibility-based Delaunay mesher: walking camera-to-point rays through the tetrahedra, and
locating points in them.

A ray starts in the tetrahedron that holds its camera and leaves each tetrahedron through the face its line
crosses first (the least parameter among the faces it heads out of); it stops on reaching a tetrahedron incident
to its point, or the hull. Each face it crosses adds the soft-visibility weight of Labatut, Pons and Keriven
(2007, eq. 6), w·(1 − exp(−d² / 2σ²)) with d the distance from the crossing to the point, to the directed edge
from the tetrahedron nearer the camera to the one beyond, so that cutting near a point is cheap and cutting far
in front of it (free space) is dear. Points are located by the visibility walk (Devillers, Pion and Teillaud
2002), which scipy's ``find_simplex`` also uses but only after computing a barycentric transform per tetrahedron.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _outward_normal(vertices, simplices, cell, k):
    """The normal (not unit) of face k of a tetrahedron, pointing away from its vertex k, and a vertex of it."""
    a = simplices[cell, (k + 1) % 4]
    b = simplices[cell, (k + 2) % 4]
    c = simplices[cell, (k + 3) % 4]
    o = simplices[cell, k]
    ax, ay, az = vertices[a, 0], vertices[a, 1], vertices[a, 2]
    ux, uy, uz = vertices[b, 0] - ax, vertices[b, 1] - ay, vertices[b, 2] - az
    vx, vy, vz = vertices[c, 0] - ax, vertices[c, 1] - ay, vertices[c, 2] - az
    nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    if nx * (vertices[o, 0] - ax) + ny * (vertices[o, 1] - ay) + nz * (vertices[o, 2] - az) > 0.0:
        nx, ny, nz = -nx, -ny, -nz
    return nx, ny, nz, ax, ay, az


@nb.njit(cache=True)
def _locate(vertices, simplices, neighbors, qx, qy, qz, cell, max_steps):
    """The tetrahedron holding (qx, qy, qz), walking from ``cell``; −1 outside the hull or after max_steps."""
    for step in range(max_steps):
        moved = False
        for j in range(4):
            k = (j + step) % 4  # a rotating start keeps the walk from cycling
            nx, ny, nz, ax, ay, az = _outward_normal(vertices, simplices, cell, k)
            if nx * (qx - ax) + ny * (qy - ay) + nz * (qz - az) > 0.0:
                cell = neighbors[cell, k]
                moved = True
                break
        if not moved:
            return cell
        if cell < 0:
            return -1
    return -1


@nb.njit(cache=True)
def locate_points(vertices, simplices, neighbors, queries, max_steps):
    """(Q,) i8 the tetrahedron holding each of queries (Q, 3) f8, −1 outside the hull."""
    out = np.empty(queries.shape[0], dtype=np.int64)
    cell = 0
    for q in range(queries.shape[0]):
        found = _locate(vertices, simplices, neighbors, queries[q, 0], queries[q, 1], queries[q, 2], cell, max_steps)
        out[q] = found
        if found >= 0:
            cell = found
    return out


@nb.njit(cache=True)
def carve_rays(
    vertices, simplices, neighbors, origins, ends, start_cells, sigma, weight, behind, max_steps, capacity, behind_cells
):
    """Accumulate the visibility weights of R rays into capacity (T, 4) in place, and write into behind_cells (R,)
    the tetrahedron at distance ``behind`` past each ray's point (−1 when the ray stopped early); return the
    number of rays that stopped early (left the hull or ran out of steps).

    vertices (V, 3) f8; simplices (T, 4) i8; neighbors (T, 4) i8 (neighbour opposite each vertex, −1 on the hull);
    origins (R, 3) f8 camera centres; ends (R,) i8 the point's vertex; start_cells (R,) i8 the tetrahedron holding
    each origin; sigma, weight, behind f8; max_steps i8; capacity[t, k]: the edge from t to neighbors[t, k].
    """
    failed = 0
    inv2s2 = 1.0 / (2.0 * sigma * sigma)
    for r in range(origins.shape[0]):
        end = ends[r]
        sx, sy, sz = origins[r, 0], origins[r, 1], origins[r, 2]
        dx, dy, dz = vertices[end, 0] - sx, vertices[end, 1] - sy, vertices[end, 2] - sz
        length = np.sqrt(dx * dx + dy * dy + dz * dz)
        cell = start_cells[r]
        prev = -1
        done = False
        behind_cells[r] = -1
        for _ in range(max_steps):
            if (
                simplices[cell, 0] == end
                or simplices[cell, 1] == end
                or simplices[cell, 2] == end
                or simplices[cell, 3] == end
            ):
                done = True
                break
            best_t = np.inf
            best_k = -1
            for k in range(4):
                if prev >= 0 and neighbors[cell, k] == prev:
                    continue  # the face the ray came in through
                nx, ny, nz, ax, ay, az = _outward_normal(vertices, simplices, cell, k)
                denom = nx * dx + ny * dy + nz * dz
                if denom <= 0.0:
                    continue  # the ray does not head out through this face
                t = (nx * (ax - sx) + ny * (ay - sy) + nz * (az - sz)) / denom
                if t < best_t:
                    best_t = t
                    best_k = k
            if best_k < 0 or best_t >= 1.0:
                break  # rounding let the ray pass its point without meeting a tetrahedron incident to it
            nxt = neighbors[cell, best_k]
            dist = (1.0 - best_t) * length
            capacity[cell, best_k] += weight * (1.0 - np.exp(-dist * dist * inv2s2))
            if nxt < 0:
                break
            prev = cell
            cell = nxt
        if done:
            f = 1.0 + behind / length
            behind_cells[r] = _locate(
                vertices, simplices, neighbors, sx + f * dx, sy + f * dy, sz + f * dz, cell, max_steps
            )
        else:
            failed += 1
    return failed
