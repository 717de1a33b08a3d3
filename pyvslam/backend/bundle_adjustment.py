"""Local bundle adjustment of a keyframe window with GTSAM: the only module that imports gtsam.

The window comes in and goes out as numpy arrays (:class:`BAProblem`, :class:`BAResult`); gtsam
types and exceptions never cross this module's boundary.

What happens to a window, in order:

1. *Gating.* Observations that are already far off at the initial estimate (reprojection error
   above ``gate_px * sigma``), behind their camera or non-finite are dropped; then points left
   with fewer than two observing keyframes are dropped. LM (and iSAM2) break on unchecked gross
   outliers and on single-view points, whose depth is unconstrained.
2. *Graph.* One ``GenericProjectionFactorCal3_S2`` per kept observation, with a Huber kernel on
   the whitened residual; the fixed keyframes are held by ``NonlinearEquality`` constraints,
   which pin the gauge (and, with two or more, the monocular scale).
3. *Optimization.* Levenberg-Marquardt for at most ``max_iterations`` iterations.
4. *Classification.* Every observation's chi2 (whitened squared error) is computed at the
   result; those above ``chi2_threshold`` or behind the camera are outliers.

Keys are plain integers (pose ``i`` is key ``i``, point ``j`` is key ``M + j``) so that the
factors can be inserted in bulk, one call per (keyframe, sigma) group, instead of one Python
call per observation.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import gtsam
import numpy as np

from ..geometry import CHI2_2DOF, project

log = logging.getLogger(__name__)

_ERROR_TOL = 1e-5  # LM stops when the error drops by less than this, relatively or absolutely


@dataclass(frozen=True)
class BAProblem:
    """A local window. Pixels are undistorted (ideal pinhole) coordinates.

    Attributes:
        K: (3, 3) float64 camera matrix, pixels.
        T_world_cam: (M, 4, 4) float64 initial keyframe poses (camera-to-world), metres.
        fixed: (M,) bool, the anchors held fixed (the gauge: at least one; for monocular two
            or more also fix the scale).
        points_xyz: (P, 3) float64 initial world points, metres.
        obs_kf: (O,) integer index into the M poses.
        obs_point: (O,) integer index into the P points.
        obs_uv: (O, 2) float64 measured pixels.
        obs_sigma: (O,) float64 pixel standard deviation (ORB: ``scale_factor ** octave``).

    Raises:
        ValueError: on a wrong shape or dtype, an index out of range, a non-finite value, a
            non-positive sigma or focal length, or no fixed keyframe.
    """

    K: np.ndarray
    T_world_cam: np.ndarray
    fixed: np.ndarray
    points_xyz: np.ndarray
    obs_kf: np.ndarray
    obs_point: np.ndarray
    obs_uv: np.ndarray
    obs_sigma: np.ndarray

    def __post_init__(self) -> None:
        m = _shape_of(self.T_world_cam, "T_world_cam", (None, 4, 4), np.float64)[0]
        p = _shape_of(self.points_xyz, "points_xyz", (None, 3), np.float64)[0]
        o = _shape_of(self.obs_uv, "obs_uv", (None, 2), np.float64)[0]
        _shape_of(self.K, "K", (3, 3), np.float64)
        _shape_of(self.fixed, "fixed", (m,), np.bool_)
        _shape_of(self.obs_sigma, "obs_sigma", (o,), np.float64)
        for name, size in (("obs_kf", m), ("obs_point", p)):
            index = getattr(self, name)
            _shape_of(index, name, (o,), np.integer)
            if o and (index.min() < 0 or index.max() >= size):
                raise ValueError(
                    f"BAProblem.{name} holds indices in [{index.min()}, {index.max()}], "
                    f"expected [0, {size - 1}]"
                )
        for name in ("K", "T_world_cam", "points_xyz", "obs_uv", "obs_sigma"):
            bad = ~np.isfinite(getattr(self, name))
            if bad.any():
                raise ValueError(f"BAProblem.{name} holds {int(bad.sum())} non-finite values")
        if not np.allclose(self.T_world_cam[:, 3], [0.0, 0.0, 0.0, 1.0]):
            raise ValueError("BAProblem.T_world_cam: every pose's last row must be [0, 0, 0, 1]")
        if self.K[0, 0] <= 0 or self.K[1, 1] <= 0:
            raise ValueError(f"BAProblem.K has focal lengths {self.K[0, 0]}, {self.K[1, 1]}, expected > 0")
        if o and self.obs_sigma.min() <= 0:
            raise ValueError(f"BAProblem.obs_sigma has minimum {self.obs_sigma.min()}, expected > 0")
        if m and not self.fixed.any():
            raise ValueError("BAProblem.fixed holds no True: at least one anchor must fix the gauge")


@dataclass(frozen=True)
class BAResult:
    """The optimized window.

    Attributes:
        T_world_cam: (M, 4, 4) float64 optimized poses; fixed ones (and keyframes that kept no
            observation) are the input values, bit for bit.
        points_xyz: (P, 3) float64 optimized points; points gated out keep their input value.
        obs_inlier: (O,) bool, kept in the graph and chi2 (whitened squared error) below the
            threshold, with positive depth, after optimization.
        obs_in_graph: (O,) bool, entered the graph (passed the gate).
        obs_outlier: (O,) bool, to be removed from the map: gated out for its error, depth or
            value, or in the graph and not an inlier after optimization. An observation left
            out only because its point had a single view in the window is neither.
        point_valid: (P,) bool, entered the graph and has >= 2 inlier observations.
        initial_error: total (robust) graph error before optimization (NaN when skipped).
        final_error: total (robust) graph error after optimization (NaN when skipped).
        iterations: LM iterations run (0 when nothing was optimized).
    """

    T_world_cam: np.ndarray
    points_xyz: np.ndarray
    obs_inlier: np.ndarray
    obs_in_graph: np.ndarray
    obs_outlier: np.ndarray
    point_valid: np.ndarray
    initial_error: float
    final_error: float
    iterations: int


def _shape_of(array: object, name: str, shape: tuple, dtype: type) -> tuple[int, ...]:
    """Check one BAProblem field's type, shape (None = any length) and dtype; its shape."""
    if not isinstance(array, np.ndarray):
        raise ValueError(f"BAProblem.{name} is a {type(array).__name__}, expected a numpy array")
    if array.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, array.shape)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"BAProblem.{name} has shape {array.shape}, expected {want}")
    if not np.issubdtype(array.dtype, dtype):
        raise ValueError(f"BAProblem.{name} has dtype {array.dtype}, expected {np.dtype(dtype).name}")
    return array.shape


