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

import math
from dataclasses import dataclass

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
    x, y, z = (float(c) for c in direction)
    norm = math.sqrt(x * x + y * y + z * z)
    x, y, c = x / norm, y / norm, z / norm
    s = math.hypot(x, y)  # |z × d|, the axis (-y, x, 0) / s
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    kx, ky = -y / s, x / s
    K = np.array([[0.0, 0.0, ky], [0.0, 0.0, -kx], [-ky, kx, 0.0]])
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def initial_location(depth_m: np.ndarray, mask: np.ndarray, camera: Camera
                     ) -> tuple[np.ndarray, float] | None:
    """``(t_init_m, d_c)`` from the valid masked depth, or None when no pixel is valid."""
    v, u = _valid_pixels(depth_m, mask)
    return _location(depth_m, v, u, camera) if len(v) else None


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
    masks = None if mask is None else np.asarray(mask, dtype=bool)[None]
    return preprocess_batch(np.asarray(depth_m)[None], masks, camera, diameter_m, size,
                            margin)[0]


def preprocess_batch(depths_m: np.ndarray, masks: np.ndarray | None, camera: Camera,
                     diameter_m: float, size: int, margin: float = 1.3) -> list[Crop | None]:
    """:func:`preprocess` of B views of one object through one camera (the same crops, the
    per-pixel work done once for the batch): depths (B, H, W), masks (B, H, W) bool or None."""
    depths_m = np.asarray(depths_m)
    valid_in = np.isfinite(depths_m) & (depths_m > 0)
    if masks is not None:
        valid_in &= masks
    counts = valid_in.sum(axis=(1, 2))
    rows, cols = valid_in.any(axis=2), valid_in.any(axis=1)
    height, width = valid_in.shape[1:]
    tops, bottoms = rows.argmax(axis=1), height - 1 - rows[:, ::-1].argmax(axis=1)
    lefts, rights = cols.argmax(axis=1), width - 1 - cols[:, ::-1].argmax(axis=1)
    # Centroids of the valid pixels: integer sums are exact, so these equal the mean of the
    # pixels' indices.
    v_sums = np.einsum("bhw,h->b", valid_in, np.arange(height, dtype=np.int64))
    u_sums = np.einsum("bhw,w->b", valid_in, np.arange(width, dtype=np.int64))
    crops: list[Crop | None] = [None] * len(depths_m)
    grid = np.arange(size, dtype=np.float64)
    for b in np.flatnonzero(counts):
        depth, keep = depths_m[b], valid_in[b]
        d_c = _median(depth[keep])
        t_init = _along_ray(u_sums[b] / counts[b], v_sums[b] / counts[b], d_c, camera)
        R_ray = ray_rotation(t_init)
        focal = size * float(np.linalg.norm(t_init)) / (margin * diameter_m)
        centre = (size - 1) / 2
        virtual = Camera(size, size, focal, focal, centre, centre, camera.znear_m,
                         camera.zfar_m)
        # The virtual camera turns about the real one's centre: a virtual pixel maps to a real
        # one by the homography H = K · R_ray · K_virtual⁻¹, whose third row w is the ray's real
        # z over its virtual z (w <= 0: the ray points behind the real camera). Sampled from the
        # bounding box of the masked pixels (all else is background).
        top, left = int(tops[b]), int(lefts[b])
        box = np.s_[top : int(bottoms[b]) + 1, left : int(rights[b]) + 1]
        source = np.where(keep[box], depth[box], 0.0).astype(np.float32)
        H = np.array([[1.0, 0.0, -left], [0.0, 1.0, -top], [0.0, 0.0, 1.0]]) @ camera.K \
            @ R_ray @ np.linalg.inv(virtual.K)
        sampled = cv2.warpPerspective(source, H, (size, size), flags=cv2.INTER_NEAREST
                                      | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT,
                                      borderValue=0.0)
        w = H[2, 0] * grid[None, :] + H[2, 1] * grid[:, None] + H[2, 2]
        valid = (sampled > 0) & (w > 0)
        if not valid.any():
            continue
        # z along the virtual axis: the sampled point is z_real · ray / ray_z, and the ray's
        # virtual z is 1, so its depth along the virtual axis is z_real / w.
        with np.errstate(divide="ignore", invalid="ignore"):
            z_virtual = sampled / w
        reference = _median(z_virtual[valid])
        image = np.where(valid, (reference - z_virtual) / diameter_m + OFFSET, BACKGROUND)
        crops[b] = Crop(image.astype(np.float32), valid, t_init, R_ray, d_c, virtual)
    return crops


def _median(values: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D array (the same value), without its overheads."""
    n = len(values)
    if n % 2:
        return float(np.partition(values, n // 2)[n // 2])
    low, high = np.partition(values, (n // 2 - 1, n // 2))[n // 2 - 1 : n // 2 + 1]
    return float((low + high) / 2)


def _valid_pixels(depth_m: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the mask's pixels with finite depth > 0."""
    return np.nonzero(mask & np.isfinite(depth_m) & (depth_m > 0))


def _location(depth_m: np.ndarray, v: np.ndarray, u: np.ndarray, camera: Camera
              ) -> tuple[np.ndarray, float]:
    """``(t_init_m, d_c)``: the median depth of pixels ``(v, u)`` along the ray through their
    centroid."""
    d_c = _median(depth_m[v, u])
    return _along_ray(u.mean(), v.mean(), d_c, camera), d_c


def _along_ray(u: float, v: float, depth_m: float, camera: Camera) -> np.ndarray:
    """(3,) the point at z-depth ``depth_m`` on the ray through pixel ``(u, v)``."""
    return camera.pixel_rays(np.array([[u, v]]))[0] * depth_m
