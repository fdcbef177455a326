"""The block-sparse supernodal Cholesky against dense numpy solves, on random SPD patterns and raybundle's own S."""

from __future__ import annotations

import numpy as np
import pytest

from raybundle.optim.config import BundleConfig
from raybundle.optim.evaluate import BundleEvaluator
from raybundle.optim.linear.cholesky import ORDERINGS, BlockCholesky, BlockCholeskyOptions, _kernels
from raybundle.optim.linear.dense_schur import DenseSchur
from raybundle.optim.linear.schur import assemble
from raybundle.optim.linear.sparse_schur import SparseSchur
from raybundle.optim.minimizer import Linearized
from raybundle.optim.options import SolverOptions
from raybundle.robust.loss import Loss
from raybundle.synthetic.bundle import make_problem


def random_pattern(num_blocks, density, rng, sizes=(1, 3, 6, 9)):
    """An upper block pattern (row_ptr, col) with the diagonal first in each row, and block sizes."""
    bsize = rng.choice(sizes, size=num_blocks).astype(np.int64)
    rows, cols = [], []
    for a in range(num_blocks):
        others = np.flatnonzero(rng.random(num_blocks - a - 1) < density) + a + 1
        cols.extend([a, *others.tolist()])
        rows.extend([a] * (1 + others.size))
    row_ptr = np.zeros(num_blocks + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=num_blocks), out=row_ptr[1:])
    return row_ptr, np.array(cols, dtype=np.int64), bsize


def random_values(row_ptr, col, bsize, rng, margin=1.0):
    """Block storage of a symmetric, strictly diagonally dominant (so SPD) S, and S densely (n, n)."""
    num_blocks = bsize.shape[0]
    boff = np.concatenate([[0], np.cumsum(bsize)[:-1]])
    n = int(bsize.sum())
    full = np.zeros((n, n))
    for a in range(num_blocks):
        for t in range(row_ptr[a], row_ptr[a + 1]):
            b = col[t]
            block = rng.standard_normal((bsize[a], bsize[b]))
            full[boff[a]:boff[a] + bsize[a], boff[b]:boff[b] + bsize[b]] = block
    full = np.triu(full) + np.triu(full, 1).T
    full[np.diag_indices(n)] = np.abs(full).sum(axis=1) + margin
    data = np.concatenate([
        full[boff[a]:boff[a] + bsize[a], boff[b]:boff[b] + bsize[b]].ravel()
        for a in range(num_blocks) for b in col[row_ptr[a]:row_ptr[a + 1]]
    ])
    return data, full


def relative_residual(full, x, rhs):
    return np.linalg.norm(full @ x - rhs) / np.linalg.norm(rhs)


@pytest.fixture(scope="module")
def bundle_system():
    ev = BundleEvaluator(make_problem(num_cameras=30, num_points=3000, seed=0).problem, BundleConfig(), Loss())
    lin = ev.linearize(ev.initial_state())
    lz = Linearized(ev, lin, SolverOptions())
    system = assemble(ev.structure, lin.jc, lin.jp, lin.r, 1e-3 * lz.damping_cameras, 1e-3 * lz.damping_points)
    return ev.structure, system


