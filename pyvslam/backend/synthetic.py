"""Synthetic keyframe windows with known truth, for bundle-adjustment tests and benchmarks.

GTSAM's own test pattern: cameras looking at a random point cloud, observations with pixel
noise and gross outliers, and an initial estimate perturbed away from the truth. Only numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import project as project_points
from .bundle_adjustment import BAProblem

WIDTH, HEIGHT = 640, 480
K_DEFAULT = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class SyntheticWindow:
    """A window to optimize and the truth it came from.

    Attributes:
        problem: the perturbed, noisy window.
        T_true: (M, 4, 4) true camera-to-world poses.
        points_true: (P, 3) true world points, metres.
        outlier: (O,) bool, the observations replaced by gross outliers.
    """

    problem: BAProblem
    T_true: np.ndarray
    points_true: np.ndarray
    outlier: np.ndarray


def rotation(axis_angle: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of a (3,) axis-angle vector in radians (Rodrigues)."""
    angle = float(np.linalg.norm(axis_angle))
    if angle < 1e-12:
        return np.eye(3)
    k = axis_angle / angle
    k_hat = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * k_hat + (1 - np.cos(angle)) * k_hat @ k_hat


def _true_poses(n_kf: int, baseline_m: float, rng: np.random.Generator) -> np.ndarray:
    """(M, 4, 4) cameras moving along x and z, each slightly rotated, all looking along +z."""
    T = np.tile(np.eye(4), (n_kf, 1, 1))
    for i in range(n_kf):
        T[i, :3, :3] = rotation(rng.normal(0.0, np.deg2rad(3.0), 3))
        T[i, :3, 3] = [baseline_m * i, 0.02 * rng.normal(), 0.5 * baseline_m * i]
    return T


def _perturb(T: np.ndarray, fixed: np.ndarray, rot_deg: float, trans_m: float,
             rng: np.random.Generator) -> np.ndarray:
    """A copy of the poses with the non-fixed ones moved by Gaussian noise."""
    out = T.copy()
    for i in np.flatnonzero(~fixed):
        out[i, :3, :3] = rotation(rng.normal(0.0, np.deg2rad(rot_deg), 3)) @ T[i, :3, :3]
        out[i, :3, 3] += rng.normal(0.0, trans_m, 3)
    return out


def make_window(
    seed: int = 0,
    *,
    n_kf: int = 8,
    n_points: int = 1500,
    obs_per_point: float = 4.0,
    outlier_ratio: float = 0.1,
    n_fixed: int = 2,
    rot_deg: float = 0.2,
    trans_m: float = 0.02,
    point_m: float = 0.02,
    single_view: int = 0,
    noise_px: float = 1.0,
) -> SyntheticWindow:
    """A random window: ``n_kf`` cameras, ``n_points`` points 4-10 m ahead.

    Args:
        seed: the random generator's seed; the same seed gives the same window.
        n_kf, n_points: window size.
        obs_per_point: mean observations per point (each point keeps at least two views).
        outlier_ratio: share of observations moved 5 to 50 sigma away from the truth (some
            pass the 8-sigma gate, and must be caught after optimization).
        n_fixed: the first ``n_fixed`` keyframes are anchors (unperturbed).
        rot_deg, trans_m, point_m: standard deviations of the initial-estimate perturbation.
        single_view: the last ``single_view`` points are seen by one keyframe only.
        noise_px: pixel noise standard deviation at octave 0 (``sigma`` scales it per octave;
            the problem's ``obs_sigma`` stays ``1.2 ** octave``).

    Returns:
        The window and its truth.
    """
    rng = np.random.default_rng(seed)
    T_true = _true_poses(n_kf, 0.3, rng)
    centre = T_true[:, :3, 3].mean(axis=0)
    X_true = centre + rng.uniform([-4, -3, 4], [4, 3, 10], (n_points, 3))

    kf_all = np.repeat(np.arange(n_kf), n_points)
    pt_all = np.tile(np.arange(n_points), n_kf)
    visible = _visible(K_DEFAULT, T_true, X_true, kf_all, pt_all)
    kf, pt = _choose_views(kf_all[visible], pt_all[visible], n_points, obs_per_point,
                           single_view, rng)

    octave = rng.choice(8, size=len(kf), p=_octave_weights())
    sigma = 1.2**octave
    uv_true = project(K_DEFAULT, T_true, X_true, kf, pt)
    uv = uv_true + rng.normal(0.0, noise_px, uv_true.shape) * sigma[:, None]
    outlier = rng.random(len(kf)) < outlier_ratio
    angle = rng.uniform(0, 2 * np.pi, outlier.sum())
    radius = sigma[outlier] * rng.uniform(5.0, 50.0, outlier.sum())
    uv[outlier] = uv_true[outlier] + radius[:, None] * np.c_[np.cos(angle), np.sin(angle)]

    fixed = np.arange(n_kf) < n_fixed
    problem = BAProblem(
        K=K_DEFAULT.copy(),
        T_world_cam=_perturb(T_true, fixed, rot_deg, trans_m, rng),
        fixed=fixed,
        points_xyz=X_true + rng.normal(0.0, point_m, X_true.shape),
        obs_kf=kf.astype(np.int64),
        obs_point=pt.astype(np.int64),
        obs_uv=uv,
        obs_sigma=sigma,
    )
    return SyntheticWindow(problem, T_true, X_true, outlier)


