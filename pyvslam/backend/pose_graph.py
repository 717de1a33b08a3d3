"""Pose-graph optimization over Sim(3) with GTSAM: how a closed loop corrects the keyframes.

When a loop is found, the keyframes between its two ends carry the drift of the whole way
round, in rotation, translation and (monocular) scale. ORB-SLAM spreads it over the essential
graph: one node per keyframe, a similarity ``S_world_cam`` (scale included); an edge per
spanning-tree, strong-covisibility and loop link, each holding the relative similarity it
had before the correction; the loop edges hold the relative similarity that the loop's Sim(3)
says. Least squares then bends the trajectory until both agree as well as they can.

Each edge is a ``BetweenFactorSimilarity3`` with unit information (as ORB-SLAM); the fixed
keyframes are held by ``NonlinearEqualitySimilarity3``. Arrays come in and go out; gtsam
types never cross this module's boundary. Matrices are ``[[s R, t], [0, 1]]`` (the
convention of :mod:`pyvslam.loop.sim3`); gtsam's own ``Similarity3`` is ``p -> s (R p + t')``,
so ``t' = t / s`` at the boundary.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from ..errors import PyVslamError
from ..geometry import sim3_inverse, sim3_matrix, sim3_parts

log = logging.getLogger(__name__)

Edge = tuple[int, int, np.ndarray]  # (i, j, S_ij (4, 4)): S_world_cam_i^-1 @ S_world_cam_j


@dataclass(frozen=True)
class PoseGraphResult:
    """The corrected keyframes.

    Attributes:
        S_world_cam: (K, 4, 4) float64 corrected similarities ``[[s R, t], [0, 1]]``.
        error_before, error_after: total squared whitened edge error, initial and final.
        iterations: Levenberg-Marquardt iterations run.
    """

    S_world_cam: np.ndarray
    error_before: float
    error_after: float
    iterations: int

    @property
    def scales(self) -> np.ndarray:
        """(K,) scale of each corrected keyframe."""
        return np.cbrt(np.linalg.det(self.S_world_cam[:, :3, :3]))

    @property
    def T_world_cam(self) -> np.ndarray:
        """(K, 4, 4) rigid poses: the similarities with their scale taken out of the rotation.

        The camera centre is unchanged; what the scale changes is the keyframe's map points,
        which :func:`correct_points` moves.
        """
        T = self.S_world_cam.copy()
        T[:, :3, :3] /= self.scales[:, None, None]
        return T


def relative_sim3(S_world_a: np.ndarray, S_world_b: np.ndarray) -> np.ndarray:
    """``S_ab = S_world_a^-1 @ S_world_b`` (4, 4): b in a's frame, the value an edge holds."""
    return sim3_inverse(S_world_a) @ np.asarray(S_world_b, np.float64)


