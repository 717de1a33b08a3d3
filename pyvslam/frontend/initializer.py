"""Two-view initialization: homography or fundamental model, parallax check, triangulation.

Follows ORB-SLAM's recipe. A homography and an epipolar model (the five-point essential
matrix by default, the best of three USAC runs; ORB-SLAM's fundamental matrix as an option;
both labelled "F") are fitted with RANSAC and scored by the symmetric transfer (H) or epipolar
(F) errors of all matches; the homography wins when it explains at least 45% of the combined
score (a planar or low-parallax scene), otherwise the epipolar model does. The winner's pose
is accepted only with enough well-triangulated points, one clear best pose, enough parallax
on the triangulated points and, as ORB-SLAM's ``nMinGood``, a share of the model's inliers
triangulated in front of both views (``min_good_share``); a weak pair makes the caller wait
for a later frame instead of starting a bad map. By default parallax is also checked as the
part of the matches' motion that no rotation explains (:func:`rotation_free_parallax`,
independent of the estimated translation), which keeps wrong first maps off repeated texture.
A hand-held camera that mostly turns in front of a roughly flat scene never shows a degree of
that, yet its first maps five frames (1.5 cm) apart have their translation within about 10
degrees: the ``handheld`` preset uses ORB-SLAM's rules alone (TUM fr1_rpy,
benchmarks/RESULTS.md).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from ..config import InitConfig
from ..geometry import CHI2_1DOF, CHI2_2DOF, project, transform, triangulate
from .pose import ransac_order

log = logging.getLogger(__name__)

ORB_RANSAC_ITERATIONS = 200  # RANSAC draws of the homography and the eight-point F (ORB-SLAM's)
F_CONFIDENCE = 0.99  # OpenCV's early stop for the eight-point F
# S_H / (S_H + S_F) above this: the homography explains the pair (a planar or low-parallax scene)
H_WINS_RATIO = 0.45
# A second candidate pose with this share of the best one's good points: the pair is ambiguous
AMBIGUOUS_POSE_RATIO = 0.75
PARALLAX_RANK = 50  # the parallax of a point set is that of its 50th-largest (see _parallax_deg)
COS_NO_PARALLAX = 0.99998  # cos(0.36 deg): a point with less parallax fits every candidate pose
# A triangulated point must reproject within twice the RANSAC threshold (ORB-SLAM's 4 sigma^2
# test, with the threshold as sigma), scaled by the 2-dof gate.
TRIANGULATION_SIGMAS = 2.0
# The five-point essential matrix (OpenCV's USAC_ACCURATE, local optimization): its confidence
# and draw limit; the sample order, not the draw count, is what differs between tries.
USAC_CONFIDENCE = 0.999
USAC_ITERATIONS = 1000


@dataclass(frozen=True)
class TwoViewResult:
    """An accepted initialization.

    Attributes:
        model: "H" or "F".
        T_cam2_cam1: (4, 4) pose of view 1 in view 2's frame (unit-free translation).
        points_cam1: (M, 3) triangulated points in view 1's frame.
        match_index: (M,) indices into the matches given, one per point.
        parallax_deg: median parallax of the triangulated points.
        score_ratio: S_H / (S_H + S_F).
    """

    model: str
    T_cam2_cam1: np.ndarray
    points_cam1: np.ndarray
    match_index: np.ndarray
    parallax_deg: float
    score_ratio: float


@dataclass(frozen=True)
class TwoViewRejection:
    """Why a pair was not accepted (the caller keeps waiting)."""

    reason: str
    parallax_deg: float = 0.0


def initialize_two_view(
    uv1: np.ndarray, uv2: np.ndarray, K: np.ndarray, config: InitConfig, seed: int = 0
) -> TwoViewResult | TwoViewRejection:
    """Relative pose and points from matched undistorted pixels of two views.

    Args:
        uv1, uv2: (M, 2) float64 matched pixels in views 1 and 2 (undistorted).
        K: (3, 3) intrinsics.
        config: thresholds (inliers, parallax, triangulated points, RANSAC pixels).
        seed: picks the order of the RANSAC samples (see :func:`pose.ransac_order`).
    Returns:
        A TwoViewResult, or a TwoViewRejection saying why not.
    """
    if len(uv1) < config.min_matches:
        return TwoViewRejection(f"{len(uv1)} matches < {config.min_matches}")
    th = config.ransac_threshold_px
    # Both models are scored on all matches below, so only the sample order depends on the seed.
    order = ransac_order(len(uv1), seed)
    a, b = uv1[order], uv2[order]
    H, _ = cv2.findHomography(
        a, b, cv2.RANSAC, np.sqrt(CHI2_2DOF) * th, maxIters=ORB_RANSAC_ITERATIONS
    )
    if config.general_model == "essential":
        tries = range(1, config.essential_tries)
        orders = [order] + [_try_order(len(uv1), seed, k) for k in tries]
        F, s_f, in_f = _best_essential(uv1, uv2, K, th, orders)
    else:
        F, _ = cv2.findFundamentalMat(
            a, b, cv2.FM_RANSAC, np.sqrt(CHI2_1DOF) * th, F_CONFIDENCE, ORB_RANSAC_ITERATIONS
        )
        if F is not None and F.shape != (3, 3):
            F = F[:3]
        s_f, in_f = score_fundamental(F, uv1, uv2, th) if F is not None else (0.0, None)
    s_h, in_h = score_homography(H, uv1, uv2, th) if H is not None else (0.0, None)
    if s_h + s_f <= 0:
        return TwoViewRejection("neither model fits")
    ratio = s_h / (s_h + s_f)
    if ratio > H_WINS_RATIO:
        candidates = _poses_from_homography(H, K)
        inliers = in_h
    else:
        E = K.T @ F @ K
        candidates = _poses_from_essential(E)
        inliers = in_f
    if int(inliers.sum()) < config.min_inliers:
        return TwoViewRejection(f"{int(inliers.sum())} inliers < {config.min_inliers}")
    if config.min_rotation_free_parallax_deg > 0:
        free = rotation_free_parallax(uv1[inliers], uv2[inliers], K)
        if free < config.min_rotation_free_parallax_deg:
            return TwoViewRejection(
                f"parallax a rotation cannot explain {free:.2f} deg"
                f" < {config.min_rotation_free_parallax_deg}",
                free,
            )
    return _best_pose(
        candidates, uv1, uv2, K, inliers, config, "H" if ratio > H_WINS_RATIO else "F", ratio
    )


def _best_essential(
    uv1: np.ndarray, uv2: np.ndarray, K: np.ndarray, th: float, orders: list[np.ndarray]
) -> tuple[np.ndarray | None, float, np.ndarray | None]:
    """(F, score, inliers) of the best-scoring five-point essential matrix, one USAC run per order.

    The camera is calibrated, so the five-point essential matrix (5 unknowns where F has 7)
    with USAC's local optimization: at a starting camera's small baselines ORB-SLAM's 200
    eight-point samples left translations tens of degrees off (RESULTS.md). On dense repeated
    texture (a third of the matches wrong) one USAC run can still settle on a turn that
    explains a sideways step (fewer inliers, a smaller parallax); each try draws its samples
    in its own order (the first in the seed's, as one run would) and the model with the
    highest ORB-SLAM score over all matches wins.
    """
    K_inv = np.linalg.inv(K)
    best: tuple[np.ndarray | None, float, np.ndarray | None] = (None, 0.0, None)
    for order in orders:
        E, _ = cv2.findEssentialMat(
            uv1[order],
            uv2[order],
            K,
            cv2.USAC_ACCURATE,
            USAC_CONFIDENCE,
            np.sqrt(CHI2_1DOF) * th,
            USAC_ITERATIONS,
        )
        if E is None or E.shape[0] < 3:
            continue
        F = K_inv.T @ E[:3] @ K_inv
        score, inliers = score_fundamental(F, uv1, uv2, th)
        if score > best[1]:
            best = (F, score, inliers)
    return best


def _try_order(n: int, seed: int, k: int) -> np.ndarray:
    """The sample order of the k-th (k >= 1) RANSAC try of a run with this seed."""
    return np.random.default_rng([seed, k]).permutation(n)


def rotation_free_parallax(uv1: np.ndarray, uv2: np.ndarray, K: np.ndarray) -> float:
    """Degrees of the 50th-largest angle between matched rays that no camera rotation explains.

    A pure rotation turns every ray by the same R; only a translation moves near and far points
    differently. The rotation that best aligns the rays (Kabsch, fitted again on the half it
    fits best, so that the points with parallax do not pull it) is taken out, and what is left
    of each match's angle is parallax. Unlike the parallax of triangulated points, this does
    not depend on the estimated translation, which at a small baseline can be tens of degrees
    off (rotation and sideways translation look alike in a narrow view) and then shows
    parallax that is not there.

    Args:
        uv1, uv2: (M, 2) matched undistorted pixels (the inliers of a model).
        K: (3, 3) intrinsics.
    """
    if len(uv1) < 3:
        return 0.0
    K_inv = np.linalg.inv(K)
    r1 = np.c_[uv1, np.ones(len(uv1))] @ K_inv.T
    r2 = np.c_[uv2, np.ones(len(uv2))] @ K_inv.T
    r1 /= np.linalg.norm(r1, axis=1, keepdims=True)
    r2 /= np.linalg.norm(r2, axis=1, keepdims=True)
    use = np.ones(len(r1), bool)
    for _ in range(3):
        U, _singular, Vt = np.linalg.svd(r2[use].T @ r1[use])
        R = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt  # R r1 ~ r2
        cos_left = np.sum((r1 @ R.T) * r2, axis=1)
        use = cos_left >= np.median(cos_left)  # the half the rotation fits best
    return _parallax_deg(cos_left)  # the same 50th-largest rule as the triangulated points


def score_homography(H: np.ndarray, uv1: np.ndarray, uv2: np.ndarray, sigma: float):
    """ORB-SLAM's score: sum over both transfer directions of (chi2 limit - error) for inliers."""
    inv_s2 = 1.0 / sigma**2
    try:
        H_inv = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return 0.0, np.zeros(len(uv1), bool)
    e12 = _transfer_error(H, uv1, uv2) * inv_s2
    e21 = _transfer_error(H_inv, uv2, uv1) * inv_s2
    ok = (e12 < CHI2_2DOF) & (e21 < CHI2_2DOF)
    score = np.where(e12 < CHI2_2DOF, CHI2_2DOF - e12, 0) + np.where(
        e21 < CHI2_2DOF, CHI2_2DOF - e21, 0
    )
    return float(score[ok].sum()), ok


def score_fundamental(F: np.ndarray, uv1: np.ndarray, uv2: np.ndarray, sigma: float):
    """Like :func:`score_homography` with point-to-epipolar-line errors (scored on 2 dof)."""
    inv_s2 = 1.0 / sigma**2
    e2 = _epipolar_error(F, uv1, uv2) * inv_s2
    e1 = _epipolar_error(F.T, uv2, uv1) * inv_s2
    ok = (e2 < CHI2_1DOF) & (e1 < CHI2_1DOF)
    score = np.where(e2 < CHI2_1DOF, CHI2_2DOF - e2, 0) + np.where(
        e1 < CHI2_1DOF, CHI2_2DOF - e1, 0
    )
    return float(score[ok].sum()), ok


def _transfer_error(H: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ah = np.c_[a, np.ones(len(a))] @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        proj = ah[:, :2] / ah[:, 2:3]
    err = np.sum((proj - b) ** 2, axis=1)
    return np.nan_to_num(err, nan=1e9, posinf=1e9)


def _epipolar_error(F: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared distance of b to the epipolar line F a."""
    lines = np.c_[a, np.ones(len(a))] @ F.T
    num = np.sum(lines[:, :2] * b, axis=1) + lines[:, 2]
    den = lines[:, 0] ** 2 + lines[:, 1] ** 2
    return num**2 / np.maximum(den, 1e-12)


def _poses_from_homography(H: np.ndarray, K: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    _, Rs, ts, _ = cv2.decomposeHomographyMat(H, K)
    return [(R, t.ravel()) for R, t in zip(Rs, ts)]


def _poses_from_essential(E: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    R1, R2, t = cv2.decomposeEssentialMat(E)
    t = t.ravel()
    return [(R1, t), (R1, -t), (R2, t), (R2, -t)]


def check_points(
    X: np.ndarray, T2: np.ndarray, uv1: np.ndarray, uv2: np.ndarray, K: np.ndarray, max_err2: float
) -> tuple[np.ndarray, np.ndarray]:
    """Which points (in view 1's frame) are finite, in front of both views and reproject well.

    Returns:
        (good (M,) bool, cos_parallax (M,)).
    """
    X2 = transform(T2, X)
    finite = np.all(np.isfinite(X), axis=1)
    c2 = -T2[:3, :3].T @ T2[:3, 3]  # centre of view 2 in view 1's frame
    r1 = X / np.linalg.norm(X, axis=1, keepdims=True).clip(1e-12)
    r2 = X - c2
    r2 /= np.linalg.norm(r2, axis=1, keepdims=True).clip(1e-12)
    cos_par = np.sum(r1 * r2, axis=1)
    p1, _ = project(K, X)
    p2, _ = project(K, X2)
    with np.errstate(invalid="ignore"):
        e1 = np.sum((p1 - uv1) ** 2, axis=1)
        e2 = np.sum((p2 - uv2) ** 2, axis=1)
        good = finite & (X[:, 2] > 0) & (X2[:, 2] > 0) & (e1 < max_err2) & (e2 < max_err2)
    return good, cos_par


def _best_pose(candidates, uv1, uv2, K, inliers, config: InitConfig, model: str, ratio: float):
    P1 = K @ np.eye(3, 4)
    max_err2 = TRIANGULATION_SIGMAS**2 * config.ransac_threshold_px**2 * CHI2_2DOF
    results = []
    for R, t in candidates:
        t = t / max(np.linalg.norm(t), 1e-12)
        T2 = np.eye(4)
        T2[:3, :3], T2[:3, 3] = R, t
        X = triangulate(P1, K @ T2[:3], uv1, uv2)
        good, cos_par = check_points(X, T2, uv1, uv2, K, max_err2)
        good &= inliers
        # A point only counts if it has parallax: far points fit every candidate pose.
        n_good = int((good & (cos_par < COS_NO_PARALLAX)).sum())
        results.append((n_good, T2, X, good, cos_par))
    results.sort(key=lambda r: -r[0])
    n_best, T2, X, good, cos_par = results[0]
    n_second = results[1][0] if len(results) > 1 else 0
    parallax = _parallax_deg(cos_par[good])
    if n_best < config.min_triangulated:
        return TwoViewRejection(f"{n_best} triangulated < {config.min_triangulated}", parallax)
    n_inliers = int(inliers.sum())
    if good.sum() < config.min_good_share * n_inliers:
        return TwoViewRejection(
            f"{int(good.sum())} of {n_inliers} inliers triangulate < {config.min_good_share:.0%}",
            parallax,
        )
    if n_second > AMBIGUOUS_POSE_RATIO * n_best:
        return TwoViewRejection(f"ambiguous {model} pose ({n_best} vs {n_second} points)", parallax)
    if parallax < config.min_parallax_deg:
        return TwoViewRejection(
            f"parallax {parallax:.2f} deg < {config.min_parallax_deg}", parallax
        )
    keep = good & (cos_par < COS_NO_PARALLAX)
    idx = np.flatnonzero(keep)
    log.debug("init %s: %d points, parallax %.2f deg, ratio %.2f", model, len(idx), parallax, ratio)
    return TwoViewResult(model, T2, X[idx], idx, parallax, ratio)


def _parallax_deg(cos_par: np.ndarray) -> float:
    """ORB-SLAM's parallax of a point set: that of its 50th-largest (forward motion leaves most
    points, the far ones, with almost none, so a median would wait for ever on a road)."""
    if len(cos_par) == 0:
        return 0.0
    k = min(PARALLAX_RANK, len(cos_par) - 1)
    return float(np.degrees(np.arccos(np.clip(np.sort(cos_par)[k], -1.0, 1.0))))
