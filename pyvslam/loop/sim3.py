"""Sim(3) between two keyframes from matched 3D points: closed form inside RANSAC.

A monocular map drifts in scale, so the transform that closes a loop is a similarity
``p1 = s R p2 + t`` (Horn 1987; Umeyama 1991 for the scale and the reflection case). It is
fitted to three matches at a time (:func:`sim3_from_points`) inside a seeded RANSAC, as
ORB-SLAM's ``Sim3Solver``. An inlier is judged either

- by reprojection in *both* keyframes (:func:`ransac_sim3_reprojection`): the point of
  keyframe 2, mapped by S12, must land on its match in image 1, and the point of keyframe 1,
  mapped by S21, on its match in image 2, each within ``chi2 * sigma^2`` squared pixels; the
  test ORB-SLAM uses, blind to the unknown scale of the depth error; or
- by 3D distance in frame 1 (:func:`ransac_sim3_3d`), for point sets without cameras.

Matrices: a similarity is the (4, 4) ``[[s R, t], [0, 1]]``; ``S_12`` maps frame 2 to frame 1.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import PyVslamError
from ..geometry import sim3_inverse, sim3_matrix, sim3_parts  # noqa: F401  (part of this API)

log = logging.getLogger(__name__)

CHI2_2DOF_99 = 9.210  # chi-square, 2 degrees of freedom, 99 %: a pixel residual's gate
RANSAC_BATCH = 50  # hypotheses fitted and judged at once


@dataclass(frozen=True)
class Sim3Estimate:
    """A similarity ``p1 = scale * R @ p2 + t`` and the matches that agree with it.

    Attributes:
        scale: s > 0; R: (3, 3) rotation; t: (3,) translation, in frame 1's units.
        inliers: (N,) bool, one per match.
        iterations: RANSAC hypotheses drawn.
    """

    scale: float
    R: np.ndarray
    t: np.ndarray
    inliers: np.ndarray
    iterations: int

    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) ``S_12``."""
        return sim3_matrix(self.scale, self.R, self.t)

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())


