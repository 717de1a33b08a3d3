"""The covisibility graph: keyframes joined by the map points they both observe.

ORB-SLAM's central map structure. Two keyframes are joined by an edge weighted by the number of
map points both observe; the edges of a keyframe say which part of the map it belongs to, so
the local bundle adjustment optimizes a keyframe's covisible neighbours (not merely the last
few keyframes), and place recognition compares a query with its neighbours. The spanning tree
gives each keyframe a parent, its strongest neighbour when it was added; the tree, the strong
edges and the loop edges together are the essential graph that a pose-graph optimization
corrects after a loop closure.

Weights are computed from observations, which only keyframes holding data keep
(:meth:`~pyvslam.mapping.map.Keyframe.release`): the edges of a released keyframe keep the
weights they had when it was released.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse


class CovisibilityGraph:
    """Weighted, undirected keyframe graph with a spanning tree (keyframe ids as nodes)."""

    def __init__(self) -> None:
        self._edges: dict[int, dict[int, int]] = {}
        self.parent: dict[int, int | None] = {}  # spanning tree; None for a map's first keyframe
        self.loop_edges: set[tuple[int, int]] = set()  # (smaller id, larger id)

    def __contains__(self, kf_id: int) -> bool:
        return kf_id in self._edges

    @property
    def keyframe_ids(self) -> list[int]:
        """Every keyframe in the graph, ascending."""
        return sorted(self._edges)

    def weight(self, a: int, b: int) -> int:
        """Points observed by both keyframes (0 when not joined)."""
        return self._edges.get(a, {}).get(b, 0)

    def neighbours(self, kf_id: int, min_weight: int = 1) -> list[int]:
        """Keyframes joined to ``kf_id`` with at least ``min_weight`` shared points, strongest
        first (equal weights: older first)."""
        edges = self._edges.get(kf_id, {})
        ids = [k for k, w in edges.items() if w >= min_weight]
        return sorted(ids, key=lambda k: (-edges[k], k))

    def update(self, kf_ids: list[int], weights: np.ndarray) -> None:
        """Set the edges among ``kf_ids`` (keyframes holding data) from their (K, K) matrix of
        shared points; edges to other keyframes stay. A keyframe new to the graph gets as
        parent its strongest older neighbour (none for a map's first keyframe)."""
        for i, a in enumerate(kf_ids):
            new = a not in self._edges
            edges = self._edges.setdefault(a, {})
            for j, b in enumerate(kf_ids):
                if i == j:
                    continue
                w = int(weights[i, j])
                if w > 0:
                    edges[b] = w
                else:
                    edges.pop(b, None)
            if new:
                older = [k for k in self.neighbours(a) if k < a]
                self.parent[a] = older[0] if older else None

    def add_loop_edge(self, a: int, b: int) -> None:
        """Join two keyframes that a loop closure found to see the same place."""
        self.loop_edges.add((min(a, b), max(a, b)))

    def essential_edges(self, min_weight: int = 100) -> list[tuple[int, int]]:
        """(a, b) with a < b: the spanning tree, the edges of at least ``min_weight`` shared
        points, and the loop edges (ORB-SLAM's essential graph)."""
        out = {(min(c, p), max(c, p)) for c, p in self.parent.items() if p is not None}
        for a, edges in self._edges.items():
            out.update((a, b) for b, w in edges.items() if a < b and w >= min_weight)
        return sorted(out | self.loop_edges)


def shared_points(point_ids: list[np.ndarray], n_points: int) -> np.ndarray:
    """(K, K) int64: how many living points each pair of keyframes observes in common.

    Args:
        point_ids: per keyframe, the (N,) point id of each keypoint (-1: none).
        n_points: an upper bound on the ids.
    """
    rows, cols = [], []
    for i, ids in enumerate(point_ids):
        seen = np.unique(ids[ids >= 0])
        rows.append(np.full(len(seen), i))
        cols.append(seen)
    k = len(point_ids)
    if k == 0:
        return np.zeros((0, 0), np.int64)
    data = np.concatenate(rows)
    incidence = sparse.csr_matrix(
        (np.ones(len(data), np.int64), (data, np.concatenate(cols))), shape=(k, n_points)
    )
    return (incidence @ incidence.T).toarray().astype(np.int64)