@pytest.mark.parametrize("seed", range(6))
def test_solve_matches_dense_on_random_mixed_blocks(seed):
    rng = np.random.default_rng(seed)
    row_ptr, col, bsize = random_pattern(40, [0.03, 0.1, 0.3][seed % 3], rng)
    data, full = random_values(row_ptr, col, bsize, rng)
    chol = BlockCholesky(row_ptr, col, bsize)
    assert chol.factorize(data)
    rhs = rng.standard_normal(chol.n)
    x = chol.solve(rhs)
    assert x.shape == (chol.n,)
    assert relative_residual(full, x, rhs) < 1e-10
    np.testing.assert_allclose(x, np.linalg.solve(full, rhs), rtol=1e-9, atol=1e-12)
    many = rng.standard_normal((chol.n, 3))
    assert chol.solve(many).shape == (chol.n, 3)
    np.testing.assert_allclose(chol.solve(many), np.linalg.solve(full, many), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("ordering", sorted(ORDERINGS))
@pytest.mark.parametrize("relax", ["none", "default", "wide"])
def test_every_ordering_and_amalgamation_solves(ordering, relax):
    rng = np.random.default_rng(3)
    row_ptr, col, bsize = random_pattern(60, 0.08, rng)
    data, full = random_values(row_ptr, col, bsize, rng)
    widths = {"none": ((1,), (0.0, 0.0)), "default": None, "wide": ((1000,), (0.9, 0.9))}[relax]
    options = BlockCholeskyOptions(ordering) if widths is None else BlockCholeskyOptions(ordering, *widths)
    chol = BlockCholesky(row_ptr, col, bsize, options)
    assert chol.ordering == ordering
    assert chol.factorize(data)
    rhs = rng.standard_normal(chol.n)
    assert relative_residual(full, chol.solve(rhs), rhs) < 1e-10
    if relax == "none":
        width = np.diff(chol.supernode_start)
        assert chol.stored == chol.nnz + int(np.sum(width * (width - 1) // 2))  # only the diagonal upper halves


def csr_graph(edges, num_nodes):
    adjacency = [[] for _ in range(num_nodes)]
    for a, b in edges:
        adjacency[a].append(b)
        adjacency[b].append(a)
    xadj = np.concatenate([[0], np.cumsum([len(a) for a in adjacency])]).astype(np.int64)
    return xadj, np.array([b for a in adjacency for b in sorted(a)], dtype=np.int64)


def test_minimum_degree_on_small_graphs():
    star = csr_graph([(0, k) for k in range(1, 6)], 6)
    order = _kernels.minimum_degree(*star, np.ones(6, dtype=np.int64))
    assert np.array_equal(np.sort(order), np.arange(6))
    assert order[-1] == 0 or order[-2] == 0  # the hub waits until the rest is a clique with it
    path = csr_graph([(k, k + 1) for k in range(7)], 8)
    row_ptr, col = upper_pattern(path, 8)
    chol = BlockCholesky(row_ptr, col, np.full(8, 3), BlockCholeskyOptions("minimum_degree"))
    assert chol.nnz == 8 * 6 + 7 * 9  # a path orders without fill
    # Degrees count scalars: a heavy middle makes both leaves' columns long, so it goes first (fill: one pair).
    three = csr_graph([(0, 1), (1, 2)], 3)
    assert _kernels.minimum_degree(*three, np.array([1, 9, 1], dtype=np.int64))[0] == 1
    assert _kernels.minimum_degree(*three, np.array([1, 1, 1], dtype=np.int64))[0] != 1


def upper_pattern(graph, num_nodes):
    xadj, adj = graph
    cols = [[a, *sorted(b for b in adj[xadj[a]:xadj[a + 1]] if b > a)] for a in range(num_nodes)]
    row_ptr = np.concatenate([[0], np.cumsum([len(c) for c in cols])]).astype(np.int64)
    return row_ptr, np.array([b for c in cols for b in c], dtype=np.int64)


def test_an_ordering_that_is_not_a_permutation_raises(monkeypatch):
    monkeypatch.setitem(ORDERINGS, "broken", lambda xadj, adj, weight: np.zeros(weight.shape[0], dtype=np.int64))
    with pytest.raises(ValueError, match="permutation"):
        BlockCholesky([0, 1, 2], [0, 1], [1, 1], BlockCholeskyOptions("broken"))


def test_fill_matches_a_dense_symbolic_elimination():
    rng = np.random.default_rng(7)
    row_ptr, col, bsize = random_pattern(50, 0.06, rng)
    chol = BlockCholesky(row_ptr, col, bsize)
    num_blocks = bsize.shape[0]
    pattern = np.eye(num_blocks, dtype=bool)
    rows = np.repeat(np.arange(num_blocks), np.diff(row_ptr))
    pattern[rows, col] = pattern[col, rows] = True
    pattern = pattern[np.ix_(chol.perm, chol.perm)]
    for k in range(num_blocks):
        below = np.flatnonzero(pattern[k + 1:, k]) + k + 1
        pattern[np.ix_(below, below)] = True
    width = bsize[chol.perm]
    lower = np.tril(pattern, -1)
    expected = int(np.sum(width * (width + 1) // 2) + width @ lower @ width)
    assert chol.nnz == expected
    assert chol.costs[chol.ordering].flops == min(cost.flops for cost in chol.costs.values() if cost is not None)
    assert chol.costs["minimum_degree"] is not None  # tried first, so never abandoned


def test_bundle_adjustment_matrix(bundle_system):
    structure, system = bundle_system
    chol = BlockCholesky(structure.row_ptr, structure.col, structure.bsize)
    np.testing.assert_array_equal(chol.slot, structure.slot)
    assert chol.storage_size == structure.storage_size
    assert np.array_equal(np.sort(chol.perm), np.arange(structure.num_blocks))
    assert np.array_equal(np.sort(chol.scalar_perm), np.arange(structure.n))
    assert chol.factorize(system.data)
    upper = np.triu(system.dense())  # dense() also fills the lower halves of the diagonal blocks
    full = upper + np.triu(upper, 1).T
    x = chol.solve(system.rhs)
    assert relative_residual(full, x, system.rhs) < 1e-10
    np.testing.assert_allclose(x, np.linalg.solve(full, system.rhs), rtol=1e-7, atol=1e-10 * np.abs(x).max())


def test_refactorisation_reuses_the_analysis(bundle_system):
    structure, system = bundle_system
    chol = BlockCholesky(structure.row_ptr, structure.col, structure.bsize)
    perm, dst = chol.perm.copy(), chol._dst
    upper = np.triu(system.dense())  # dense() also fills the lower halves of the diagonal blocks
    full = upper + np.triu(upper, 1).T
    rng = np.random.default_rng(0)
    for shift in (0.0, 10.0, 1e4):
        data = system.data.copy()
        data[structure.diag_index] += shift
        assert chol.factorize(data)
        rhs = rng.standard_normal(structure.n)
        assert relative_residual(full + shift * np.eye(structure.n), chol.solve(rhs), rhs) < 1e-10
    assert np.array_equal(chol.perm, perm) and chol._dst is dst


def test_not_positive_definite_returns_false_then_recovers():
    rng = np.random.default_rng(5)
    row_ptr, col, bsize = random_pattern(30, 0.1, rng)
    data, full = random_values(row_ptr, col, bsize, rng)
    chol = BlockCholesky(row_ptr, col, bsize)
    last = chol.perm[-1]  # the pivot block eliminated last fails only after every other supernode is done
    for block in (int(chol.perm[0]), int(last)):
        bad = data.copy()
        s0, k = chol.slot[row_ptr[block]], bsize[block]
        bad[s0:s0 + k * k] -= 1e6 * np.eye(k).ravel()
        assert not chol.factorize(bad)
        with pytest.raises(RuntimeError):
            chol.solve(np.ones(chol.n))
    nan = data.copy()
    nan[0] = np.nan
    assert not chol.factorize(nan)
    assert chol.factorize(data)
    rhs = rng.standard_normal(chol.n)
    assert relative_residual(full, chol.solve(rhs), rhs) < 1e-10


def test_indefinite_but_nonsingular_matrix_is_rejected():
    row_ptr, col, bsize = np.array([0, 2, 3]), np.array([0, 1, 1]), np.array([1, 1])
    chol = BlockCholesky(row_ptr, col, bsize)
    assert not chol.factorize([1.0, 2.0, 1.0])  # [[1, 2], [2, 1]]: eigenvalues 3 and −1
    assert chol.factorize([2.0, 1.0, 2.0])
    np.testing.assert_allclose(chol.solve([3.0, 3.0]), [1.0, 1.0])


def test_disconnected_and_single_block_patterns():
    chol = BlockCholesky([0, 1], [0], [3])
    assert chol.factorize(np.diag([1.0, 2.0, 4.0]).ravel())
    np.testing.assert_allclose(chol.solve([1.0, 2.0, 4.0]), [1.0, 1.0, 1.0])
    rng = np.random.default_rng(11)
    row_ptr, col, bsize = random_pattern(25, 0.0, rng)  # block diagonal: a forest of single nodes
    data, full = random_values(row_ptr, col, bsize, rng)
    chol = BlockCholesky(row_ptr, col, bsize)
    assert chol.factorize(data)
    rhs = rng.standard_normal(chol.n)
    assert relative_residual(full, chol.solve(rhs), rhs) < 1e-10


def test_shapes_and_bad_input_raise():
    row_ptr, col, bsize = np.array([0, 2, 3]), np.array([0, 1, 1]), np.array([2, 3])
    chol = BlockCholesky(row_ptr, col, bsize)
    assert (chol.n, chol.num_blocks, chol.storage_size) == (5, 2, 4 + 6 + 9)
    with pytest.raises(ValueError, match="data"):
        chol.factorize(np.ones(7))
    assert chol.factorize(np.concatenate([4 * np.eye(2).ravel(), np.zeros(6), 4 * np.eye(3).ravel()]))
    with pytest.raises(ValueError, match="rhs"):
        chol.solve(np.ones(4))
    with pytest.raises(ValueError, match="rhs"):
        chol.solve(np.ones((4, 2)))
    with pytest.raises(ValueError, match="row_ptr"):
        BlockCholesky([0, 2], col, bsize)
    with pytest.raises(ValueError, match="diagonal"):
        BlockCholesky([0, 1, 3], [1, 0, 1], bsize)
    with pytest.raises(ValueError, match="upper"):
        BlockCholesky([0, 1, 3], [0, 1, 0], bsize)
    with pytest.raises(ValueError, match="ascending"):
        BlockCholesky([0, 3, 4], [0, 1, 1, 1], bsize)
    with pytest.raises(ValueError, match="col"):
        BlockCholesky([0, 2, 3], [0, 5, 1], bsize)
    with pytest.raises(ValueError, match="bsize"):
        BlockCholesky(row_ptr, col, [2, 0])
    with pytest.raises(ValueError, match="ordering"):
        BlockCholesky(row_ptr, col, bsize, BlockCholeskyOptions(ordering="metis"))
    with pytest.raises(ValueError, match="relax_zeros"):
        BlockCholeskyOptions(relax_width=(16,), relax_zeros=(0.5,)).check()
    with pytest.raises(ValueError, match="ascending"):
        BlockCholeskyOptions(relax_width=(48, 16), relax_zeros=(0.5, 0.1, 0.0)).check()


def test_solve_before_factorize_raises():
    chol = BlockCholesky([0, 1], [0], [2])
    with pytest.raises(RuntimeError):
        chol.solve(np.ones(2))


def test_sparse_schur_matches_dense_schur(bundle_system):
    structure, system = bundle_system
    ours = SparseSchur(structure).solve(system)
    dense = DenseSchur(structure).solve(system)
    assert ours.ok and ours.iterations == 1
    np.testing.assert_allclose(ours.step, dense.step, rtol=1e-7, atol=1e-10 * np.abs(dense.step).max())
