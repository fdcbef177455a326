import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from raybundle.sfm._union_find import UnionFind


def test_components_match_scipy():
    rng = np.random.default_rng(4)
    n = 300
    edges = rng.integers(0, n, size=(250, 2))
    sets = UnionFind(n)
    joined = [sets.union(int(a), int(b)) for a, b in edges]
    _, labels = connected_components(coo_matrix((np.ones(len(edges)), edges.T), shape=(n, n)), directed=False)
    roots = np.array([sets.find(i) for i in range(n)])
    # The same partition: two nodes share a root exactly when scipy puts them in one component.
    assert np.array_equal(roots[:, None] == roots[None, :], labels[:, None] == labels[None, :])
    # A union that joins nothing new says so: the joining ones are n minus the number of components.
    assert sum(joined) == n - len(np.unique(labels))
    assert not sets.union(int(edges[0, 0]), int(edges[0, 1]))