def sim3_from_points(
    points2: np.ndarray, points1: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity mapping ``points2`` onto ``points1`` (Umeyama's closed form).

    Minimizes ``sum |points1 - (s R points2 + t)|^2``; a reflection is never returned.

    Args:
        points2, points1: (N, 3) float64 matched points, N >= 3, not all on one line.
    Returns:
        (scale, R (3, 3), t (3,)).
    Raises:
        PyVslamError: fewer than 3 points, or the points are degenerate (collinear).
    """
    p2 = np.asarray(points2, np.float64)
    p1 = np.asarray(points1, np.float64)
    if p2.shape != p1.shape or p2.ndim != 2 or p2.shape[1] != 3 or len(p2) < 3:
        raise PyVslamError(f"need two (N, 3) point sets with N >= 3, got {p2.shape}, {p1.shape}")
    scale, R, t, ok = _fit_samples(p2[None], p1[None])
    if not ok[0]:
        raise PyVslamError("the points are collinear or coincide: no unique Sim(3)")
    return float(scale[0]), R[0], t[0]


def ransac_sim3_3d(
    points1: np.ndarray,
    points2: np.ndarray,
    threshold: float,
    *,
    iterations: int = 300,
    min_inliers: int = 20,
    probability: float = 0.99,
    seed: int = 0,
) -> Sim3Estimate | None:
    """Sim(3) ``p1 = s R p2 + t`` by RANSAC, inliers within ``threshold`` in frame 1.

    Args:
        points1, points2: (N, 3) matched points in frames 1 and 2.
        threshold: largest 3D distance of an inlier, in frame 1's units.
        iterations: hypotheses at most; fewer when ``probability`` is reached.
        min_inliers: fewer inliers than this: no estimate (None).
        seed: seed of the minimal samples; equal inputs and seeds give equal results.
    Returns:
        The estimate, refitted to all its inliers, or None.
    """
    p1, p2 = _check_pairs(points1, points2)

    def inliers(s: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        moved = s[:, None, None] * p2 @ R.transpose(0, 2, 1) + t[:, None]
        return np.linalg.norm(p1 - moved, axis=2) < threshold

    return _ransac(p1, p2, inliers, iterations, min_inliers, probability, seed)


def ransac_sim3_reprojection(
    points1_world: np.ndarray,
    points2_world: np.ndarray,
    T_world_cam1: np.ndarray,
    T_world_cam2: np.ndarray,
    K1: np.ndarray,
    K2: np.ndarray,
    *,
    uv1: np.ndarray | None = None,
    uv2: np.ndarray | None = None,
    sigma2_1: np.ndarray | None = None,
    sigma2_2: np.ndarray | None = None,
    chi2: float = CHI2_2DOF_99,
    iterations: int = 300,
    min_inliers: int = 20,
    probability: float = 0.99,
    seed: int = 0,
) -> Sim3Estimate | None:
    """Sim(3) between two keyframes' cameras, as ORB-SLAM's ``Sim3Solver``.

    Match i pairs map point ``points1_world[i]`` of keyframe 1 with ``points2_world[i]`` of
    keyframe 2 (each in its own keyframe's, drifted, world frame). The estimate maps camera 2
    coordinates to camera 1 coordinates.

    Args:
        points1_world, points2_world: (N, 3) map points, world frame, metres of their map.
        T_world_cam1, T_world_cam2: (4, 4) keyframe poses.
        K1, K2: (3, 3) pinhole intrinsics (undistorted pixels).
        uv1, uv2: (N, 2) the matched keypoints; default the points' own projections (ORB-SLAM).
        sigma2_1, sigma2_2: (N,) squared pixel sigma of each keypoint (its pyramid level's
            scale squared); default 1.
        chi2: the gate, in units of sigma^2 (default 2-DOF, 99 %).
    Returns:
        ``S_12`` with its inliers, or None (too few inliers).
    """
    X1, X2 = _check_pairs(points1_world, points2_world)
    c1 = _to_camera(X1, T_world_cam1)
    c2 = _to_camera(X2, T_world_cam2)
    uv1 = _project(c1, K1) if uv1 is None else np.asarray(uv1, np.float64)
    uv2 = _project(c2, K2) if uv2 is None else np.asarray(uv2, np.float64)
    n = len(c1)
    gate1 = chi2 * (np.ones(n) if sigma2_1 is None else np.asarray(sigma2_1, np.float64))
    gate2 = chi2 * (np.ones(n) if sigma2_2 is None else np.asarray(sigma2_2, np.float64))

    def inliers(s: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        # (K, N, 3): camera 2's points seen from camera 1, camera 1's from camera 2
        in1 = s[:, None, None] * c2 @ R.transpose(0, 2, 1) + t[:, None]
        in2 = (c1 - t[:, None]) @ R / s[:, None, None]
        e1 = ((_project(in1, K1) - uv1) ** 2).sum(axis=2)
        e2 = ((_project(in2, K2) - uv2) ** 2).sum(axis=2)
        ahead = (in1[..., 2] > 0) & (in2[..., 2] > 0)
        with np.errstate(invalid="ignore"):
            return ahead & (e1 < gate1) & (e2 < gate2)

    return _ransac(c1, c2, inliers, iterations, min_inliers, probability, seed)


def _ransac(
    p1: np.ndarray,
    p2: np.ndarray,
    inliers_of: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
    iterations: int,
    min_inliers: int,
    probability: float,
    seed: int,
) -> Sim3Estimate | None:
    """Best 3-point hypothesis by inlier count (first on ties), refitted to its inliers.

    ``inliers_of`` judges K hypotheses at once (scales (K,), rotations (K, 3, 3), translations
    (K, 3)) and returns (K, N) masks. The hypotheses are drawn, fitted and judged
    ``RANSAC_BATCH`` at a time and then taken in order, one by one, as a loop over single
    draws would take them: the same samples, the same best and the same stop.
    """
    n = len(p1)
    if n < 3:
        return None
    rng = np.random.default_rng(seed)
    best_mask, best_count, needed, drawn = None, -1, iterations, 0
    while drawn < min(iterations, needed):
        k = min(RANSAC_BATCH, min(iterations, needed) - drawn)
        picks = np.stack([rng.choice(n, 3, replace=False) for _ in range(k)])
        s, R, t, ok = _fit_samples(p2[picks], p1[picks])
        masks = np.zeros((k, n), bool)
        if ok.any():
            masks[ok] = inliers_of(s[ok], R[ok], t[ok])
        counts = masks.sum(axis=1)
        for j in range(k):
            drawn += 1
            if ok[j] and counts[j] > best_count:
                best_mask, best_count = masks[j], int(counts[j])
                needed = _iterations_needed(best_count / n, probability, iterations)
            if drawn >= min(iterations, needed):
                break
    if best_mask is None or best_count < max(min_inliers, 3):
        log.debug("Sim(3) RANSAC: %d inliers of %d, need %d", max(best_count, 0), n, min_inliers)
        return None
    # The refit uses every inlier; it is kept only where it keeps at least as many.
    fit = _try_fit(p2[best_mask], p1[best_mask])
    if fit is not None:
        refit_mask = inliers_of(np.array([fit[0]]), fit[1][None], fit[2][None])[0]
        if refit_mask.sum() >= best_count:
            return Sim3Estimate(fit[0], fit[1], fit[2], refit_mask, drawn)
    s, R, t = sim3_from_points(p2[best_mask], p1[best_mask])
    return Sim3Estimate(s, R, t, best_mask, drawn)


def _fit_samples(
    p2: np.ndarray, p1: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Umeyama's closed form for K point sets (K, N, 3) at once (:func:`sim3_from_points` is
    the case K = 1): scales (K,), rotations (K, 3, 3), translations (K, 3), and (K,) bool,
    False where a set is degenerate (collinear or coincident points)."""
    m = p2.shape[1]
    mu2, mu1 = p2.mean(axis=1), p1.mean(axis=1)
    x2, x1 = p2 - mu2[:, None], p1 - mu1[:, None]
    var2 = (x2**2).sum(axis=(1, 2)) / m
    U, D, Vt = np.linalg.svd(x1.transpose(0, 2, 1) @ x2 / m)
    ok = (var2 > 0) & (D[:, 1] > 1e-12 * np.maximum(D[:, 0], 1e-300))
    sign = np.ones((len(p2), 3))
    sign[:, 2] = np.sign(np.linalg.det(U) * np.linalg.det(Vt))  # no reflection
    sign[sign[:, 2] == 0, 2] = 1.0
    R = U * sign[:, None, :] @ Vt
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = (D * sign).sum(axis=1) / var2
    t = mu1 - (scale[:, None, None] * R @ mu2[:, :, None])[:, :, 0]
    return scale, R, t, ok


def _try_fit(p2: np.ndarray, p1: np.ndarray) -> tuple[float, np.ndarray, np.ndarray] | None:
    try:
        return sim3_from_points(p2, p1)
    except PyVslamError:
        return None  # too few inliers or all on one line


def _iterations_needed(inlier_ratio: float, probability: float, cap: int) -> int:
    """Draws after which a pure 3-sample is found with ``probability``."""
    w3 = inlier_ratio**3
    if w3 >= 1.0:
        return 1
    if w3 <= 0.0:
        return cap
    return min(cap, math.ceil(math.log(1.0 - probability) / math.log(1.0 - w3)))


def _check_pairs(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3:
        raise PyVslamError(f"matched points must be two (N, 3) arrays, got {a.shape}, {b.shape}")
    return a, b


def _to_camera(X_world: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    T = np.asarray(T_world_cam, np.float64)
    return (X_world - T[:3, 3]) @ T[:3, :3]  # R^T (X - t), row by row


def _project(X_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        uvw = X_cam @ np.asarray(K, np.float64).T
        return uvw[..., :2] / uvw[..., 2:3]
