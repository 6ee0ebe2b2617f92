"""Query preprocessing shared by training views, codebook views and real queries.

From a depth image and an object mask: the median depth ``d_c``, the mask centre, the initial
location ``t_init = K⁻¹ [c_x, c_y, 1] · d_c``, then a zoomed crop seen by a *virtual camera* that
looks straight at ``t_init`` (rotated by ``R_ray``) with a focal proportional to the distance,
so an object's apparent size depends on its diameter alone (LatentFusion-style). The crop
holds ``(z_med - z) / diameter + 1`` on object pixels (nearer is larger, about 0.5-1.5) and 0 on
the background, where ``z`` is depth along the virtual camera's axis and ``z_med`` its median.

Convention: the mask centre is the centroid of the mask pixels (not the bounding-box centre
of the paper): a centroid turns with the object under an in-plane rotation, a box centre does
not, so in-plane-rotated views stay exact rotations of each other. A rotation estimated in the
virtual camera maps to the real camera as ``R_obj2cam = R_ray @ R_virtual``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from ove6d.camera import Camera

BACKGROUND = 0.0
OFFSET = 1.0


@dataclass(frozen=True)
class Crop:
    """A preprocessed view.

    Attributes:
        image: (S, S) float32 normalised depth crop (see module docstring).
        mask: (S, S) bool, object pixels of the crop.
        t_init_m: (3,) initial object location in the real camera, metres.
        R_ray: (3, 3) rotation of the virtual camera in the real camera frame.
        median_depth_m: ``d_c``.
        camera: the virtual camera (size S, isotropic focal, centred principal point).
    """

    image: np.ndarray
    mask: np.ndarray
    t_init_m: np.ndarray
    R_ray: np.ndarray
    median_depth_m: float
    camera: Camera


def ray_rotation(direction: np.ndarray) -> np.ndarray:
    """Smallest rotation (3, 3) taking the optical axis +z onto ``direction`` (3,)."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s, c = np.linalg.norm(axis), float(np.dot(z, d))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def initial_location(depth_m: np.ndarray, mask: np.ndarray, camera: Camera
                     ) -> tuple[np.ndarray, float] | None:
    """``(t_init_m, d_c)`` from the valid masked depth, or None when no pixel is valid."""
    valid = mask & np.isfinite(depth_m) & (depth_m > 0)
    if not valid.any():
        return None
    v, u = np.nonzero(valid)
    d_c = float(np.median(depth_m[valid]))
    ray = camera.pixel_rays(np.array([[u.mean(), v.mean()]]))[0]
    return ray * d_c, d_c


@lru_cache(maxsize=8)
def _pixel_grid(size: int) -> np.ndarray:
    """(size², 2) pixel coordinates ``(u, v)`` in row-major order (read-only, shared)."""
    grid = np.stack(np.meshgrid(np.arange(size), np.arange(size)), -1).reshape(-1, 2)
    grid.setflags(write=False)
    return grid


def preprocess(depth_m: np.ndarray, mask: np.ndarray | None, camera: Camera, diameter_m: float,
               size: int, margin: float = 1.3) -> Crop | None:
    """Preprocess one object view; None when the mask holds no valid depth.

    Args:
        depth_m: (H, W) z-depth in metres (0 or non-finite = missing).
        mask: (H, W) bool object mask; None means every pixel with depth > 0.
        camera: the camera that took ``depth_m``.
        diameter_m: object diameter.
        size: output side S in pixels.
        margin: crop side as a multiple of the diameter at the object's distance.
    """
    mask = depth_m > 0 if mask is None else np.asarray(mask, dtype=bool)
    located = initial_location(depth_m, mask, camera)
    if located is None:
        return None
    t_init, d_c = located
    R_ray = ray_rotation(t_init)
    focal = size * float(np.linalg.norm(t_init)) / (margin * diameter_m)
    centre = (size - 1) / 2
    virtual = Camera(size, size, focal, focal, centre, centre, camera.znear_m, camera.zfar_m)
    # For every virtual pixel: its ray in the real camera, then the real pixel it hits.
    rays = virtual.pixel_rays(_pixel_grid(size)) @ R_ray.T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = camera.project(rays)
    map_u = np.nan_to_num(uv[:, 0], nan=-1e6).reshape(size, size).astype(np.float32)
    map_v = np.nan_to_num(uv[:, 1], nan=-1e6).reshape(size, size).astype(np.float32)
    depth = np.where(mask & np.isfinite(depth_m), depth_m, 0.0).astype(np.float32)
    sampled = cv2.remap(depth, map_u, map_v, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=0.0)
    valid = sampled > 0
    # z along the virtual axis: the sampled point is z_real · ray / ray_z, dotted with its axis.
    rays = rays.reshape(size, size, 3)
    z_virtual = sampled * (rays @ R_ray[:, 2]) / rays[..., 2]
    if not valid.any():
        return None
    reference = float(np.median(z_virtual[valid]))
    image = np.where(valid, (reference - z_virtual) / diameter_m + OFFSET, BACKGROUND)
    return Crop(image.astype(np.float32), valid, t_init, R_ray, d_c, virtual)