def reprojection(
    K: np.ndarray, T_world_cam: np.ndarray, points_xyz: np.ndarray, obs_kf: np.ndarray,
    obs_point: np.ndarray, obs_uv: np.ndarray, obs_sigma: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Whitened squared reprojection error and depth of every observation.

    Args:
        K: (3, 3) camera matrix.
        T_world_cam: (M, 4, 4) camera-to-world poses.
        points_xyz: (P, 3) world points.
        obs_kf, obs_point: (O,) indices into the poses and points.
        obs_uv: (O, 2) measured pixels.
        obs_sigma: (O,) pixel standard deviations.

    Returns:
        chi2: (O,) squared pixel error over sigma squared (inf where the depth is not positive).
        depth: (O,) z of the point in the observing camera, metres.
    """
    R_cw = np.transpose(T_world_cam[:, :3, :3], (0, 2, 1))
    t_cw = -np.einsum("mij,mj->mi", R_cw, T_world_cam[:, :3, 3])
    p_cam = np.einsum("oij,oj->oi", R_cw[obs_kf], points_xyz[obs_point]) + t_cw[obs_kf]
    uv, depth = project(K, p_cam)
    with np.errstate(invalid="ignore"):
        chi2 = ((uv[:, 0] - obs_uv[:, 0]) ** 2 + (uv[:, 1] - obs_uv[:, 1]) ** 2) / obs_sigma**2
    chi2 = np.where((depth > 0) & np.isfinite(chi2), chi2, np.inf)
    return chi2, depth


def _chi2(problem: BAProblem, T_world_cam: np.ndarray, points_xyz: np.ndarray) -> np.ndarray:
    """(O,) whitened squared reprojection errors of the problem's observations at an estimate."""
    return reprojection(
        problem.K, T_world_cam, points_xyz, problem.obs_kf, problem.obs_point,
        problem.obs_uv, problem.obs_sigma,
    )[0]


def _gate(problem: BAProblem, gate_px: float) -> tuple[np.ndarray, np.ndarray]:
    """(keep, gross): (O,) bool each, the observations allowed into the graph and those that
    are gross errors.

    An observation must be finite, in front of its camera and within ``gate_px * sigma`` of its
    measurement at the initial estimate (else it is gross), and its point must keep at least
    two observing keyframes after that (two observations from one keyframe do not fix a depth;
    such an observation is left out of the graph, but is no error).
    """
    gross = ~(_chi2(problem, problem.T_world_cam, problem.points_xyz) <= gate_px**2)
    n_points, n_kf = len(problem.points_xyz), len(problem.T_world_cam)
    pairs = np.unique(problem.obs_point[~gross] * n_kf + problem.obs_kf[~gross])
    views = np.bincount(pairs // n_kf, minlength=n_points)
    return ~gross & (views[problem.obs_point] >= 2), gross


def _build(
    problem: BAProblem, keep: np.ndarray, huber_px: float
) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The factor graph and initial values of the gated observations.

    One noise model per distinct sigma and one bulk insert per (keyframe, sigma) group keep
    the Python-side cost to a few dozen calls, whatever the number of observations.
    """
    m = len(problem.T_world_cam)
    fx, fy, s, cx, cy = (problem.K[0, 0], problem.K[1, 1], problem.K[0, 1], problem.K[0, 2],
                         problem.K[1, 2])
    calibration = gtsam.Cal3_S2(fx, fy, s, cx, cy)
    huber = gtsam.noiseModel.mEstimator.Huber.Create(huber_px)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()

    kf, point = problem.obs_kf[keep], problem.obs_point[keep]
    sigmas, sigma_id = np.unique(problem.obs_sigma[keep], return_inverse=True)
    models = [gtsam.noiseModel.Robust.Create(huber, gtsam.noiseModel.Isotropic.Sigma(2, float(s)))
              for s in sigmas]
    group = kf * len(sigmas) + sigma_id
    order = np.argsort(group, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(group[order]) != 0])
    uv_t = problem.obs_uv[keep].T
    for begin, end in zip(starts, np.r_[starts[1:], len(order)]):
        rows = order[begin:end]
        i, sid = divmod(int(group[rows[0]]), len(sigmas))
        gtsam.utilities.insertProjectionFactors(
            graph, i, (point[rows] + m).astype(np.float64), np.ascontiguousarray(uv_t[:, rows]),
            models[sid], calibration,
        )

    for i in np.unique(kf):
        pose = gtsam.Pose3(problem.T_world_cam[i])
        values.insert(int(i), pose)
        if problem.fixed[i]:
            graph.add(gtsam.NonlinearEqualityPose3(int(i), pose))
    for j in np.unique(point):
        values.insert(int(j) + m, problem.points_xyz[j])
    return graph, values


_OPTIMIZERS = {
    "lm": (gtsam.LevenbergMarquardtParams, gtsam.LevenbergMarquardtOptimizer),
    "dogleg": (gtsam.DoglegParams, gtsam.DoglegOptimizer),
    "gauss-newton": (gtsam.GaussNewtonParams, gtsam.GaussNewtonOptimizer),
}


def _optimize(
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    max_iterations: int,
    method: str = "lm",
    linear_solver: str = "SEQUENTIAL_CHOLESKY",
) -> tuple[gtsam.Values, int, float, float]:
    """Run the optimizer; returns the values, iterations, and the error before and after.

    ``method`` and ``linear_solver`` exist for benchmarks/bench_ba.py, which compares them;
    the defaults are the measured best. Sequential Cholesky was 2-3x faster than gtsam's
    default multifrontal one on the benchmark window (many 3-dof points, a few poses).
    """
    params_type, optimizer_type = _OPTIMIZERS[method]
    params = params_type()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(_ERROR_TOL)
    params.setAbsoluteErrorTol(_ERROR_TOL)
    params.setLinearSolverType(linear_solver)
    optimizer = optimizer_type(graph, values, params)
    initial = graph.error(values)
    result = optimizer.optimize()
    return result, optimizer.iterations(), initial, graph.error(result)


def _read_back(
    problem: BAProblem, keep: np.ndarray, result: gtsam.Values
) -> tuple[np.ndarray, np.ndarray]:
    """Optimized poses and points as arrays; fixed or absent ones are the input arrays' values."""
    T = problem.T_world_cam.copy()
    X = problem.points_xyz.copy()
    kf_in = np.unique(problem.obs_kf[keep])  # ascending, as gtsam sorts Pose3 values by key
    poses = gtsam.utilities.extractPose3(result)
    T[kf_in, :3, :3] = poses[:, :9].reshape(-1, 3, 3)
    T[kf_in, :3, 3] = poses[:, 9:]
    T[problem.fixed] = problem.T_world_cam[problem.fixed]
    X[np.unique(problem.obs_point[keep])] = gtsam.utilities.extractPoint3(result)
    return T, X


def _classify(
    problem: BAProblem, keep: np.ndarray, T: np.ndarray, X: np.ndarray, chi2_threshold: float
) -> tuple[np.ndarray, np.ndarray]:
    """(O,) inlier observations and (P,) valid points at an estimate."""
    inlier = keep & (_chi2(problem, T, X) < chi2_threshold)
    n_kf = len(T)
    pairs = np.unique(problem.obs_point[inlier] * n_kf + problem.obs_kf[inlier])
    views = np.bincount(pairs // n_kf, minlength=len(X))
    return inlier, views >= 2


def bundle_adjust(
    problem: BAProblem,
    *,
    huber_px: float = 2.0,
    max_iterations: int = 10,
    chi2_threshold: float = CHI2_2DOF,
    gate_px: float = 8.0,
) -> BAResult:
    """Optimize a keyframe window's non-fixed poses and its points.

    Args:
        problem: the window (see :class:`BAProblem`).
        huber_px: Huber threshold on the whitened residual, in pixels at sigma 1 (an octave-k
            observation switches to the linear regime at ``huber_px * sigma_k`` pixels).
        max_iterations: LM iteration cap.
        chi2_threshold: whitened squared error above which an observation is an outlier after
            optimization (5.991: 95 % of a 2-dof chi2, as ORB-SLAM).
        gate_px: observations further than ``gate_px * sigma`` pixels at the initial estimate
            never enter the graph.

    Returns:
        The optimized window. When nothing survives gating, or gtsam fails (an indeterminate
        system), the input estimate is returned with its inliers computed as it stands, and a
        warning is logged: a failed window is a counted event for the caller, not an exception.
    """
    keep, gross = _gate(problem, gate_px)
    if not keep.any():
        log.warning("bundle adjustment skipped: no observation survived gating (%d given)",
                    len(keep))
        return _unchanged(problem, keep, gross, chi2_threshold)
    try:
        graph, values = _build(problem, keep, huber_px)
        result, iterations, initial, final = _optimize(graph, values, max_iterations)
        T, X = _read_back(problem, keep, result)
    except RuntimeError as exc:  # gtsam reports every failure as a RuntimeError subclass
        log.warning("bundle adjustment failed, window left unchanged: %s", exc)
        return _unchanged(problem, keep, gross, chi2_threshold)
    inlier, valid = _classify(problem, keep, T, X, chi2_threshold)
    log.debug("BA: %d/%d obs kept, %d inliers, error %.1f -> %.1f in %d iterations",
              keep.sum(), len(keep), inlier.sum(), initial, final, iterations)
    return BAResult(T, X, inlier, keep, _outliers(keep, gross, inlier), valid, float(initial),
                    float(final), int(iterations))


def _outliers(keep: np.ndarray, gross: np.ndarray, inlier: np.ndarray) -> np.ndarray:
    """(O,) the observations to remove: gross, or in the graph and not an inlier."""
    return ~inlier


def _unchanged(
    problem: BAProblem, keep: np.ndarray, gross: np.ndarray, chi2_threshold: float
) -> BAResult:
    """The input estimate as a result, with its inliers classified where it stands."""
    T, X = problem.T_world_cam.copy(), problem.points_xyz.copy()
    inlier, valid = _classify(problem, keep, T, X, chi2_threshold)
    return BAResult(T, X, inlier, keep, _outliers(keep, gross, inlier), valid, float("nan"),
                    float("nan"), 0)
