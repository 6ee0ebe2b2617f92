"""Augmentation of observed (query-like) depth views, before preprocessing.

Applied to a rendered depth image (H, W) in metres whose object pixels are ``depth > 0``: the
mask shrinks where the view is occluded or cut out, exactly as a query's mask would. Depth
noise scales with the object diameter. The paper's set (rescale, Laplace noise, cutout, blur,
random occlusion) plus mask erosion, which real segmenters cause. NumPy/OpenCV only; float32
depth stays unclipped (unlike image-augmentation libraries that clip to [0, 1]).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ove6d.config import check_fields


@dataclass(frozen=True)
class AugmentConfig:
    occlusion_prob: float = field(default=0.6, metadata={"help": "chance of an occluding shape"})
    occlusion_range: tuple[float, ...] = field(default=(0.0, 0.4),
                                               metadata={"help": "object area hidden, min max"})
    rescale_prob: float = field(default=0.3, metadata={"help": "chance of down/up-scaling"})
    rescale_range: tuple[float, ...] = field(default=(0.2, 0.8), metadata={"help": "scale range"})
    noise_max_fraction: float = field(default=0.01,
                                      metadata={"help": "Laplace noise scale / diameter, max"})
    blur_prob: float = field(default=0.3, metadata={"help": "chance of Gaussian blur"})
    blur_max_sigma_px: float = field(default=1.5, metadata={"help": "max blur sigma"})
    cutout_prob: float = field(default=0.3, metadata={"help": "chance of cutout"})
    cutout_range: tuple[float, ...] = field(default=(0.01, 0.1), metadata={"help": "area range"})
    erode_max_px: int = field(default=1, metadata={"help": "max mask erosion in pixels"})

    def __post_init__(self) -> None:
        check_fields(self)
        for name in ("occlusion_prob", "rescale_prob", "blur_prob", "cutout_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"AugmentConfig.{name} must lie in [0, 1], "
                                 f"got {getattr(self, name)}")
        for name, upper in (("occlusion_range", 1.0), ("rescale_range", 1.0),
                            ("cutout_range", 1.0)):
            value = getattr(self, name)
            if len(value) != 2 or not 0.0 <= value[0] <= value[1] <= upper:
                raise ValueError(f"AugmentConfig.{name} must be (min, max) with "
                                 f"0 <= min <= max <= {upper}, got {value}")
        if self.rescale_range[0] <= 0:
            raise ValueError(f"AugmentConfig.rescale_range must be > 0, got {self.rescale_range}")
        if self.noise_max_fraction < 0 or self.blur_max_sigma_px < 0.1 or self.erode_max_px < 0:
            raise ValueError("AugmentConfig: noise_max_fraction and erode_max_px must be >= 0 "
                             "and blur_max_sigma_px >= 0.1")


def augment_depth(depth_m: np.ndarray, diameter_m: float, rng: np.random.Generator,
                  config: AugmentConfig) -> np.ndarray:
    """Augmented copy of a rendered object depth (H, W) float32, 0 = background."""
    depth = depth_m.astype(np.float32, copy=True)
    mask = depth > 0
    if not mask.any():
        return depth
    h, w = depth.shape
    if rng.random() < config.rescale_prob:
        scale = rng.uniform(*config.rescale_range)
        small = cv2.resize(depth, (max(2, int(w * scale)), max(2, int(h * scale))),
                           interpolation=cv2.INTER_NEAREST)
        depth = cv2.resize(small, (w, h), interpolation=cv2.INTER_NEAREST)
        mask = depth > 0
    if rng.random() < config.blur_prob:
        sigma = rng.uniform(0.1, config.blur_max_sigma_px)
        weight = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), sigma)
        blurred = cv2.GaussianBlur(depth, (0, 0), sigma)  # normalised: no background bleeds in
        depth = np.where(mask, blurred / np.maximum(weight, 1e-6), 0.0).astype(np.float32)
    scale_m = rng.uniform(0.0, config.noise_max_fraction) * diameter_m
    if scale_m > 0:
        depth = np.where(mask, depth + rng.laplace(0.0, scale_m, size=depth.shape), 0.0)
    if rng.random() < config.occlusion_prob:
        mask &= ~occluder(mask, config.occlusion_range, rng)
    if rng.random() < config.cutout_prob:
        area = rng.uniform(*config.cutout_range) * h * w
        ch = int(np.clip(np.sqrt(area * rng.uniform(0.5, 2.0)), 1, h))
        cw = int(np.clip(area / ch, 1, w))
        y, x = rng.integers(0, h - ch + 1), rng.integers(0, w - cw + 1)
        mask[y : y + ch, x : x + cw] = False
    erode = int(rng.integers(0, config.erode_max_px + 1))
    if erode:
        mask = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=erode) > 0
    return np.where(mask, depth, 0.0).astype(np.float32)


def occluder(mask: np.ndarray, fraction_range: tuple[float, ...], rng: np.random.Generator,
             tries: int = 20) -> np.ndarray:
    """A disc or rectangle hiding a fraction of the object's pixels drawn from
    ``fraction_range``; shapes are redrawn until the hidden fraction lies in the range (the
    closest of ``tries`` attempts otherwise); nothing for an empty mask (a thin object seen
    edge-on can vanish under rescaling)."""
    lo, hi = fraction_range
    target = rng.uniform(lo, hi)
    area = mask.sum()
    best, best_gap = np.zeros_like(mask), np.inf
    if area == 0:
        return best
    for _ in range(tries):
        shape = _shape_near(mask, target, rng)
        hidden = (shape & mask).sum() / area
        gap = 0.0 if lo <= hidden <= hi else min(abs(hidden - lo), abs(hidden - hi))
        if gap < best_gap:
            best, best_gap = shape, gap
        if gap == 0.0:
            break
    return best


def _shape_near(mask: np.ndarray, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """A random disc or rectangle around the object's border of about ``2 × fraction`` of its
    area (about half of it falls off the object)."""
    v, u = np.nonzero(mask)
    i = rng.integers(len(v))
    cy, cx = v.mean(), u.mean()
    py, px = v[i] + 0.5 * (v[i] - cy), u[i] + 0.5 * (u[i] - cx)
    area = fraction * len(v) * 2.0
    yy, xx = np.mgrid[: mask.shape[0], : mask.shape[1]]
    if rng.random() < 0.5:
        return (yy - py) ** 2 + (xx - px) ** 2 <= area / np.pi
    aspect = rng.uniform(0.3, 3.0)
    half_h, half_w = 0.5 * np.sqrt(area * aspect), 0.5 * np.sqrt(area / aspect)
    return (np.abs(yy - py) <= half_h) & (np.abs(xx - px) <= half_w)
