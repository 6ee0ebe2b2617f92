"""Support planes of a tabletop depth image: the table, then walls square to it (RANSAC).

RANSAC in NumPy, seeded: plane hypotheses from point triples, scored on at most
``SCORE_POINTS`` of the points, the best refitted to its inliers by least squares.

The table is the largest plane of the scene; a further plane is a wall (a tote's) when it
holds a real share of the points and its normal is close to perpendicular to the table's.
Points beyond the table, seen from the camera (the floor), are left out of the walls' search.
The classical peer removes these planes before clustering; the learned segmenter takes the
object pixels that lie on them away from its instances (a foreground upsampled from a coarse
working image bleeds a few pixels onto the table around every object).

Convention: camera frame (OpenCV axes), metres; a plane holds the points ``x`` with
``normal·x + offset_m = 0`` and is oriented so that the camera's side is positive.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ove6d.camera import Camera
from ove6d.config import check_fields, check_range

WALL_COSINE = 0.3
"""A further support plane is a wall: its normal within ~17° of perpendicular to the table's."""
RANSAC_ITERATIONS = 200
SCORE_POINTS = 1024
"""Hypotheses are scored on at most this many points (bounded memory and time)."""


@dataclass(frozen=True)
class SupportPlane:
    """One support plane.

    Attributes:
        normal: (3,) unit normal, pointing to the camera's side. offset_m: the plane's offset.
        inliers: (m,) indices of the points (as given to :func:`support_planes`) on it.
    """

    normal: np.ndarray
    offset_m: float
    inliers: np.ndarray

    def height_m(self, points_m: np.ndarray) -> np.ndarray:
        """(n,) signed distance of ``points_m`` (n, 3) from the plane, > 0 on the camera's
        side."""
        return points_m @ self.normal + self.offset_m


def support_planes(points_m: np.ndarray, distance_m: float, planes_max: int, min_share: float,
                   seed: int = 0) -> list[SupportPlane]:
    """The table (first) and the walls among ``points_m`` (n, 3), at most ``planes_max``.

    Args:
        distance_m: RANSAC inlier distance. min_share: the share of all points a wall needs.
        seed: the RANSAC draws: the planes are the same for the same points and seed.
    """
    points_m = np.asarray(points_m, dtype=np.float64)
    planes: list[SupportPlane] = []
    rng = np.random.default_rng(seed)
    keep = np.ones(len(points_m), dtype=bool)
    for k in range(planes_max):
        remaining = np.flatnonzero(keep)
        fitted = _ransac_plane(points_m[remaining], distance_m, rng)
        if fitted is None:
            break
        normal, offset, inliers = fitted
        if k and (len(inliers) < min_share * len(points_m)
                  or abs(float(normal @ planes[0].normal)) > WALL_COSINE):
            break  # small, or not a wall: the tops of objects as high as each other
        plane = SupportPlane(normal, offset, remaining[inliers])
        planes.append(plane)
        keep[plane.inliers] = False
        if k == 0:  # beyond the table, seen from the camera: not a wall
            keep &= plane.height_m(points_m) > distance_m
    return planes


def _ransac_plane(points: np.ndarray, distance_m: float, rng: np.random.Generator
                  ) -> tuple[np.ndarray, float, np.ndarray] | None:
    """The plane (camera side positive) with the most inliers within ``distance_m``, refitted
    to them: ``(normal, offset, inlier indices)``; None for fewer than 3 points."""
    if len(points) < 3:
        return None
    scored = points if len(points) <= SCORE_POINTS else \
        points[rng.choice(len(points), SCORE_POINTS, replace=False)]
    a, b, c = (points[i] for i in rng.integers(0, len(points), (3, RANSAC_ITERATIONS)))
    normals = np.cross(b - a, c - a)
    length = np.linalg.norm(normals, axis=1)
    proper = length > 1e-12  # three distinct, non-collinear points
    if not proper.any():
        return None
    normals = normals[proper] / length[proper, None]
    offsets = -np.einsum("ij,ij->i", normals, a[proper])
    # Broadcast products, not a matrix product: BLAS threads would spin beside torch's.
    heights = (scored[:, :1] * normals[:, 0] + scored[:, 1:2] * normals[:, 1]
               + scored[:, 2:] * normals[:, 2] + offsets)
    counts = (np.abs(heights) <= distance_m).sum(axis=0)
    best = int(np.argmax(counts))
    inliers = np.flatnonzero(np.abs(points @ normals[best] + offsets[best]) <= distance_m)
    if len(inliers) >= 3:  # least squares: the inliers' centroid and least-variance axis
        centroid = points[inliers].mean(axis=0)
        normal = np.linalg.svd(points[inliers] - centroid, full_matrices=False)[2][2]
        offset = -float(normal @ centroid)
        refitted = np.flatnonzero(np.abs(points @ normal + offset) <= distance_m)
        if len(refitted) >= len(inliers):
            normals[best], offsets[best], inliers = normal, offset, refitted
    normal, offset = normals[best], float(offsets[best])
    side = np.sign(offset) or 1.0  # the camera (origin) gives normal·0 + offset = offset
    return side * normal, side * offset, inliers


