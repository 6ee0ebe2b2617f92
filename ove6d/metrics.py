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
"""BOP'19: MSSD correctness thresholds, fractions of the object diameter."""
MSPD_THRESHOLDS_PX = np.arange(5, 51, 5)
"""BOP'19: MSPD correctness thresholds in pixels at 640 px image width (scaled by width / 640)."""
VSD_DELTA_M = 0.015
"""BOP'19: VSD visibility tolerance δ (metres)."""
VSD_TAUS = np.arange(0.05, 0.51, 0.05)
"""BOP'19: VSD misalignment tolerances τ, fractions of the object diameter."""
VSD_THRESHOLDS = np.arange(0.05, 0.51, 0.05)
"""BOP'19: VSD correctness thresholds θ."""
SYMMETRY_STEP_D = 0.01
"""BOP'19: a continuous symmetry is discretised so that no surface point moves more than this
fraction of the diameter between neighbouring steps (:meth:`Symmetry.transforms`)."""
_CHUNK_POINTS = 50_000  # posed points held at once while searching the symmetries


def _max_symmetric_distance(R_est: np.ndarray, t_est: np.ndarray, R_gt: np.ndarray,
                            t_gt: np.ndarray, points: np.ndarray, symmetry: Symmetry | None,
                            K: np.ndarray | None) -> float:
    """``min_(S, s) max_x ‖f(R_est x + t_est) − f(R_gt (S x + s) + t_gt)‖`` over the
    symmetry transforms, with ``f`` the projection through ``K`` or the identity; the
    symmetries are searched in chunks so memory stays bounded for large models."""
    R_sym, t_sym = (symmetry or Symmetry.none()).transforms(SYMMETRY_STEP_D)
    R_gt, t_gt = np.asarray(R_gt, np.float64), np.asarray(t_gt, np.float64).reshape(3)
    estimated = _transform(points, R_est, t_est)
    points = np.asarray(points, dtype=np.float64)
    if K is not None:
        estimated = _project(estimated, K)
    best_sq = np.inf
    chunk = max(1, _CHUNK_POINTS // len(points))
    for i in range(0, len(R_sym), chunk):
        R = R_gt @ R_sym[i : i + chunk]  # (c, 3, 3)
        t = t_sym[i : i + chunk] @ R_gt.T + t_gt  # (c, 3)
        # (N, c, 3) in one matrix product: W[j, 3c + i] = R[c, i, j]
        posed = (points @ R.transpose(2, 0, 1).reshape(3, -1)).reshape(len(points), -1, 3) + t
        if K is not None:
            posed = _project(posed, K)
        diff = posed - estimated[:, None]
        best_sq = min(best_sq, float(np.einsum("nck,nck->nc", diff, diff).max(axis=0).min()))
    return float(np.sqrt(best_sq))


def mssd_error(R_est: np.ndarray, t_est: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray,
               points: np.ndarray, symmetry: Symmetry | None = None) -> float:
    """Maximum Symmetry-aware Surface Distance (BOP'19), metres:
    ``min_(S, s) max_x ‖(R_est x + t_est) − (R_gt (S x + s) + t_gt)‖`` over the object's
    symmetry transforms (a continuous axis discretised as BOP does, :data:`SYMMETRY_STEP_D`)."""
    return _max_symmetric_distance(R_est, t_est, R_gt, t_gt, points, symmetry, None)


def mspd_error(R_est: np.ndarray, t_est: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray,
               points: np.ndarray, K: np.ndarray, symmetry: Symmetry | None = None) -> float:
    """Maximum Symmetry-aware Projection Distance (BOP'19), pixels: as :func:`mssd_error`
    after projecting through ``K`` (3, 3). BOP scales its thresholds by ``width / 640``."""
    return _max_symmetric_distance(R_est, t_est, R_gt, t_gt, points, symmetry,
                                   np.asarray(K, dtype=np.float64))


def _project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixel coordinates (..., 2) of camera-frame points; inf for points not in front of the
    camera (a pose that puts the model behind the camera is infinitely far off in MSPD)."""
    uvw = points_cam @ np.asarray(K, dtype=np.float64).T
    z = uvw[..., 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(z > 0, uvw[..., :2] / z, np.inf)


def distance_image(depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Distance image (H, W): each pixel's distance from the camera centre to the point it
    sees, from a z-depth image (H, W) in metres (0 stays 0). Pixel ``(u, v)`` is column ``u``,
    row ``v`` with integer coordinates, as in the BOP toolkit.

    Convention: OpenCV pinhole ``K`` (3, 3); metres.
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"depth_m must have shape (H, W), got {depth.shape}")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must have shape (3, 3), got {K.shape}")
    u = (np.arange(depth.shape[1]) - K[0, 2]) / K[0, 0]
    v = (np.arange(depth.shape[0]) - K[1, 2]) / K[1, 1]
    return depth * np.sqrt(1.0 + u[None, :] ** 2 + v[:, None] ** 2)


def visible_mask(dist_test: np.ndarray, dist_model: np.ndarray, delta_m: float) -> np.ndarray:
    """BOP'19 visibility of a rendered model (H, W) bool: it renders there, and the test
    image is missing there or no more than ``delta_m`` in front of it (distance images)."""
    return (dist_model > 0) & ((dist_model - dist_test <= delta_m) | (dist_test == 0))


def vsd_errors(depth_test_m: np.ndarray, depth_est_m: np.ndarray, depth_gt_m: np.ndarray,
               K: np.ndarray, diameter_m: float, delta_m: float = VSD_DELTA_M,
               taus_d: np.ndarray = VSD_TAUS) -> np.ndarray:
    """Visible Surface Discrepancy as BOP'19 defines it, one error per tolerance τ (T,).

    The three depth images become distance images (:func:`distance_image`). The GT's visible
    surface is :func:`visible_mask`; the estimate's is its own visible mask plus every pixel
    that is visible in the GT and where the estimate renders. Over the union of the two, a
    pixel is wrong when only one of them is visible there, or their distances differ by
    ``τ · diameter_m`` or more. An empty union scores 1.

    Args:
        depth_test_m: (H, W) the observed z-depth image (0 = no reading).
        depth_est_m: (H, W) the object alone rendered at the estimated pose.
        depth_gt_m: (H, W) the object alone rendered at the true pose.
        K: (3, 3) intrinsics of the three images.
        diameter_m: the object's diameter; ``taus_d`` are fractions of it.
    """
    shapes = {np.shape(depth_test_m), np.shape(depth_est_m), np.shape(depth_gt_m)}
    if len(shapes) != 1:
        raise ValueError(f"vsd_errors: depth images differ in shape: {shapes}")
    if not diameter_m > 0:
        raise ValueError(f"vsd_errors: diameter_m must be > 0, got {diameter_m}")
    taus_d = np.atleast_1d(np.asarray(taus_d, dtype=np.float64))
    test, est, gt = (distance_image(d, K) for d in (depth_test_m, depth_est_m, depth_gt_m))
    visible_gt = visible_mask(test, gt, delta_m)
    visible_est = visible_mask(test, est, delta_m) | (visible_gt & (est > 0))
    union = int((visible_gt | visible_est).sum())
    if union == 0:
        return np.ones(len(taus_d))
    both = visible_gt & visible_est
    only_one = union - int(both.sum())
    misaligned = np.abs(gt[both] - est[both])[None, :] >= taus_d[:, None] * diameter_m
    return (misaligned.sum(axis=1) + only_one) / union


def recall(errors: np.ndarray, thresholds: np.ndarray | float) -> float:
    """Fraction of errors below each threshold, averaged over the thresholds (BOP's average
    recall). ``errors`` is (N,) or (N, T) (VSD: one error per τ, averaged over τ as well);
    NaN errors (no estimate) count as misses."""
    errors = np.asarray(errors, dtype=np.float64)
    if len(errors) == 0:
        return float("nan")
    errors = errors.reshape(len(errors), -1, 1)
    thresholds = np.atleast_1d(np.asarray(thresholds, dtype=np.float64)).reshape(1, 1, -1)
    return float((np.nan_to_num(errors, nan=np.inf) < thresholds).mean())
