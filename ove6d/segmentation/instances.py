"""From the network's maps to instances, and from true instances to the maps it learns.

Centres are the peaks of the heatmap (a max-pool non-maximum suppression); every foreground
pixel joins the centre nearest to where its offset points (Panoptic-DeepLab's grouping), at
the input's full resolution: foreground and offsets are upsampled bilinearly, so instance
boundaries are not the working image's blocks.

Convention: labels are (H, W) integer images, 0 = not an object, ``k`` = instance k (1-based);
pixels ``(u, v)`` = (column, row); offsets point from a pixel to its instance centre.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from ove6d.config import check_fields, check_range
from ove6d.segmentation.network import OFFSET_SCALE


@dataclass(frozen=True)
class GroupingConfig:
    """How heatmap peaks and foreground become instances."""

    foreground: float = field(default=0.5, metadata={
        "help": "foreground probability a pixel needs"})
    centre_min: float = field(default=0.2, metadata={"help": "least heatmap peak of a centre"})
    nms_px: int = field(default=5, metadata={
        "help": "non-maximum suppression window (working pixels, odd)"})
    centres_max: int = field(default=64, metadata={"help": "most instances in an image"})
    min_pixels: int = field(default=60, metadata={
        "help": "smallest instance kept, in pixels of a 640×480 image (scaled by area)"})

    def __post_init__(self) -> None:
        check_fields(self)
        check_range(self, "foreground", 0.0, 1.0)
        check_range(self, "centre_min", 0.0, 1.0)
        if self.nms_px < 1 or self.nms_px % 2 == 0:
            raise ValueError(f"nms_px must be odd and >= 1, got {self.nms_px}")
        if self.centres_max < 1 or self.min_pixels < 0:
            raise ValueError(f"need centres_max >= 1 and min_pixels >= 0, got "
                             f"{self.centres_max}, {self.min_pixels}")

    def min_pixels_for(self, shape: tuple[int, int]) -> float:
        """The smallest instance kept in an image of ``shape = (H, W)``."""
        return self.min_pixels * (shape[0] * shape[1]) / (640 * 480)


def centre_sigma_px(width_px: int) -> float:
    """Standard deviation of a centre's Gaussian in working pixels (2 px at 160 wide)."""
    return 2.0 * width_px / 160


def training_targets(labels: np.ndarray, width_px: int) -> dict[str, np.ndarray]:
    """The maps the network learns from working-resolution labels (h, w).

    Returns:
        ``foreground`` (h, w) float32 0/1; ``heatmap`` (h, w) float32, the largest of the
        instances' Gaussians (σ :func:`centre_sigma_px`) about their centres of mass;
        ``offset`` (2, h, w) float32 ``(centre − pixel) / OFFSET_SCALE`` on object pixels, 0
        elsewhere.
    """
    labels = np.asarray(labels).astype(np.int64)
    h, w = labels.shape
    count = int(labels.max(initial=0)) + 1
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float32)
    flat = labels.ravel()
    pixels = np.bincount(flat, minlength=count).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        cu = np.bincount(flat, uu.ravel(), count) / pixels
        cv = np.bincount(flat, vv.ravel(), count) / pixels
    foreground = labels > 0
    offset = np.zeros((2, h, w), dtype=np.float32)
    offset[0][foreground] = (cu[labels[foreground]] - uu[foreground]) / OFFSET_SCALE
    offset[1][foreground] = (cv[labels[foreground]] - vv[foreground]) / OFFSET_SCALE
    heatmap = np.zeros((h, w), dtype=np.float32)
    sigma = centre_sigma_px(width_px)
    radius = int(np.ceil(3 * sigma))
    for k in np.flatnonzero(pixels[1:]) + 1:
        u0, v0 = cu[k], cv[k]
        r0, r1 = max(0, int(v0) - radius), min(h, int(v0) + radius + 2)
        c0, c1 = max(0, int(u0) - radius), min(w, int(u0) + radius + 2)
        g = np.exp(-((uu[r0:r1, c0:c1] - u0) ** 2 + (vv[r0:r1, c0:c1] - v0) ** 2)
                   / (2 * sigma ** 2))
        np.maximum(heatmap[r0:r1, c0:c1], g, out=heatmap[r0:r1, c0:c1])
    return {"foreground": foreground.astype(np.float32), "heatmap": heatmap, "offset": offset}


