"""What the segmenter sees: a depth image checked, resampled to the working resolution and
turned into per-pixel geometry (camera-frame points and surface normals).

Convention: OpenCV camera frame (x right, y down, z forward), metres; depth is z-depth, 0 (or
NaN / inf) where there is no reading. Pixel centres at integer coordinates, so resampling by a
factor ``s`` maps ``c`` to ``(c + 0.5)·s − 0.5``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ove6d.camera import Camera

CHANNELS = 7
"""Input channels: x, y, z − median z (metres × :data:`POINT_SCALE`), normal (3), valid."""
POINT_SCALE = 5.0
"""Points are multiplied by this, so that a tabletop scene's values span about ±1."""
MAX_DEPTH_M = 20.0
"""A median reading beyond this is not a tabletop in metres (millimetres, most likely)."""
MIN_VALID_FRACTION = 0.01
"""Fewer valid readings than this share of the image: nothing to segment."""
STRIDE = 8
"""The network's total downsampling: working images are padded to a multiple of it."""


@dataclass(frozen=True)
class WorkingImage:
    """A depth image at the working resolution.

    Attributes:
        depth_m: (h, w) float32 z-depth, 0 = no reading.
        camera: the working camera (intrinsics scaled from the input's).
        input_m: (H, W) float32 the input depth as checked (:func:`check_depth`).
    """

    depth_m: np.ndarray
    camera: Camera
    input_m: np.ndarray

    @property
    def readings(self) -> np.ndarray:
        """(H, W) bool the input's pixels with a reading."""
        return self.input_m > 0

    @property
    def valid_fraction(self) -> float:
        """Share of the input's pixels with a reading."""
        return float(self.readings.mean())


def check_depth(depth_m: np.ndarray, camera: Camera) -> np.ndarray:
    """A clean (H, W) float32 copy of ``depth_m``: NaN, inf, negative readings and readings
    beyond the camera's ``zfar_m`` become 0.

    Raises:
        TypeError: not a real-valued numeric array. ValueError: not 2-D, a shape other than
        the camera's, or readings whose median exceeds :data:`MAX_DEPTH_M` (millimetres given
        as metres).
    """
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be an ove6d.camera.Camera, got {type(camera).__name__}")
    depth = np.asarray(depth_m)
    if depth.dtype == bool or not (np.issubdtype(depth.dtype, np.floating)
                                   or np.issubdtype(depth.dtype, np.integer)):
        raise TypeError(f"depth_m must be a real-valued array (metres), got dtype {depth.dtype}")
    if depth.ndim != 2:
        raise ValueError(f"depth_m must be a 2-D (H, W) image, got shape {depth.shape}")
    if depth.shape != camera.shape:
        raise ValueError(f"depth_m has shape {depth.shape}, the camera is "
                         f"{camera.height}×{camera.width} ({camera.shape}): wrong camera?")
    clean = depth.astype(np.float32)
    clean[~np.isfinite(clean) | (clean < 0)] = 0.0
    readings = clean[clean > 0]
    if readings.size and float(np.median(readings)) > MAX_DEPTH_M:
        raise ValueError(f"depth_m has a median reading of {float(np.median(readings)):.1f}: "
                         f"expected metres (millimetres? divide by 1000)")
    clean[clean > camera.zfar_m] = 0.0  # beyond the camera's range: not a reading
    return clean


def working_size(camera: Camera, width_px: int) -> tuple[int, int]:
    """``(h, w)`` of the working image for a camera: ``width_px`` wide, aspect kept."""
    return max(1, round(camera.height * width_px / camera.width)), int(width_px)


def scaled_camera(camera: Camera, shape: tuple[int, int]) -> Camera:
    """``camera`` resampled to ``shape = (h, w)`` pixels (pixel-centre convention above)."""
    h, w = shape
    sx, sy = w / camera.width, h / camera.height
    return Camera(w, h, camera.fx * sx, camera.fy * sy, (camera.cx + 0.5) * sx - 0.5,
                  (camera.cy + 0.5) * sy - 0.5, camera.znear_m, camera.zfar_m)


