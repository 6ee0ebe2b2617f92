"""The one pinhole camera model of the project, and its conversion to MuJoCo camera attributes.

Convention: OpenCV camera frame (x right, y down, z forward), metres; pixel ``(u, v)`` has its
centre at integer coordinates (``u`` column, ``v`` row), so the image spans ``[-0.5, W - 0.5]``.
Depth images hold z-depth (not ray length) in metres, 0 where there is no measurement.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

LINEMOD_K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Camera:
    """Pinhole camera: intrinsics in pixels, image size, and the clipping range in metres."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    znear_m: float = 0.05
    zfar_m: float = 10.0

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"Camera.{name} must be a positive integer, got {value!r}")
        values = np.array([self.fx, self.fy, self.cx, self.cy, self.znear_m, self.zfar_m])
        if not np.all(np.isfinite(values)):
            raise ValueError(f"Camera parameters must be finite, got {self}")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"Camera focal lengths must be > 0, got fx={self.fx}, fy={self.fy}")
        if not 0 < self.znear_m < self.zfar_m:
            raise ValueError(f"Camera needs 0 < znear_m < zfar_m, got {self.znear_m}, {self.zfar_m}")

    @classmethod
    def from_K(
        cls, K: np.ndarray, width: int, height: int, znear_m: float = 0.05, zfar_m: float = 10.0
    ) -> Camera:
        """Build from a 3×3 intrinsic matrix (zero skew, last row ``[0, 0, 1]``).

        Raises:
            ValueError: ``K`` is not 3×3, not finite, singular, skewed, or its last row is wrong.
        """
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K must be a 3x3 matrix, got shape {K.shape}")
        if not np.all(np.isfinite(K)):
            raise ValueError("K contains NaN or inf")
        if not np.allclose(K[2], [0.0, 0.0, 1.0]) or abs(K[1, 0]) > 1e-9:
            raise ValueError(f"K must have the form [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {K}")
        if abs(K[0, 1]) > 1e-9:
            raise ValueError("K with non-zero skew is not supported")
        if abs(np.linalg.det(K)) < 1e-9:
            raise ValueError(f"K is singular: {K}")
        return cls(int(width), int(height), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]),
                   float(K[1, 2]), znear_m, zfar_m)

    @classmethod
    def linemod(cls, znear_m: float = 0.05, zfar_m: float = 10.0) -> Camera:
        """The LINEMOD Kinect camera: 640×480, fx 572.4, fy 573.6, cx 325.3, cy 242.0."""
        return cls.from_K(LINEMOD_K, 640, 480, znear_m, zfar_m)

    @property
    def K(self) -> np.ndarray:
        """Intrinsic matrix (3, 3), float64."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(height, width)`` as numpy orders it."""
        return self.height, self.width

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project camera-frame points (N, 3) in metres to pixels (N, 2) as ``(u, v)``.

        Points with z <= 0 are behind the camera and project to NaN.
        """
        points = _as_points(points_cam)
        z = points[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([self.fx * points[:, 0] / z + self.cx,
                           self.fy * points[:, 1] / z + self.cy], axis=1)
        uv[z <= 0] = np.nan
        return uv

    def pixel_rays(self, uv: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) -> camera-frame points (N, 3) on the plane z = 1 (``K⁻¹ [u, v, 1]``)."""
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        return np.stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy,
                         np.ones(len(uv))], axis=1)

    def backproject(self, depth_m: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Back-project a depth image (H, W) to camera-frame points (N, 3), metres.

        Only pixels with finite depth > 0 (and inside ``mask`` when given) are returned, in
        row-major order.

        Raises:
            ValueError: depth or mask shape differs from the camera's ``(height, width)``.
        """
        depth = self._check_image(depth_m, "depth_m").astype(np.float64)
        valid = np.isfinite(depth) & (depth > 0)
        if mask is not None:
            valid &= self._check_image(mask, "mask").astype(bool)
        v, u = np.nonzero(valid)
        z = depth[v, u]
        return np.stack([(u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z], axis=1)

    def crop(self, center_uv: tuple[float, float], size_px: tuple[float, float],
             out_size: int) -> Camera:
        """Camera of a crop of this image, centred at ``center_uv``, ``size_px = (w, h)`` source
        pixels wide and high, resampled to ``out_size × out_size`` pixels.

        Rendering with the returned camera gives the same image as :func:`crop_image` applied to
        a full-frame render (up to resampling), so training crops can be rendered directly.
        """
        sx, sy = out_size / size_px[0], out_size / size_px[1]
        centre = (out_size - 1) / 2
        return replace(self, width=int(out_size), height=int(out_size), fx=self.fx * sx,
                       fy=self.fy * sy, cx=(self.cx - center_uv[0]) * sx + centre,
                       cy=(self.cy - center_uv[1]) * sy + centre)

    def object_crop(self, t_obj2cam_m: np.ndarray, diameter_m: float, out_size: int,
                    margin: float = 1.0) -> tuple[Camera, tuple[float, float], tuple[float, float]]:
        """Zoomed crop that normalises apparent size (LatentFusion-style preprocessing).

        The crop is centred on the projection of the object centre ``t_obj2cam_m`` (3,) and spans
        ``margin × diameter_m`` at the object's depth in both directions, so the returned camera
        is isotropic with focal ``out_size · z / (margin · diameter)``: any object appears with the
        same size in pixels whatever its distance.

        Returns:
            ``(crop_camera, center_uv, size_px)``; pass the last two to :func:`crop_image`.
        """
        t = np.asarray(t_obj2cam_m, dtype=np.float64).reshape(3)
        if t[2] <= 0:
            raise ValueError(f"object_crop needs an object in front of the camera, got t={t}")
        if not diameter_m > 0:
            raise ValueError(f"object_crop needs diameter_m > 0, got {diameter_m}")
        center_uv = tuple(float(x) for x in self.project(t[None])[0])
        extent = margin * diameter_m / t[2]
        size_px = (self.fx * extent, self.fy * extent)
        return self.crop(center_uv, size_px, out_size), center_uv, size_px

    def _check_image(self, image: np.ndarray, name: str) -> np.ndarray:
        image = np.asarray(image)
        if image.shape[:2] != self.shape:
            raise ValueError(f"{name} has shape {image.shape[:2]}, camera expects {self.shape}")
        return image


def crop_image(image: np.ndarray, center_uv: tuple[float, float], size_px: tuple[float, float],
               out_size: int, interpolation: int = cv2.INTER_NEAREST) -> np.ndarray:
    """Crop (H, W[, C]) around ``center_uv`` spanning ``size_px = (w, h)`` and resample to
    ``out_size × out_size``; pixels outside the image read 0. Matches :meth:`Camera.crop`.

    Use nearest-neighbour interpolation for depth and masks (no mixed depths at edges).
    """
    src = image.astype(np.uint8) if image.dtype == bool else image
    out = cv2.warpAffine(src, _crop_affine(center_uv, size_px, out_size), (out_size, out_size),
                         flags=interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.astype(bool) if image.dtype == bool else out


def uncrop_image(crop: np.ndarray, center_uv: tuple[float, float], size_px: tuple[float, float],
                 shape: tuple[int, int]) -> np.ndarray:
    """A crop of :func:`crop_image`'s (``out_size × out_size``) back at the pixels of an image of
    ``shape`` (H, W), nearest neighbour; 0 outside the crop. The inverse of :func:`crop_image`
    up to resampling (a render with :meth:`Camera.crop`'s camera, read at full resolution)."""
    return cv2.warpAffine(crop, _crop_affine(center_uv, size_px, crop.shape[0]),
                          (shape[1], shape[0]), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def _crop_affine(center_uv: tuple[float, float], size_px: tuple[float, float], out_size: int
                 ) -> np.ndarray:
    """(2, 3) image → crop pixel map of :func:`crop_image` (and :meth:`Camera.crop`)."""
    sx, sy = out_size / size_px[0], out_size / size_px[1]
    centre = (out_size - 1) / 2
    return np.array([[sx, 0.0, centre - center_uv[0] * sx],
                     [0.0, sy, centre - center_uv[1] * sy]])


def mujoco_camera_intrinsics(camera: Camera) -> dict[str, tuple[float, float]]:
    """MJCF ``<camera>`` attributes reproducing ``camera``'s intrinsics exactly.

    The sensor is expressed in pixel units (``sensorsize = (W, H)``) so ``focal`` is in pixels.
    MuJoCo's principal offset is measured from the image centre in continuous coordinates where
    pixel centres sit at ``i + 0.5``; our pixel centres sit at ``i``, hence the extra half pixel.
    Verified by rendering spheres (tests/ove6d/test_render.py).
    """
    w, h = camera.width, camera.height
    return {
        "resolution": (w, h),
        "sensorsize": (float(w), float(h)),
        "focal": (camera.fx, camera.fy),
        "principal": (w / 2 - camera.cx - 0.5, h / 2 - camera.cy - 0.5),
    }


OPENCV_TO_MUJOCO_CAMERA = np.diag([1.0, -1.0, -1.0])
"""Maps OpenCV camera axes to MuJoCo's (x right, y up, looking along -z): ``R_mj = R_cv @ this``."""


def mujoco_camera_rotation(R_cam2world: np.ndarray) -> np.ndarray:
    """OpenCV camera-to-world rotation (3, 3) -> the MuJoCo camera frame's rotation (3, 3)."""
    return np.asarray(R_cam2world, dtype=np.float64) @ OPENCV_TO_MUJOCO_CAMERA


def _as_points(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    return points
