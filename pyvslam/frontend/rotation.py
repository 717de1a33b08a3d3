"""The camera's rotation between two frames from their keypoints alone (no map).

A hand-held camera that turns faster or slower than in the frame before leaves the motion
model's prediction tens of pixels off, and the projection search around it finds too few map
points. Between two frames 33 ms apart such a camera barely moves its centre, so the keypoints
of the two frames are related by the infinite homography ``K R K^-1``: matching the frames by
descriptor and fitting that one rotation gives a prediction to search from again.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .matching import match_brute_force, search_by_projection
from .pose import ransac_order


@dataclass(frozen=True)
class PreviousFrame:
    """What the rotation estimate needs of the frame before.

    Attributes:
        uv: (N, 2) float64 undistorted keypoint pixels.
        descriptors: (N, 32) uint8 ORB descriptors.
        T_cam_world: (4, 4) its pose.
    """

    uv: np.ndarray
    descriptors: np.ndarray
    T_cam_world: np.ndarray


def rotation_between(
    uv_a: np.ndarray,
    desc_a: np.ndarray,
    uv_b: np.ndarray,
    desc_b: np.ndarray,
    K: np.ndarray,
    threshold_px: float,
    seed: int = 0,
    min_inliers: int = 20,
) -> tuple[np.ndarray | None, int]:
    """Rotation R_b_a that takes frame a's viewing rays into frame b's.

    Brute-force descriptor matches, a RANSAC homography for the inliers, then the rotation
    that best aligns the inliers' rays (Kabsch/SVD): the homography only picks the inliers,
    since with a small translation it is not exactly a rotation.

    Args:
        uv_a, uv_b: (Na, 2), (Nb, 2) undistorted pixels.
        desc_a, desc_b: (Na, 32), (Nb, 32) uint8 descriptors.
        K: (3, 3) intrinsics.
        threshold_px: RANSAC inlier distance in pixels.
        seed: picks the order of the RANSAC samples (:func:`~.pose.ransac_order`).
        min_inliers: fewer homography inliers than this: no estimate.

    Returns:
        (R_b_a (3, 3) or None, number of inliers).
    """
    pairs = match_brute_force(desc_a, desc_b, ratio=0.8, max_hamming=50)
    return _fit_rotation(uv_a, uv_b, pairs, K, threshold_px, seed, min_inliers)


def turn_near(
    uv_a: np.ndarray,
    desc_a: np.ndarray,
    uv_b: np.ndarray,
    desc_b: np.ndarray,
    K: np.ndarray,
    R_guess: np.ndarray,
    radius_px: float,
    threshold_px: float,
    seed: int = 0,
    min_inliers: int = 20,
) -> tuple[np.ndarray | None, int]:
    """:func:`rotation_between`, frame a's keypoints looked for only within ``radius_px`` of
    where ``R_guess`` (R_b_a) takes them: a radius search instead of every pair, 5-10x cheaper.
    The rotation is fitted to the matches found, so the guess only chooses where to look."""
    H = K @ R_guess @ np.linalg.inv(K)
    pred = np.c_[uv_a, np.ones(len(uv_a))] @ H.T
    ahead = pred[:, 2] > 0  # a ray turned behind the camera has no pixel
    idx = np.flatnonzero(ahead)
    pairs = search_by_projection(
        pred[idx, :2] / pred[idx, 2:3], desc_a[idx], radius_px, uv_b, desc_b, 50, 0.8
    )
    pairs[:, 0] = idx[pairs[:, 0]]
    return _fit_rotation(uv_a, uv_b, pairs, K, threshold_px, seed, min_inliers)


def _fit_rotation(
    uv_a: np.ndarray,
    uv_b: np.ndarray,
    pairs: np.ndarray,
    K: np.ndarray,
    threshold_px: float,
    seed: int,
    min_inliers: int,
) -> tuple[np.ndarray | None, int]:
    """The rotation of the matched rays ``pairs`` (M, 2) that a RANSAC homography keeps."""
    if len(pairs) < max(min_inliers, 4):
        return None, 0
    order = ransac_order(len(pairs), seed)
    pa, pb = uv_a[pairs[order, 0]], uv_b[pairs[order, 1]]
    H, mask = cv2.findHomography(pa, pb, cv2.RANSAC, threshold_px, maxIters=500)
    if H is None or mask is None or int(mask.sum()) < min_inliers:
        return None, 0
    keep = mask.ravel().astype(bool)
    Kinv = np.linalg.inv(K)
    ra = np.c_[pa[keep], np.ones(keep.sum())] @ Kinv.T
    rb = np.c_[pb[keep], np.ones(keep.sum())] @ Kinv.T
    ra /= np.linalg.norm(ra, axis=1, keepdims=True)
    rb /= np.linalg.norm(rb, axis=1, keepdims=True)
    U, _, Vt = np.linalg.svd(rb.T @ ra)  # maximizes sum rb . (R ra)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt, int(keep.sum())


def rotated_prediction(previous: PreviousFrame, R_cur_prev: np.ndarray) -> np.ndarray:
    """(4, 4) T_cam_world of a camera turned by ``R_cur_prev`` about the previous centre."""
    D = np.eye(4)
    D[:3, :3] = R_cur_prev
    return D @ previous.T_cam_world
