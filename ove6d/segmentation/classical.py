"""The classical peer: support planes removed by RANSAC, the rest clustered by DBSCAN (Open3D).

What SD Mask R-CNN (Danielczuk et al. 2019) compared against on bins: the scene's largest
plane (the table) and further large planes square to it (tote walls) are fitted and removed,
points beyond the table (the floor) dropped, and the remaining points grouped by Euclidean
density clustering. Touching objects merge: the weakness the learned segmenter is measured
against.

Convention: depth is z-depth in metres (0 = no reading); labels as
:mod:`ove6d.segmentation.segmenter` (0 = not an object, 1..n by decreasing size).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ove6d.camera import Camera
from ove6d.config import check_fields
from ove6d.registration import import_open3d
from ove6d.segmentation.features import check_depth
from ove6d.segmentation.planes import sampled_points, support_planes


@dataclass(frozen=True)
class ClassicalConfig:
    stride: int = field(default=2, metadata={"help": "cluster every stride-th pixel"})
    plane_distance_m: float = field(default=0.006, metadata={
        "help": "RANSAC inlier distance of a support plane"})
    plane_min_share: float = field(default=0.08, metadata={
        "help": "a wall plane is removed when it holds this share of the points"})
    planes_max: int = field(default=4, metadata={"help": "support planes removed at most"})
    eps_m: float = field(default=0.008, metadata={"help": "DBSCAN neighbourhood radius"})
    min_points: int = field(default=8, metadata={"help": "DBSCAN core point neighbours"})
    min_pixels: int = field(default=60, metadata={
        "help": "smallest cluster kept, in full-resolution pixels of a 640×480 image"})

    def __post_init__(self) -> None:
        check_fields(self)
        if self.stride < 1 or self.planes_max < 1 or self.min_points < 1:
            raise ValueError("stride, planes_max and min_points must be >= 1")
        if not (self.plane_distance_m > 0 and self.eps_m > 0):
            raise ValueError("plane_distance_m and eps_m must be > 0")


def segment_classical(depth_m: np.ndarray, camera: Camera, config: ClassicalConfig | None = None,
                      seed: int = 0) -> np.ndarray:
    """(H, W) int32 instance labels of ``depth_m`` by support-plane removal
    (:func:`ove6d.segmentation.planes.support_planes`) and DBSCAN; deterministic for a given
    ``seed``."""
    config = config or ClassicalConfig()
    o3d = import_open3d()
    depth = check_depth(depth_m, camera)
    labels = np.zeros(camera.shape, dtype=np.int32)
    s = config.stride
    v, u, points = sampled_points(depth, camera, s)
    planes = support_planes(points, config.plane_distance_m, config.planes_max,
                            config.plane_min_share, seed)
    keep = np.ones(len(points), dtype=bool)
    for plane in planes:
        keep[plane.inliers] = False
    if planes:  # beyond the table, seen from the camera: the floor
        keep &= planes[0].height_m(points) > config.plane_distance_m
    remaining = np.flatnonzero(keep)
    if len(remaining) < config.min_points:
        return labels
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[remaining]))
    clusters = np.asarray(cloud.cluster_dbscan(config.eps_m, config.min_points))
    found = clusters >= 0
    if not found.any():
        return labels
    sizes = np.bincount(clusters[found])
    min_samples = config.min_pixels * depth.size / (640 * 480) / s ** 2
    order = [c for c in np.argsort(-sizes, kind="stable") if sizes[c] >= min_samples]
    rank = np.zeros(len(sizes) + 1, dtype=np.int32)
    rank[np.array(order, dtype=np.int64) + 1] = np.arange(1, len(order) + 1)
    sparse = np.zeros(((camera.height + s - 1) // s, (camera.width + s - 1) // s), np.int32)
    sparse[v[remaining] // s, u[remaining] // s] = rank[clusters + 1]
    full = np.repeat(np.repeat(sparse, s, axis=0), s, axis=1)[: camera.height, : camera.width]
    labels[:] = np.where(depth > 0, full, 0)
    return labels