def optimize_pose_graph(
    S_world_cam: np.ndarray,
    edges: Sequence[Edge],
    fixed: Iterable[int] = (0,),
    loop_edges: Sequence[Edge] = (),
    *,
    max_iterations: int = 20,
) -> PoseGraphResult:
    """Optimize keyframe similarities so that they agree with the edges.

    Args:
        S_world_cam: (K, 4, 4) initial keyframe poses, rigid ``T_world_cam`` or similarities
            (the keyframes at the current end of the loop already corrected, as ORB-SLAM).
        edges: (i, j, S_ij) the graph's links, usually ``relative_sim3`` of the uncorrected
            poses (spanning tree, strong covisibility, earlier loops).
        fixed: keyframes held where they are (at least one: the gauge).
        loop_edges: (i, j, S_ij) the new loop's links, from the loop's Sim(3).
        max_iterations: Levenberg-Marquardt iterations at most.
    Returns:
        The corrected similarities, per keyframe in input order.
    Raises:
        PyVslamError: bad shapes, an edge naming a keyframe that is not there, no fixed node.
    """
    S0 = _check_poses(S_world_cam)
    fixed = sorted({int(i) for i in fixed})
    all_edges = [*edges, *loop_edges]
    _check_edges(all_edges, len(S0), fixed)
    graph = gtsam.NonlinearFactorGraph()
    initial = gtsam.Values()
    for i, S in enumerate(S0):
        initial.insert(i, _to_gtsam(S))
    for i in fixed:
        graph.add(gtsam.NonlinearEqualitySimilarity3(i, _to_gtsam(S0[i])))
    noise = gtsam.noiseModel.Unit.Create(7)
    for i, j, S_ij in all_edges:
        graph.add(gtsam.BetweenFactorSimilarity3(int(i), int(j), _to_gtsam(S_ij), noise))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    error_before = graph.error(initial)
    try:
        values = optimizer.optimize()
    except RuntimeError as exc:  # gtsam reports an indeterminate system this way
        raise PyVslamError(f"pose graph could not be optimized: {exc}") from exc
    out = np.stack([_from_gtsam(values.atSimilarity3(i)) for i in range(len(S0))])
    result = PoseGraphResult(out, error_before, graph.error(values), optimizer.iterations())
    log.debug(
        "pose graph: %d keyframes, %d edges, error %.3g -> %.3g in %d iterations",
        len(S0),
        len(all_edges),
        result.error_before,
        result.error_after,
        result.iterations,
    )
    return result


def correct_points(
    points_world: np.ndarray,
    reference: np.ndarray,
    S_world_cam_before: np.ndarray,
    S_world_cam_after: np.ndarray,
) -> np.ndarray:
    """Move map points with their reference keyframe's correction, as ORB-SLAM.

    A point keeps its coordinates in its reference keyframe's frame:
    ``X' = S_after[r] @ S_before[r]^-1 @ X``.

    Args:
        points_world: (P, 3) points before the correction.
        reference: (P,) int keyframe index of each point.
        S_world_cam_before, S_world_cam_after: (K, 4, 4) poses before and after.
    Returns:
        (P, 3) corrected points.
    """
    X = np.asarray(points_world, np.float64)
    ref = np.asarray(reference, np.int64)
    before = _check_poses(S_world_cam_before)
    after = _check_poses(S_world_cam_after)
    moves = np.stack([a @ sim3_inverse(b) for a, b in zip(after, before, strict=True)])
    M = moves[ref]
    return np.einsum("pij,pj->pi", M[:, :3, :3], X) + M[:, :3, 3]


def _to_gtsam(S: np.ndarray) -> gtsam.Similarity3:
    s, R, t = sim3_parts(S)
    return gtsam.Similarity3(gtsam.Rot3(R), t / s, s)


def _from_gtsam(S: gtsam.Similarity3) -> np.ndarray:
    s = float(S.scale())
    return sim3_matrix(s, S.rotation().matrix(), s * np.asarray(S.translation()))


def _check_poses(S: np.ndarray) -> np.ndarray:
    S = np.asarray(S, np.float64)
    if S.ndim != 3 or S.shape[1:] != (4, 4) or len(S) == 0:
        raise PyVslamError(f"keyframe poses must be (K, 4, 4) with K >= 1, got {S.shape}")
    if not np.all(np.isfinite(S)) or np.any(np.linalg.det(S[:, :3, :3]) <= 0):
        raise PyVslamError("keyframe poses must be finite similarities with positive scale")
    return S


def _check_edges(edges: Sequence[Edge], n: int, fixed: list[int]) -> None:
    if not fixed:
        raise PyVslamError("a pose graph needs at least one fixed keyframe (the gauge)")
    for i in fixed:
        if not 0 <= i < n:
            raise PyVslamError(f"fixed keyframe {i} is not among the {n} keyframes")
    for i, j, S_ij in edges:
        if not (0 <= int(i) < n and 0 <= int(j) < n) or int(i) == int(j):
            raise PyVslamError(f"edge ({i}, {j}) must join two of the {n} keyframes")
        if np.asarray(S_ij).shape != (4, 4):
            raise PyVslamError(f"edge ({i}, {j}) must hold a (4, 4) similarity")
