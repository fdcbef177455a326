"""Disjoint sets of the integers 0..n−1 (union–find with path halving): connected components of match graphs,
and the track builder's merging of feature nodes."""

from __future__ import annotations

__all__ = ["UnionFind"]


class UnionFind:
    """parent: list of n ints, each a set's member pointing towards its root (a root points to itself)."""

    __slots__ = ("parent",)

    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, a: int) -> int:
        """The root of a's set."""
        parent = self.parent
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    def union(self, a: int, b: int) -> bool:
        """Join the sets of a and b (a's root under b's); False when they were one set already."""
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return False
        self.parent[ra] = rb
        return True
