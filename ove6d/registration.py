"""Rigid registration of observed depth points to an object model, with Open3D.

Convention: points are (N, 3) metres; model points and normals are in the object frame;
poses are object-to-camera ``(R (3, 3), t (3,))``.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from types import ModuleType

import numpy as np
from scipy.spatial import cKDTree


def import_open3d() -> ModuleType:
    """``import open3d``, supplying the ``libusb-1.0.so.0`` its Linux wheels link against from
    the ``libusb-package`` wheel when the system has none (headless servers, containers), and
    limited to one thread (``open3d.utility.set_max_threads(1)``, process-wide).

    One thread makes Open3D reproducible: its parallel reductions (ICP's normal equations) add
    in an order that changes run to run, so two identical runs differed in the last digits of
    77 of 600 ICP results of a dense bench, and an argmin over such results can then pick
    another start. Our calls are small (at most 600 observed points), and one thread was also
    faster: 2.4 s against 3.0 s for those 600 calls on 2 cores."""
    try:
        import open3d
    except ImportError as exc:
        if "libusb" not in str(exc):
            raise
        import libusb_package

        ctypes.CDLL(str(libusb_package.get_library_path()))  # satisfies the soname
        import open3d
    open3d.utility.set_verbosity_level(open3d.utility.VerbosityLevel.Error)
    open3d.utility.set_max_threads(1)
    return open3d


def refine_pose_icp(observed_points: np.ndarray, model_points: np.ndarray,
                    model_normals: np.ndarray, R: np.ndarray, t: np.ndarray,
                    max_distances_m: Sequence[float], iterations: int = 30,
                    max_shift_m: float = np.inf, min_points: int = 10
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Point-to-plane ICP of camera-frame ``observed_points`` (N, 3) onto the model surface
    posed at ``(R, t)``, one run per correspondence distance (coarse to fine).

    Only model points whose normals face the camera take part (the back of an object is never
    observed). Returns the corrected pose; the input pose when either side has fewer than
    ``min_points`` points or when ICP moved the object's origin by more than ``max_shift_m``
    (point-to-plane slides freely along flat or cylindrical surfaces seen from few sides).
    """
    o3d = import_open3d()
    observed = np.asarray(observed_points, dtype=np.float64).reshape(-1, 3)
    points_cam = np.asarray(model_points, dtype=np.float64) @ R.T + t
    normals_cam = np.asarray(model_normals, dtype=np.float64) @ R.T
    facing = np.einsum("ij,ij->i", points_cam, normals_cam) < 0
    if len(observed) < min_points or facing.sum() < min_points:
        return R, t
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(observed))
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_cam[facing]))
    target.normals = o3d.utility.Vector3dVector(normals_cam[facing])
    method = o3d.pipelines.registration.TransformationEstimationPointToPlane()
    criteria = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=iterations)
    T = np.eye(4)
    for distance in max_distances_m:
        T = o3d.pipelines.registration.registration_icp(source, target, float(distance), T,
                                                        method, criteria).transformation
    # T maps observed points onto the posed model: the object sits at T⁻¹ · (R, t).
    T_inv = np.linalg.inv(T)
    t_new = T_inv[:3, :3] @ t + T_inv[:3, 3]
    if not np.linalg.norm(t_new - t) <= max_shift_m:
        return R, t
    return T_inv[:3, :3] @ R, t_new


