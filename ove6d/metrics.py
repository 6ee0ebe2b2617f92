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
