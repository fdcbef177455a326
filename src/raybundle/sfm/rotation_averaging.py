"""Rotation averaging: the cameras' rotations from the relative rotations of the verified image pairs.

Start from a maximum spanning tree of the view graph (edges weighted by their inlier counts: the best-supported
pairs are chained first), then refine all rotations together by iteratively reweighted least squares on the Lie
algebra (Chatterjee & Govindu, "Efficient and Robust Large-Scale Rotation Averaging", ICCV 2013, and "Robust
Relative Rotation Averaging", TPAMI 2018): with the world-frame update R_i ← R_i·exp([ω_i]×), every edge
R_j ≈ R_ji·R_i gives the linear equation ω_j − ω_i = log(R_jᵀ·R_ji·R_i), one sparse graph-Laplacian system with
three right-hand sides per iteration. A few L1 iterations (weights 1/|r|) pull away from outlier edges first,
then Geman–McClure weights σ⁴/(r² + σ²)² finish; edges that still disagree by more than ``max_edge_error_deg``
are outliers.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree

from raybundle._validation import as_array, check_indices
from raybundle.geometry.rotation import matrix_to_rotvec, rotvec_to_matrix

# Conjugate gradients on the IRLS system: a relative residual of 1e-6 moves the rotations by far less than the
# outer tolerance; the cap only guards against a stall.
_CG_TOLERANCE = 1e-6
_CG_MAX_ITERATIONS = 5000

__all__ = ["RotationAveragingOptions", "RotationAveragingResult", "average_rotations"]


@dataclass(frozen=True)
class RotationAveragingOptions:
    """How ``average_rotations`` runs.

    l1_iterations: IRLS iterations with L1 weights after the spanning-tree start (5).
    max_iterations: Geman–McClure IRLS iterations at most (30).
    gm_sigma_deg: the Geman–McClure scale σ (5°, Chatterjee & Govindu's).
    tolerance_deg: stop when no rotation moves by more than this in an iteration (1e-4°).
    max_edge_error_deg: edges whose relative rotation disagrees with the result by more than this are
        outliers (5°).
    triangle_error_deg: a triangle of edges whose rotations compose to within this of the identity is
        consistent; the spanning tree prefers edges of a consistent triangle (10°).
    """

    l1_iterations: int = 5
    max_iterations: int = 30
    gm_sigma_deg: float = 5.0
    tolerance_deg: float = 1e-4
    max_edge_error_deg: float = 5.0
    triangle_error_deg: float = 10.0

    def check(self) -> None:
        """Raise ValueError naming the first bad option."""
        for name in ("l1_iterations", "max_iterations"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
                raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
        for name in ("gm_sigma_deg", "tolerance_deg", "max_edge_error_deg", "triangle_error_deg"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")


@dataclass
class RotationAveragingResult:
    """What ``average_rotations`` found.

    rotations (N, 3, 3): each image's cam_from_world rotation (identity where not ``estimated``); the gauge puts
    the spanning tree's root (``root``) at the identity. estimated (N,) bool: the images of the largest connected
    component of the view graph, which alone are solved. edge_errors_deg (E,): each edge's disagreement with the
    result (NaN outside the component). inliers (E,) bool: edges within ``max_edge_error_deg``. iterations: IRLS
    iterations run; seconds: wall time.
    """

    rotations: np.ndarray
    estimated: np.ndarray
    root: int
    edge_errors_deg: np.ndarray
    inliers: np.ndarray
    iterations: int
    seconds: float
    history_deg: list[float] = field(default_factory=list)  # the largest rotation update of each iteration

    def brief_report(self) -> str:
        err = self.edge_errors_deg[np.isfinite(self.edge_errors_deg)]
        median = float(np.median(err)) if err.size else float("nan")
        return (f"rotation averaging: {int(self.estimated.sum())} images, {int(self.inliers.sum())} of "
                f"{self.inliers.size} edges inliers, median edge error {median:.3f}°, {self.iterations} "
                f"iterations, {self.seconds:.2f} s")


def average_rotations(num_images: int, edges: np.ndarray, relative_rotations: np.ndarray,
                      weights: np.ndarray | None = None,
                      options: RotationAveragingOptions | None = None) -> RotationAveragingResult:
    """Global rotations from relative ones.

    edges (E, 2) int: image pairs (i, j), i ≠ j; relative_rotations (E, 3, 3): cam_j_from_cam_i rotations
    (R_ji with R_j ≈ R_ji·R_i); weights (E,) > 0: the support of each edge (inlier counts; None: all 1), which
    orders the spanning tree and scales the least squares. Raises ValueError for bad shapes or indices.
    """
    options = options or RotationAveragingOptions()
    options.check()
    start = time.perf_counter()
    edges = as_array("edges", edges, (None, 2), dtype=np.int64)
    num_edges = edges.shape[0]
    rel = as_array("relative_rotations", relative_rotations, (num_edges, 3, 3))
    w_edge = np.ones(num_edges) if weights is None else as_array("weights", weights, (num_edges,))
    if np.any(w_edge <= 0):
        raise ValueError("weights must be positive")
    check_indices("edges", edges.ravel(), num_images)
    if np.any(edges[:, 0] == edges[:, 1]):
        raise ValueError("edges must join two different images")
    rotations = np.tile(np.eye(3), (num_images, 1, 1))
    errors = np.full(num_edges, np.nan)
    if num_edges == 0:
        return RotationAveragingResult(rotations, np.zeros(num_images, bool), 0, errors, np.zeros(0, bool), 0,
                                       time.perf_counter() - start)
    # Maximum spanning tree: the MST of 1/(1 + w) orders edges like −w (an MST depends on the order only). Edges
    # that close no consistent triangle come last, so that an outlier edge enters the tree only when the graph
    # needs it: a wrong edge in the tree rotates a whole subtree, far beyond what the IRLS can pull back.
    consistent = _triangle_consistency(num_images, edges, rel, math.radians(options.triangle_error_deg))
    graph = sp.coo_matrix((1.0 / (1.0 + w_edge) + np.where(consistent, 0.0, 2.0), (edges[:, 0], edges[:, 1])),
                          shape=(num_images, num_images))
    graph = graph.tocsr()  # duplicate edges are summed; callers pass each pair once
    _, labels = connected_components(graph, directed=False)
    largest = np.bincount(labels).argmax()
    estimated = labels == largest
    root = int(np.flatnonzero(estimated)[np.argmax(np.bincount(edges.ravel(), minlength=num_images)[estimated])])
    tree = minimum_spanning_tree(graph)
    tree = tree + tree.T
    order, parent = breadth_first_order(tree, root, directed=False, return_predecessors=True)
    # Relative rotation of each (parent → child) tree edge, either way round.
    lookup = {(int(i), int(j)): k for k, (i, j) in enumerate(edges.tolist())}
    for child in order[1:].tolist():
        p = int(parent[child])
        k = lookup.get((p, child))
        rel_pc = rel[k] if k is not None else rel[lookup[(child, p)]].T  # R_child_from_parent
        rotations[child] = rel_pc @ rotations[p]

    inside = estimated[edges[:, 0]] & estimated[edges[:, 1]]
    e_in = edges[inside]
    rel_in = rel[inside]
    w_in = w_edge[inside]
    nodes = np.flatnonzero(estimated)
    column = np.full(num_images, -1, dtype=np.int64)
    others = nodes[nodes != root]
    column[others] = np.arange(others.size)
    # Incidence matrix A (E, N − 1): +1 at j, −1 at i; the root's column is dropped (the gauge).
    rows = np.repeat(np.arange(e_in.shape[0]), 2)
    cols = np.column_stack([column[e_in[:, 1]], column[e_in[:, 0]]]).ravel()
    vals = np.tile([1.0, -1.0], e_in.shape[0])
    keep = cols >= 0
    A = sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(e_in.shape[0], others.size))
    sigma = math.radians(options.gm_sigma_deg)
    history: list[float] = []
    iterations = 0
    total = options.l1_iterations + options.max_iterations
    for it in range(total):
        r = _edge_residuals(rotations, e_in, rel_in)
        norm = np.linalg.norm(r, axis=1)
        if it < options.l1_iterations:
            irls = 1.0 / np.maximum(norm, 1e-6)
        else:
            irls = sigma**4 / (norm**2 + sigma**2) ** 2
        w = w_in * irls
        omega = np.zeros((num_images, 3))
        omega[others] = _solve_laplacian(A, w, r)
        rotations[nodes] = rotations[nodes] @ rotvec_to_matrix(omega[nodes])
        iterations = it + 1
        moved = math.degrees(float(np.max(np.linalg.norm(omega, axis=1), initial=0.0)))
        history.append(moved)
        if it >= options.l1_iterations and moved < options.tolerance_deg:
            break
    errors[inside] = np.degrees(np.linalg.norm(_edge_residuals(rotations, e_in, rel_in), axis=1))
    inliers = np.nan_to_num(errors, nan=np.inf) <= options.max_edge_error_deg
    return RotationAveragingResult(rotations, estimated, root, errors, inliers, iterations,
                                   time.perf_counter() - start, history)


def _triangle_consistency(num_images: int, edges: np.ndarray, rel: np.ndarray, max_error: float) -> np.ndarray:
    """(E,) bool: the edge closes at least one triangle whose three relative rotations compose to within
    ``max_error`` (radians) of the identity (Zach, Klopschitz & Pollefeys, "Disambiguating Visual Relations
    Using Loop Constraints", CVPR 2010, in its simplest form)."""
    num_edges = edges.shape[0]
    lo, hi = np.minimum(edges[:, 0], edges[:, 1]), np.maximum(edges[:, 0], edges[:, 1])
    # rel_lo_hi[e]: R_hi_from_lo, whichever way round the edge was given.
    flipped = edges[:, 0] > edges[:, 1]
    rel_lo_hi = np.where(flipped[:, None, None], np.swapaxes(rel, 1, 2), rel)
    # One edge per unordered pair (the first given) in the adjacency that finds the triangles.
    _, first = np.unique(lo * num_images + hi, return_index=True)
    adjacency = sp.csr_matrix((first + 1.0, (lo[first], hi[first])), shape=(num_images, num_images))
    adjacency.sort_indices()
    indptr, indices, data = adjacency.indptr, adjacency.indices, adjacency.data.astype(np.int64) - 1
    tri_ab, tri_bc, tri_ac = [], [], []
    for e in first.tolist():  # triangles a < b < c, found from their edge (a, b)
        a, b = int(lo[e]), int(hi[e])
        na, nb = indices[indptr[a]:indptr[a + 1]], indices[indptr[b]:indptr[b + 1]]
        common, ia, ib = np.intersect1d(na, nb, assume_unique=True, return_indices=True)
        if common.size:
            tri_ab.append(np.full(common.size, e))
            tri_ac.append(data[indptr[a] + ia])
            tri_bc.append(data[indptr[b] + ib])
    consistent = np.zeros(num_edges, dtype=bool)
    if not tri_ab:
        return consistent
    ab, bc, ac = np.concatenate(tri_ab), np.concatenate(tri_bc), np.concatenate(tri_ac)
    # R_c_from_a against R_c_from_b·R_b_from_a.
    loop = np.swapaxes(rel_lo_hi[ac], 1, 2) @ rel_lo_hi[bc] @ rel_lo_hi[ab]
    good = np.linalg.norm(matrix_to_rotvec(loop), axis=1) <= max_error
    for part in (ab, bc, ac):
        consistent[part[good]] = True
    return consistent


def _edge_residuals(rotations: np.ndarray, edges: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """(E, 3) log(R_jᵀ·R_ji·R_i): what ω_j − ω_i must be for each edge to agree."""
    Ri, Rj = rotations[edges[:, 0]], rotations[edges[:, 1]]
    return matrix_to_rotvec(np.swapaxes(Rj, 1, 2) @ rel @ Ri)


def _solve_laplacian(A: sp.csr_matrix, w: np.ndarray, r: np.ndarray) -> np.ndarray:
    """(N − 1, 3) least-squares solution of A·ω = r with edge weights w, by Jacobi-preconditioned conjugate
    gradients on AᵀWA (a weighted graph Laplacian less the root), the three columns at once. A sparse
    factorisation fills in on view graphs with long-range edges (SuperLU: 0.2 s per solve at 1,000 images)."""
    normal = (A.T @ sp.diags(w) @ A).tocsr()
    diag = normal.diagonal()
    # A tiny Tikhonov term keeps the system definite when IRLS all but removes an image's edges.
    ridge = 1e-12 * max(float(diag.max(initial=0.0)), 1.0)
    inv_diag = (1.0 / (diag + ridge))[:, None]
    b = A.T @ (w[:, None] * r)
    x = np.zeros_like(b)
    res = b.copy()
    z = inv_diag * res
    p = z.copy()
    rz = np.sum(res * z, axis=0)
    stop = _CG_TOLERANCE * np.linalg.norm(b, axis=0)
    for _ in range(_CG_MAX_ITERATIONS):
        if np.all(np.linalg.norm(res, axis=0) <= stop):
            break
        q = normal @ p + ridge * p
        alpha = rz / np.maximum(np.sum(p * q, axis=0), 1e-300)
        x += alpha * p
        res -= alpha * q
        z = inv_diag * res
        rz_new = np.sum(res * z, axis=0)
        p = z + (rz_new / np.maximum(rz, 1e-300)) * p
        rz = rz_new
    return x