def refine_object_pose(observed_points: np.ndarray, surface: tuple[np.ndarray, np.ndarray],
                       diameter_m: float, R: np.ndarray, t: np.ndarray, iterations: int = 30,
                       max_points: int = 600) -> tuple[np.ndarray, np.ndarray]:
    """The ICP every method of ours runs on an object: at most ``max_points`` observed points
    (an even subsample), correspondence distances 0.2·d then 0.05·d, and a refinement that
    moves the origin more than 0.5·d rejected (:func:`refine_pose_icp`).

    Args:
        observed_points: (N, 3) camera-frame points of the target.
        surface: model surface samples and their normals, (M, 3) each, object frame.
        diameter_m: the object's diameter d.
    """
    observed = np.asarray(observed_points, dtype=np.float64).reshape(-1, 3)
    if len(observed) > max_points:
        observed = observed[(np.arange(max_points) * (len(observed) / max_points)).astype(int)]
    return refine_pose_icp(observed, *surface, R, t, (0.2 * diameter_m, 0.05 * diameter_m),
                           iterations, max_shift_m=0.5 * diameter_m)


def _cloud(o3d: ModuleType, points: np.ndarray, normals: np.ndarray | None = None):
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    if normals is not None:
        cloud.normals = o3d.utility.Vector3dVector(np.asarray(normals, np.float64))
    return cloud


def camera_facing_normals(points_m: np.ndarray, radius_m: float,
                          at_m: np.ndarray | None = None, max_neighbours: int = 30
                          ) -> np.ndarray:
    """(M, 3) unit normals at camera-frame points ``at_m`` (M, 3; default: ``points_m``
    itself) from their ``max_neighbours`` nearest of ``points_m`` (N, 3) within ``radius_m``
    (the least-variance direction of those neighbours), each turned towards the camera at the
    origin; a point with fewer than 3 neighbours faces the camera. Normals of a few sampled
    points need no normals of the whole cloud."""
    points = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    at = points if at_m is None else np.asarray(at_m, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0 or len(at) == 0:
        return -at / np.maximum(np.linalg.norm(at, axis=1, keepdims=True), 1e-12)
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)  # built fast, used once
    distance, index = tree.query(at, k=min(max_neighbours, len(points)),
                                 distance_upper_bound=radius_m)
    distance, index = distance.reshape(len(at), -1), index.reshape(len(at), -1)
    found = np.isfinite(distance)
    neighbours = points[np.where(found, index, 0)] * found[..., None]
    count = found.sum(axis=1)
    mean = neighbours.sum(axis=1) / np.maximum(count, 1)[:, None]
    spread = (neighbours - mean[:, None]) * found[..., None]
    normals = np.linalg.eigh(np.einsum("mki,mkj->mij", spread, spread))[1][:, :, 0]
    normals = np.where((count >= 3)[:, None], normals, -at)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    away = np.einsum("ij,ij->i", normals, at) > 0  # facing away from the origin
    normals[away] *= -1.0
    return normals


def fpfh_ransac_pose(observed_points: np.ndarray, model_points: np.ndarray,
                     model_normals: np.ndarray, voxel_m: float, seed: int = 0,
                     max_iterations: int = 100_000) -> tuple[np.ndarray, np.ndarray]:
    """The classic depth-only global registration: FPFH features on voxel-downsampled model and
    observed clouds, matched by RANSAC (edge-length and distance checks), giving the model's
    pose in the camera frame ``(R, t)``. Seeded through Open3D's random generator."""
    o3d = import_open3d()
    o3d.utility.random.seed(seed)
    reg = o3d.pipelines.registration
    down = np.asarray(_cloud(o3d, observed_points).voxel_down_sample(voxel_m).points)
    observed = _cloud(o3d, down, camera_facing_normals(down, 2 * voxel_m))
    model = _cloud(o3d, model_points, model_normals).voxel_down_sample(voxel_m)
    search = o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel_m, max_nn=100)
    result = reg.registration_ransac_based_on_feature_matching(
        model, observed, reg.compute_fpfh_feature(model, search),
        reg.compute_fpfh_feature(observed, search), True, 1.5 * voxel_m,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
         reg.CorrespondenceCheckerBasedOnDistance(1.5 * voxel_m)],
        reg.RANSACConvergenceCriteria(max_iterations, 0.999))
    T = np.asarray(result.transformation)
    return T[:3, :3].copy(), T[:3, 3].copy()