def sampled_points(depth_m: np.ndarray, camera: Camera, stride: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every ``stride``-th pixel's reading (depth > 0) back-projected: ``(v, u, points_m)``,
    rows, columns and (n, 3) camera-frame points."""
    v, u = np.nonzero(depth_m[::stride, ::stride] > 0)
    v, u = v * stride, u * stride
    return v, u, _points(depth_m, camera, v, u)


@dataclass(frozen=True)
class SupportConfig:
    """How the learned segmenter's instances are cleared of the support planes' pixels."""

    clearance_m: float = field(default=0.004, metadata={
        "help": "instance pixels this close to a support plane (or beyond the table) are the "
                "plane's (0: keep them)"})
    stride: int = field(default=8, metadata={"help": "fit the planes to every stride-th pixel"})
    distance_m: float = field(default=0.006, metadata={"help": "RANSAC inlier distance"})
    planes_max: int = field(default=4, metadata={"help": "support planes at most"})
    min_share: float = field(default=0.08, metadata={
        "help": "share of the points a wall needs"})
    background_share: float = field(default=0.6, metadata={
        "help": "a plane is a support only where this share of its pixels are not objects "
                "to the network (a large flat object face is not the table)"})

    def __post_init__(self) -> None:
        check_fields(self)
        check_range(self, "clearance_m", 0.0, None)
        check_range(self, "distance_m", 0.0, None, low_open=True)
        check_range(self, "min_share", 0.0, 1.0)
        check_range(self, "background_share", 0.0, 1.0)
        if self.stride < 1 or self.planes_max < 1:
            raise ValueError(f"stride and planes_max must be >= 1, got {self.stride}, "
                             f"{self.planes_max}")


def support_pixels(labels: np.ndarray, depth_m: np.ndarray, camera: Camera,
                   config: SupportConfig, seed: int = 0) -> np.ndarray:
    """(H, W) bool: the object pixels of ``labels`` that lie on a support plane of
    ``depth_m`` (within ``clearance_m``; at or beyond the table), for the planes whose
    sampled pixels are mostly background in ``labels``."""
    on = np.zeros(labels.shape, dtype=bool)
    if config.clearance_m == 0:
        return on
    v, u, points = sampled_points(depth_m, camera, config.stride)
    planes = support_planes(points, config.distance_m, config.planes_max, config.min_share, seed)
    supports = [(k, p) for k, p in enumerate(planes)
                if np.mean(labels[v[p.inliers], u[p.inliers]] == 0) >= config.background_share]
    if not supports:
        return on
    rows, cols = np.nonzero((labels > 0) & (depth_m > 0))
    objects = _points(depth_m, camera, rows, cols)
    hit = np.zeros(len(rows), dtype=bool)
    for k, plane in supports:
        height = plane.height_m(objects)
        hit |= (height <= config.clearance_m) if k == 0 else \
            (np.abs(height) <= config.clearance_m)
    on[rows[hit], cols[hit]] = True
    return on


def _points(depth_m: np.ndarray, camera: Camera, v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(n, 3) camera-frame points of the pixels ``(v, u)`` (rows, columns) of ``depth_m``."""
    return camera.pixel_rays(np.stack([u, v], axis=1)) * depth_m[v, u][:, None]
