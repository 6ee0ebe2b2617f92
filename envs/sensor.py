"""Depth sensor realism: named noise levels for rendered z-depth, seeded, off by default.

A structured-light / time-of-flight style model: axial Gaussian noise whose standard deviation
grows with depth² (Nguyen et al. 2012 measured σ ≈ 1.2 mm + 1.9 mm·(z − 0.4 m)² for a Kinect),
disparity quantisation (steps growing with z²), dropout at depth discontinuities and at
grazing angles, and random holes.

Convention: depth is z-depth in metres, float32, 0 = no reading (what the estimator expects).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from ove6d.camera import Camera


@dataclass(frozen=True)
class DepthNoise:
    """One noise level (see the module docstring).

    Attributes:
        axial_base_m, axial_quad_m: σ(z) = base + quad·(z − 0.4)².
        disparity_step: quantisation, as ``1 / (focal·baseline)`` per disparity step (m⁻¹);
            the depth step at z is ``step · z²``. 0 = none.
        edge_jump_m, edge_dropout: pixels next to a depth jump larger than this are lost with
            this probability.
        grazing_deg: surfaces seen more obliquely than this (normal vs. viewing ray) are lost.
        holes_per_mpx, hole_radius_px: random holes per megapixel, and their largest radius.
    """

    axial_base_m: float
    axial_quad_m: float
    disparity_step: float
    edge_jump_m: float
    edge_dropout: float
    grazing_deg: float
    holes_per_mpx: float
    hole_radius_px: int


DepthNoiseLevel = Literal["none", "low", "kinect", "high"]
"""The named levels, as a type configs can declare (keys of :data:`DEPTH_NOISE_LEVELS`)."""
DEPTH_NOISE_LEVELS: dict[str, DepthNoise | None] = {
    "none": None,
    "low": DepthNoise(0.0005, 0.0008, 0.0, 0.05, 0.2, 85.0, 2.0, 3),
    "kinect": DepthNoise(0.0012, 0.0019, 1 / (580.0 * 0.075 * 8), 0.02, 0.5, 78.0, 10.0, 6),
    "high": DepthNoise(0.0025, 0.004, 1 / (580.0 * 0.075 * 4), 0.015, 0.8, 70.0, 30.0, 10),
}


def depth_noise(level: str | DepthNoise | None) -> DepthNoise | None:
    """A named level (``none``, ``low``, ``kinect``, ``high``) or a :class:`DepthNoise`."""
    if level is None or isinstance(level, DepthNoise):
        return level
    if level not in DEPTH_NOISE_LEVELS:
        raise ValueError(f"unknown depth noise level {level!r}; choose from "
                         f"{list(DEPTH_NOISE_LEVELS)}")
    return DEPTH_NOISE_LEVELS[level]


def apply_depth_noise(depth_m: np.ndarray, camera: Camera, level: str | DepthNoise | None,
                      rng: np.random.Generator) -> np.ndarray:
    """A noisy copy (H, W) float32 of ``depth_m`` (level ``none`` returns an exact copy)."""
    depth = np.asarray(depth_m, dtype=np.float32)
    if depth.shape != camera.shape:
        raise ValueError(f"depth_m has shape {depth.shape}, the camera expects {camera.shape}")
    noise = depth_noise(level)
    if noise is None:
        return depth.copy()
    valid = depth > 0
    keep = valid.copy()
    if noise.edge_dropout > 0:
        jump = _depth_jumps(depth) > noise.edge_jump_m
        keep &= ~(jump & (rng.random(depth.shape) < noise.edge_dropout))
    if noise.grazing_deg < 90:
        keep &= _view_cosines(depth, camera) > np.cos(np.deg2rad(noise.grazing_deg))
    z = depth.astype(np.float64)
    sigma = noise.axial_base_m + noise.axial_quad_m * (z - 0.4) ** 2
    z = z + sigma * rng.standard_normal(depth.shape)
    if noise.disparity_step > 0:
        step = noise.disparity_step * np.maximum(z, 1e-3) ** 2
        z = np.round(z / step) * step
    keep &= _holes(depth.shape, noise, rng)
    return np.where(keep & (z > 0), z, 0.0).astype(np.float32)


def _depth_jumps(depth: np.ndarray) -> np.ndarray:
    """Largest depth difference (H, W) to a 4-neighbour (a missing neighbour counts as a jump)."""
    padded = np.pad(depth, 1, mode="edge")
    centre = padded[1:-1, 1:-1]
    jumps = [np.abs(centre - padded[1 + dv : padded.shape[0] - 1 + dv,
                                    1 + du : padded.shape[1] - 1 + du])
             for dv, du in ((-1, 0), (1, 0), (0, -1), (0, 1))]
    return np.max(jumps, axis=0)


def _view_cosines(depth: np.ndarray, camera: Camera) -> np.ndarray:
    """|cos| of the angle between the surface normal (from depth gradients) and the viewing
    ray, per pixel (H, W); 1 where it cannot be computed."""
    v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    z = depth.astype(np.float64)
    points = np.stack([(u - camera.cx) * z / camera.fx, (v - camera.cy) * z / camera.fy, z], -1)
    du = np.gradient(points, axis=1)
    dv = np.gradient(points, axis=0)
    normals = np.cross(du, dv)
    norm = np.linalg.norm(normals, axis=-1) * np.linalg.norm(points, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.abs(np.einsum("hwi,hwi->hw", normals, points)) / norm
    return np.where(np.isfinite(cos) & (z > 0), cos, 1.0)


def _holes(shape: tuple[int, int], noise: DepthNoise, rng: np.random.Generator) -> np.ndarray:
    """(H, W) bool, False inside random discs."""
    keep = np.ones(shape, dtype=np.uint8)
    count = rng.poisson(noise.holes_per_mpx * shape[0] * shape[1] / 1e6)
    for _ in range(count):
        centre = (int(rng.integers(0, shape[1])), int(rng.integers(0, shape[0])))
        cv2.circle(keep, centre, int(rng.integers(1, noise.hole_radius_px + 1)), 0, -1)
    return keep.astype(bool)