def group_instances(maps: torch.Tensor, out_shape: tuple[int, int], config: GroupingConfig,
                    valid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Instances of one image from the network's maps.

    Args:
        maps: (4, h, w) network output for the working image (padding cropped off).
        out_shape: ``(H, W)`` of the labels wanted (the input's resolution).
        valid: (H, W) bool pixels that may belong to an instance (default: all); the
            segmenter passes those with a depth reading.

    Returns:
        ``labels`` (H, W) int32, instances numbered 1.. by decreasing score, and ``scores``
        (n,) float32: the centre's heatmap peak times the instance's mean foreground
        probability, in [0, 1].
    """
    h, w = maps.shape[-2:]
    H, W = out_shape
    maps = maps.float()
    probability = torch.sigmoid(maps[0])
    heat = maps[1] * (probability > config.foreground)
    # A centre between pixels gives 2-4 equal maxima: a ramp far below any real difference
    # makes every value distinct, so the max-pool keeps one of them.
    ramp = torch.arange(h * w, dtype=torch.float64).reshape(h, w) * 1e-12  # float64: distinct
    distinct = heat.double() + ramp
    pooled = F.max_pool2d(distinct[None, None], config.nms_px, stride=1,
                          padding=config.nms_px // 2)[0, 0]
    peaks = (distinct == pooled) & (heat >= config.centre_min)
    rows, cols = torch.nonzero(peaks, as_tuple=True)
    order = torch.argsort(heat[rows, cols], descending=True, stable=True)[: config.centres_max]
    rows, cols = rows[order], cols[order]
    peak_values = heat[rows, cols]
    labels = np.zeros((H, W), dtype=np.int32)
    if len(rows) == 0:
        return labels, np.zeros(0, dtype=np.float32)
    sx, sy = W / w, H / h
    # Centres and pointed-at positions in full-resolution pixel coordinates.
    centres = torch.stack([(cols.float() + 0.5) * sx - 0.5, (rows.float() + 0.5) * sy - 0.5], 1)
    big = F.interpolate(maps[None, [0, 2, 3]], size=(H, W), mode="bilinear",
                        align_corners=False)[0]
    fg = torch.sigmoid(big[0]) > config.foreground
    if valid is not None:
        fg &= torch.from_numpy(np.asarray(valid, dtype=bool))
    v, u = torch.nonzero(fg, as_tuple=True)
    target = torch.stack([u.float() + big[1, v, u] * OFFSET_SCALE * sx,
                          v.float() + big[2, v, u] * OFFSET_SCALE * sy], 1)
    nearest = torch.cdist(target, centres).argmin(dim=1) if len(u) else u
    member = nearest.numpy()
    joined = np.bincount(member, minlength=len(centres))
    fg_probability = torch.sigmoid(big[0])[v, u].numpy()
    mean_probability = np.bincount(member, fg_probability, len(centres)) / np.maximum(joined, 1)
    scores = np.clip(peak_values.numpy(), 0.0, 1.0) * mean_probability
    labels[v.numpy(), u.numpy()] = member + 1
    return ranked(labels, scores, config.min_pixels_for((H, W)))


def without_pixels(labels: np.ndarray, scores: np.ndarray, remove: np.ndarray,
                   min_pixels: float) -> tuple[np.ndarray, np.ndarray]:
    """``labels`` (H, W) and their ``scores`` (n,) with the pixels ``remove`` (H, W) taken
    away (see :func:`ranked`)."""
    return ranked(np.where(remove, 0, labels), scores, min_pixels)


def ranked(labels: np.ndarray, scores: np.ndarray, min_pixels: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """The instances of ``labels`` (H, W) with at least ``min_pixels`` pixels, numbered 1..
    by decreasing ``scores`` (n,) (ties: the lower label first), and their scores."""
    scores = np.asarray(scores, dtype=np.float32)
    counts = np.bincount(labels[labels > 0], minlength=len(scores) + 1)[1 : len(scores) + 1]
    kept = [k for k in np.argsort(-scores, kind="stable") if counts[k] >= max(min_pixels, 1)]
    kept = np.array(kept, dtype=np.int64)
    renumber = np.zeros(len(scores) + 1, dtype=np.int32)
    renumber[kept + 1] = np.arange(1, len(kept) + 1)
    return renumber[labels], scores[kept]