def to_working(depth_m: np.ndarray, camera: Camera, width_px: int) -> WorkingImage:
    """Check ``depth_m`` (:func:`check_depth`) and resample it, nearest neighbour (no mixed
    depths across edges), to ``width_px`` columns."""
    depth = check_depth(depth_m, camera)
    shape = working_size(camera, width_px)
    small = cv2.resize(depth, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST)
    return WorkingImage(small, scaled_camera(camera, shape), depth)


def resample_labels(labels: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Instance labels (H, W) resampled, nearest neighbour, to ``shape = (h, w)``."""
    labels = np.asarray(labels)
    if labels.shape == tuple(shape):
        return labels
    return cv2.resize(labels.astype(np.int32), (shape[1], shape[0]),
                      interpolation=cv2.INTER_NEAREST).astype(labels.dtype)


def geometry_channels(depth_m: np.ndarray, camera: Camera) -> np.ndarray:
    """(:data:`CHANNELS`, h, w) float32 network input of a working depth image.

    Points are camera-frame ``(x, y, z − median z)`` scaled by :data:`POINT_SCALE`; normals
    come from central differences of the point image (0 where a neighbour has no reading or
    lies more than 3 % of the depth away), oriented towards the camera; the last channel is 1
    where there is a reading. Pixels without a reading are 0 in every channel.
    """
    depth = np.asarray(depth_m, dtype=np.float32)
    if depth.shape != camera.shape:
        raise ValueError(f"depth_m has shape {depth.shape}, the camera expects {camera.shape}")
    h, w = depth.shape
    valid = depth > 0
    u = (np.arange(w, dtype=np.float32) - camera.cx) / camera.fx
    v = (np.arange(h, dtype=np.float32) - camera.cy) / camera.fy
    points = np.stack([u[None, :] * depth, v[:, None] * depth, depth])
    normals = _normals(points, valid)
    z0 = float(np.median(depth[valid])) if valid.any() else 0.0
    out = np.empty((CHANNELS, h, w), dtype=np.float32)
    out[0:2] = points[0:2] * POINT_SCALE
    out[2] = (points[2] - z0) * POINT_SCALE
    out[3:6] = normals
    out[6] = valid
    out[:, ~valid] = 0.0
    return out


def _normals(points: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(3, h, w) unit normals from central differences, 0 where undefined."""
    z = points[2]
    du = np.zeros_like(points)
    dv = np.zeros_like(points)
    du[:, :, 1:-1] = points[:, :, 2:] - points[:, :, :-2]
    dv[:, 1:-1, :] = points[:, 2:, :] - points[:, :-2, :]
    ok = np.zeros_like(valid)
    ok[1:-1, 1:-1] = (valid[1:-1, 2:] & valid[1:-1, :-2] & valid[2:, 1:-1] & valid[:-2, 1:-1]
                      & valid[1:-1, 1:-1])
    with np.errstate(invalid="ignore"):
        ok &= (np.abs(du[2]) < 0.06 * z) & (np.abs(dv[2]) < 0.06 * z)
    n = np.cross(du, dv, axis=0)
    norm = np.linalg.norm(n, axis=0)
    ok &= norm > 1e-12
    n = np.where(ok, n / np.where(ok, norm, 1.0), 0.0)
    towards = np.sum(n * points, axis=0) > 0  # facing away from the camera: flip
    n[:, towards] *= -1
    return n.astype(np.float32)


def pad_to_stride(image: np.ndarray, stride: int = STRIDE) -> np.ndarray:
    """(..., h, w) zero-padded at the bottom and right to multiples of ``stride``."""
    h, w = image.shape[-2:]
    ph, pw = -h % stride, -w % stride
    if not (ph or pw):
        return image
    pad = [(0, 0)] * (image.ndim - 2) + [(0, ph), (0, pw)]
    return np.pad(image, pad)