def _in_camera(T_world_cam: np.ndarray, points_xyz: np.ndarray, obs_kf: np.ndarray,
               obs_point: np.ndarray) -> np.ndarray:
    """(O, 3) the points ``obs_point`` in the frames of the cameras ``obs_kf``, metres."""
    R_cw = np.transpose(T_world_cam[:, :3, :3], (0, 2, 1))
    t_cw = -np.einsum("mij,mj->mi", R_cw, T_world_cam[:, :3, 3])
    return np.einsum("oij,oj->oi", R_cw[obs_kf], points_xyz[obs_point]) + t_cw[obs_kf]


def project(K: np.ndarray, T_world_cam: np.ndarray, points_xyz: np.ndarray,
            obs_kf: np.ndarray, obs_point: np.ndarray) -> np.ndarray:
    """(O, 2) pixels of the points ``obs_point`` in the cameras ``obs_kf``."""
    return project_points(K, _in_camera(T_world_cam, points_xyz, obs_kf, obs_point))[0]


def _visible(K, T, X, kf, pt) -> np.ndarray:
    """(O,) bool: at least 1 m in front of the camera and inside the image."""
    depth = _in_camera(T, X, kf, pt)[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = project(K, T, X, kf, pt)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < WIDTH) & (uv[:, 1] >= 0) & (uv[:, 1] < HEIGHT)
    return inside & (depth > 1.0)


def _choose_views(kf, pt, n_points, obs_per_point, single_view, rng):
    """A random subset of the visible (kf, point) pairs: >= 2 views per point on average."""
    keep_prob = (obs_per_point - 2.0) / max(np.bincount(pt, minlength=n_points).mean() - 2.0, 1.0)
    chosen = np.zeros(len(kf), dtype=bool)
    order = rng.permutation(len(kf))
    first_two = np.zeros(n_points, dtype=int)
    for o in order:  # the first two visible views of each point are always kept
        if first_two[pt[o]] < 2:
            first_two[pt[o]] += 1
            chosen[o] = True
    chosen |= rng.random(len(kf)) < keep_prob
    single = pt >= n_points - single_view
    if single_view:
        firsts = np.unique(pt[single & chosen], return_index=True)[1]
        idx = np.flatnonzero(single & chosen)[firsts]
        chosen[single] = False
        chosen[idx] = True
    return kf[chosen], pt[chosen]


def _octave_weights() -> np.ndarray:
    """(8,) probabilities of ORB's pyramid levels: more keypoints on the finer levels."""
    w = 1.2 ** -(2.0 * np.arange(8))
    return w / w.sum()
