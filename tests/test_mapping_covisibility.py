"""The covisibility graph: weights from shared points, the spanning tree, the essential graph."""

from __future__ import annotations

import numpy as np

from pyvslam.mapping.covisibility import CovisibilityGraph, shared_points
from pyvslam.mapping.map import Map
from pyvslam.types import Keypoints


def _keyframe(the_map: Map, index: int, point_ids: np.ndarray):
    n = len(point_ids)
    kps = Keypoints(
        np.zeros((n, 2), np.float32), np.full(n, 31, np.float32), np.zeros(n, np.int32),
        np.zeros(n, np.float32), np.ones(n, np.float32), np.zeros((n, 32), np.uint8),
    )  # fmt: skip
    return the_map.add_keyframe(index, float(index), np.eye(4), kps, np.zeros((n, 2)), point_ids)


def _chain() -> tuple[Map, list]:
    """Four keyframes: 0 and 1 share 10 points, 1 and 2 share 10, 2 and 3 share 5."""
    m = Map()
    ids = m.add_points(np.zeros((30, 3)), np.zeros((30, 32), np.uint8), 0, n_obs=0)
    views = [ids[0:10], ids[0:20], np.r_[ids[10:20], ids[20:25]], ids[20:30]]
    return m, [_keyframe(m, i, v.copy()) for i, v in enumerate(views)]


def test_weights_count_the_shared_living_points():
    m, kfs = _chain()
    graph = m.covisibility()
    assert graph.weight(0, 1) == 10 and graph.weight(1, 2) == 10 and graph.weight(2, 3) == 5
    assert graph.weight(0, 2) == 0 and graph.weight(0, 3) == 0
    assert graph.neighbours(2) == [1, 3] and graph.neighbours(2, min_weight=6) == [1]
    m.remove_points(np.arange(20, 23))  # three of the points 2 and 3 share die
    assert m.covisibility().weight(2, 3) == 2


def test_the_spanning_tree_joins_each_keyframe_to_its_strongest_older_neighbour():
    m, _ = _chain()
    graph = m.covisibility()
    assert graph.parent == {0: None, 1: 0, 2: 1, 3: 2}
    assert graph.essential_edges(min_weight=10) == [(0, 1), (1, 2), (2, 3)]
    graph.add_loop_edge(3, 0)
    assert (0, 3) in graph.essential_edges()


def test_a_released_keyframe_keeps_the_edges_it_had():
    m, _ = _chain()
    m.release_old_keyframes(keep=2)  # keyframes 0 and 1 give up their observations
    graph = m.covisibility()
    assert graph.weight(0, 1) == 10 and graph.weight(1, 2) == 10
    assert graph.weight(2, 3) == 5


def test_shared_points_matrix_is_symmetric_with_view_counts_on_the_diagonal():
    w = shared_points([np.array([0, 1, 2, -1]), np.array([2, 3, -1]), np.array([5])], 6)
    assert w.tolist() == [[3, 1, 0], [1, 2, 0], [0, 0, 1]]
    assert CovisibilityGraph().neighbours(7) == []
