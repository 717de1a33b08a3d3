"""New map points from a new keyframe and a neighbour: epipolar-constrained matching, then checks.

Only keypoints that observe no point yet are candidates. A pair may match only if the keypoint
in the new keyframe lies near the epipolar line of its partner (the mask handed to OpenCV's
brute-force matcher), and a triangulated point is kept only if it is in front of both cameras,
has enough parallax, and reprojects within the chi-square bound in both views. A partner whose
baseline is a small share of its scene depth (``min_baseline_depth_ratio``) makes no points:
at such a baseline the parallax a point shows is mostly noise.
"""

from __future__ import annotations

import logging

import numpy as np

from ..config import MappingConfig
from ..descriptors import one_to_one
from ..geometry import (
    CHI2_1DOF,
    CHI2_2DOF,
    fundamental_between,
    level_sigma,
    project,
    transform,
    triangulate,
)
from ._epipolar import epipolar_candidates
from .map import Keyframe, Map

log = logging.getLogger(__name__)


def triangulate_pair(
    the_map: Map,
    kf_a: Keyframe,
    kf_b: Keyframe,
    K: np.ndarray,
    config: MappingConfig,
    scale_factor: float,
) -> int:
    """Create points seen by ``kf_a`` (new) and ``kf_b``; returns how many were added."""
    free_a = np.flatnonzero(kf_a.point_ids < 0)
    free_b = np.flatnonzero(kf_b.point_ids < 0)
    if len(free_a) < 8 or len(free_b) < 8:
        return 0
    T_a, T_b = kf_a.T_cam_world, kf_b.T_cam_world
    baseline = np.linalg.norm(kf_a.T_world_cam[:3, 3] - kf_b.T_world_cam[:3, 3])
    if baseline < 1e-9:
        return 0
    ratio = config.min_baseline_depth_ratio
    if ratio > 0 and baseline < ratio * median_depth(the_map, kf_b):
        return 0
    uv_a, uv_b = kf_a.uv[free_a], kf_b.uv[free_b]
    oct_a, oct_b = kf_a.keypoints.octaves[free_a], kf_b.keypoints.octaves[free_b]
    pairs = _epipolar_pairs(kf_a, kf_b, free_a, free_b, K, config, scale_factor)
    if len(pairs) == 0:
        return 0
    ia, ib = pairs[:, 0], pairs[:, 1]
    X = triangulate(K @ T_a[:3], K @ T_b[:3], uv_a[ia], uv_b[ib])
    sig_a, sig_b = level_sigma(oct_a[ia], scale_factor), level_sigma(oct_b[ib], scale_factor)
    good = _check(X, T_a, T_b, uv_a[ia], uv_b[ib], sig_a, sig_b, K, config)
    if not good.any():
        return 0
    ka, kb = free_a[ia[good]], free_b[ib[good]]
    the_map.add_triangulated(kf_a, ka, kf_b, kb, X[good])
    return int(good.sum())


def median_depth(the_map: Map, kf: Keyframe) -> float:
    """The median depth of the living points ``kf`` observes, in its camera (0 if none)."""
    ids = kf.point_ids[kf.point_ids >= 0]
    ids = ids[the_map.alive[ids]]
    if len(ids) == 0:
        return 0.0
    return float(np.median(transform(kf.T_cam_world, the_map.xyz[ids])[:, 2]))


def _epipolar_pairs(kf_a, kf_b, free_a, free_b, K, config: MappingConfig, scale_factor: float):
    """(M, 2) pairs (index into free_a, index into free_b) matched inside the epipolar band."""
    oct_a, oct_b = kf_a.keypoints.octaves[free_a], kf_b.keypoints.octaves[free_b]
    F = fundamental_between(kf_a.T_cam_world, kf_b.T_cam_world, K)
    band2 = CHI2_1DOF * level_sigma(oct_a, scale_factor) ** 2
    best_b, best, second = epipolar_candidates(
        kf_a.uv[free_a], kf_b.uv[free_b], F, band2, oct_a, oct_b,
        kf_a.keypoints.descriptors[free_a], kf_b.keypoints.descriptors[free_b],
    )  # fmt: skip
    ok = (best_b >= 0) & (best <= config.triangulation_hamming)
    ok &= best < config.triangulation_ratio * second
    idx = np.flatnonzero(ok)
    return one_to_one(idx, best_b[idx], best[idx].astype(np.float64))


def _check(X, T_a, T_b, uv_a, uv_b, sig_a, sig_b, K, config: MappingConfig) -> np.ndarray:
    finite = np.all(np.isfinite(X), axis=1)
    X = np.where(finite[:, None], X, 0.0)
    ok = finite.copy()
    rays = []
    for T, uv, sig in ((T_a, uv_a, sig_a), (T_b, uv_b, sig_b)):
        p, z = project(K, transform(T, X))
        with np.errstate(invalid="ignore"):
            err = np.sum((p - uv) ** 2, axis=1) / sig**2
        ok &= (z > 0) & (err < CHI2_2DOF)
        centre = -T[:3, :3].T @ T[:3, 3]
        r = X - centre
        rays.append(r / np.linalg.norm(r, axis=1, keepdims=True).clip(1e-12))
    cos_par = np.sum(rays[0] * rays[1], axis=1)
    ok &= cos_par < np.cos(np.deg2rad(config.min_triangulation_angle_deg))
    return ok
