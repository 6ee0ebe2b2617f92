"""Mask degradation emulating a learned instance segmenter, by named level, seeded.

A segmenter's masks are off at the boundary (too tight or too loose, wobbly), miss pieces of
the object (thin parts, specular patches) and leak onto neighbours. Levels combine: a global
erosion or dilation, a smooth boundary jitter, dropped fragments and false-positive blobs
touching the mask.

Convention: masks are (H, W) bool; ``gt`` returns the mask unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np


@dataclass(frozen=True)
class MaskDegradation:
    """One level.

    Attributes:
        grow_px: the boundary moves by a uniform draw in ``[-grow_px, grow_px]`` pixels.
        jitter_px: amplitude of a smooth random boundary displacement (pixels).
        fragments: dropped discs inside the mask, each of radius up to ``fragment_fraction``
            of the mask's equivalent radius.
        blobs: false-positive discs centred on the mask boundary, same size rule.
    """

    grow_px: int
    jitter_px: float
    fragments: int
    blobs: int
    fragment_fraction: float = 0.25


MaskLevel = Literal["gt", "mild", "moderate", "severe"]
"""The named levels, as a type configs can declare (keys of :data:`MASK_LEVELS`)."""
MASK_LEVELS: dict[str, MaskDegradation | None] = {
    "gt": None,
    "mild": MaskDegradation(grow_px=1, jitter_px=1.0, fragments=0, blobs=0),
    "moderate": MaskDegradation(grow_px=3, jitter_px=2.5, fragments=1, blobs=1),
    "severe": MaskDegradation(grow_px=6, jitter_px=5.0, fragments=2, blobs=2,
                              fragment_fraction=0.35),
}


def mask_degradation(level: str | MaskDegradation | None) -> MaskDegradation | None:
    """A named level (``gt``, ``mild``, ``moderate``, ``severe``) or a :class:`MaskDegradation`."""
    if level is None or isinstance(level, MaskDegradation):
        return level
    if level not in MASK_LEVELS:
        raise ValueError(f"unknown mask level {level!r}; choose from {list(MASK_LEVELS)}")
    return MASK_LEVELS[level]


def degrade_mask(mask: np.ndarray, level: str | MaskDegradation | None,
                 rng: np.random.Generator) -> np.ndarray:
    """A degraded copy (H, W) bool of ``mask``."""
    mask = np.asarray(mask)
    if mask.ndim != 2 or not (mask.dtype == bool or np.issubdtype(mask.dtype, np.integer)):
        raise ValueError(f"mask must be a 2-D bool or integer array, got {mask.shape} {mask.dtype}")
    mask = mask != 0
    d = mask_degradation(level)
    if d is None or not mask.any():
        return mask.copy()
    # Signed distance to the boundary (positive inside); moving the level set moves the edge.
    m8 = mask.astype(np.uint8)
    signed = (cv2.distanceTransform(m8, cv2.DIST_L2, 3)
              - cv2.distanceTransform(1 - m8, cv2.DIST_L2, 3))
    offset = rng.uniform(-d.grow_px, d.grow_px) if d.grow_px else 0.0
    if d.jitter_px > 0:
        field = cv2.GaussianBlur(rng.standard_normal(mask.shape).astype(np.float32), (0, 0), 6.0)
        field *= d.jitter_px / max(float(field.std()), 1e-6)
        offset = offset + field
    out = (signed + offset > 0).astype(np.uint8)
    radius = np.sqrt(mask.sum() / np.pi)
    inside = np.argwhere(mask)
    edge = np.argwhere(mask & (cv2.erode(m8, np.ones((3, 3), np.uint8)) == 0))
    for points, value, count in ((inside, 0, d.fragments), (edge, 1, d.blobs)):
        for _ in range(count):
            v, u = points[rng.integers(len(points))]
            size = max(1, int(rng.uniform(0.3, 1.0) * d.fragment_fraction * radius))
            cv2.circle(out, (int(u), int(v)), size, value, -1)
    return out.astype(bool)
