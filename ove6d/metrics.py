"""Pose errors as the BOP toolkit defines them.

Convention: poses are object-to-camera ``(R (3, 3), t (3,))`` in metres; model points (N, 3)
are in the object frame, metres; errors are in metres (distances) or radians (angles).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ove6d.symmetry import Symmetry


def _transform(points: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"model points must have shape (N>0, 3), got {points.shape}")
    return points @ np.asarray(R, dtype=np.float64).T + np.asarray(t, dtype=np.float64).reshape(3)


def add_error(R_est: np.ndarray, t_est: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray,
              points: np.ndarray) -> float:
    """ADD: mean distance between corresponding model points under the two poses."""
    diff = _transform(points, R_est, t_est) - _transform(points, R_gt, t_gt)
    return float(np.linalg.norm(diff, axis=1).mean())


def adds_error(R_est: np.ndarray, t_est: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray,
               points: np.ndarray) -> float:
    """ADD-S (ADI): mean distance from each GT-posed point to the closest estimate-posed one."""
    estimated = _transform(points, R_est, t_est)
    distances, _ = cKDTree(estimated).query(_transform(points, R_gt, t_gt), k=1)
    return float(np.mean(distances))


def add_or_adds_error(R_est: np.ndarray, t_est: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray,
                      points: np.ndarray, symmetry: Symmetry) -> float:
    """ADD-S for objects with any symmetry, ADD otherwise (the LINEMOD "ADD(-S)" convention)."""
    error = adds_error if symmetry.kind != "none" else add_error
    return error(R_est, t_est, R_gt, t_gt, points)


def translation_error(t_est: np.ndarray, t_gt: np.ndarray) -> float:
    """Euclidean distance between translations."""
    return float(np.linalg.norm(np.asarray(t_est, float).reshape(3) - np.asarray(t_gt, float)))


def rotation_error(R_est: np.ndarray, R_gt: np.ndarray, symmetry: Symmetry | None = None) -> float:
    """Angle of ``R_est⁻¹ R_gt`` in radians, the smallest over the object's symmetries."""
    symmetry = symmetry or Symmetry.none()
    return float(symmetry.rotation_errors(np.asarray(R_est)[None], np.asarray(R_gt)[None])[0])


MSSD_THRESHOLDS = np.arange(0.05, 0.51, 0.05)
"""BOP: MSSD recall thresholds, fractions of the object diameter."""
MSPD_THRESHOLDS_PX = np.arange(5, 51, 5)
"""BOP: MSPD recall thresholds in pixels at 640 px image width (scaled by width / 640)."""


def mssd_error(R_est: np.ndarray, t_est: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray,
               points: np.ndarray, symmetry: Symmetry | None = None,
               continuous_steps: int = 72) -> float:
    """Maximum Symmetry-aware Surface Distance: ``min_S max_x ‖P_est x − P_gt S x‖`` (metres),
    S over the object's symmetries (a continuous axis sampled every 360°/steps)."""
    group = (symmetry or Symmetry.none()).rotations(continuous_steps)
    estimated = _transform(points, R_est, t_est)
    return float(min(np.linalg.norm(estimated - _transform(points, R_gt @ S, t_gt), axis=1).max()
                     for S in group))


def mspd_error(R_est: np.ndarray, t_est: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray,
               points: np.ndarray, K: np.ndarray, symmetry: Symmetry | None = None,
               continuous_steps: int = 72) -> float:
    """Maximum Symmetry-aware Projection Distance (pixels): as :func:`mssd_error` after
    projecting through ``K`` (3, 3)."""
    group = (symmetry or Symmetry.none()).rotations(continuous_steps)
    estimated = _project(_transform(points, R_est, t_est), K)
    return float(min(np.linalg.norm(estimated - _project(_transform(points, R_gt @ S, t_gt), K),
                                    axis=1).max() for S in group))


def _project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    uvw = points_cam @ np.asarray(K, dtype=np.float64).T
    return uvw[:, :2] / uvw[:, 2:3]


def vsd_error(depth_test_m: np.ndarray, depth_est_m: np.ndarray, depth_gt_m: np.ndarray,
              delta_m: float = 0.015, tau_m: float = 0.02) -> float:
    """Visible Surface Discrepancy (BOP): over the union of the estimated and GT *visible*
    object surfaces, the fraction of pixels where only one is visible or their rendered depths
    differ by ``tau_m`` or more. Visibility of a rendering: it has depth, and the test image
    has none there or is no more than ``delta_m`` in front of it.

    Args:
        depth_test_m: (H, W) the observed depth image (0 = no reading).
        depth_est_m, depth_gt_m: (H, W) the object alone rendered at the estimated / true pose.
    """
    test = np.asarray(depth_test_m, dtype=np.float64)
    shapes = {np.shape(depth_test_m), np.shape(depth_est_m), np.shape(depth_gt_m)}
    if len(shapes) != 1:
        raise ValueError(f"vsd_error: depth images differ in shape: {shapes}")

    def visible(render: np.ndarray) -> np.ndarray:
        render = np.asarray(render, dtype=np.float64)
        return (render > 0) & ((test <= 0) | (render - test <= delta_m))

    est, gt = np.asarray(depth_est_m, np.float64), np.asarray(depth_gt_m, np.float64)
    visible_est, visible_gt = visible(est), visible(gt)
    union = visible_est | visible_gt
    if not union.any():
        return 1.0
    both = visible_est & visible_gt
    wrong = union & ~(both & (np.abs(est - gt) < tau_m))
    return float(wrong.sum() / union.sum())


def recall(errors: np.ndarray, thresholds: np.ndarray | float) -> float:
    """Fraction of errors below each threshold, averaged over the thresholds (BOP's average
    recall); NaN errors (no estimate) count as misses."""
    errors = np.asarray(errors, dtype=np.float64).reshape(-1, 1)
    if len(errors) == 0:
        return float("nan")
    thresholds = np.atleast_1d(np.asarray(thresholds, dtype=np.float64)).reshape(1, -1)
    return float((np.nan_to_num(errors, nan=np.inf) < thresholds).mean())
