"""Instances made to respect the depth image's discontinuities.

The network sees a working image a quarter of the input's width, so its instances bleed across
the edge where one object occludes another, and where it finds no centre for an object, that
object's pixels join a neighbour's instance (it is *absorbed*). At the input's resolution both
show as a depth jump: pixels of one instance on both sides of a jump. Here an instance's pixels
are cut into *regions*, the 4-connected pieces of the instances' pixels that no depth jump
crosses, and each region is decided on its own:

- a region holding an instance's *home* (at least ``home_share`` of that instance's pixels, or
  its largest region) keeps that instance's pixels; if it is home to exactly one instance,
  the pixels of other instances in it (visitors, bleeding in) join that one;
- a region that is home to no instance (only visitors: an object the network gave no centre
  of its own) becomes a new instance when it holds at least the grouping's ``min_pixels``,
  and loses its pixels otherwise;
- a region that is home to several instances (objects side by side at one depth, where no jump
  separates them) is left as the network grouped it.

Pixels on a jump belong to no region: each takes the label of a 4-neighbour in a region on
its own side of the jump (no jump between them), or keeps its instance where it has none.

An occluded object seen in two pieces on either side of its occluder, with one instance over
both, loses its smaller piece to a new instance. (An alternative that kept a homeless region
with its instance unless the two touch across a jump did worse: dense clutter with Kinect-like
noise, objects with Overlap F > 0.75, 83.2 → 78.2 %, before jump pixels followed their side.)

Convention: depth is z-depth in metres, 0 = no reading; labels (H, W) 0 = not an object, 1..n
instances; a jump between 4-neighbours is a change of more than ``jump_rel`` of the nearer
reading (1.5 %: 12 mm at 0.8 m), or a reading beside none.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ove6d.config import check_fields, check_range
from ove6d.segmentation.instances import ranked


@dataclass(frozen=True)
class DepthRegionConfig:
    """How instances are split and merged along depth jumps (see the module docstring)."""

    cut_at_jumps: bool = field(default=True, metadata={
        "help": "decide instances region by region between depth jumps (false: the "
                "network's grouping as it is)"})
    jump_rel: float = field(default=0.015, metadata={
        "help": "a depth change between neighbours larger than this share of the nearer "
                "reading is a jump"})
    home_share: float = field(default=0.5, metadata={
        "help": "share of an instance's pixels that makes a region its home"})

    def __post_init__(self) -> None:
        check_fields(self)
        check_range(self, "jump_rel", 0.0, None, low_open=True)
        check_range(self, "home_share", 0.0, 1.0, low_open=True)


def depth_jumps(depth_m: np.ndarray, jump_rel: float) -> np.ndarray:
    """(H, W) bool: the pixels on either side of a depth jump (see the module docstring)."""
    z = np.asarray(depth_m, dtype=np.float32)
    valid = z > 0
    jumps = np.zeros(z.shape, dtype=bool)
    for axis in (0, 1):
        a = z[:-1] if axis == 0 else z[:, :-1]
        b = z[1:] if axis == 0 else z[:, 1:]
        va = valid[:-1] if axis == 0 else valid[:, :-1]
        vb = valid[1:] if axis == 0 else valid[:, 1:]
        jump = (va != vb) | (np.abs(a - b) > jump_rel * np.minimum(a, b))
        if axis == 0:
            jumps[:-1] |= jump
            jumps[1:] |= jump
        else:
            jumps[:, :-1] |= jump
            jumps[:, 1:] |= jump
    return jumps


def split_at_depth_jumps(labels: np.ndarray, scores: np.ndarray, depth_m: np.ndarray,
                         config: DepthRegionConfig, min_pixels: float
                         ) -> tuple[np.ndarray, np.ndarray]:
    """``labels`` (H, W) int and their ``scores`` (n,) decided region by region (see the module
    docstring), numbered 1.. by decreasing score again; a new instance takes the score of the
    instance most of its pixels came from. Instances left with fewer than ``min_pixels``
    pixels are dropped.

    Returns:
        ``labels`` (H, W) int32 and ``scores`` (m,) float32.
    """
    labels = np.asarray(labels).astype(np.int32)
    scores = np.asarray(scores, dtype=np.float32)
    n = len(scores)
    if n == 0 or not config.cut_at_jumps:
        return labels, scores
    objects = labels > 0
    count, region = cv2.connectedComponents(
        (objects & ~depth_jumps(depth_m, config.jump_rel)).astype(np.uint8), connectivity=4)
    at = np.flatnonzero(objects)
    label_at, region_at = labels.ravel()[at], region.ravel()[at]
    # pixels[r, l]: pixels of instance l in region r (region 0: the pixels on jumps).
    pixels = np.bincount(region_at * (n + 1) + label_at,
                         minlength=count * (n + 1)).reshape(count, n + 1)
    totals = pixels.sum(axis=0)
    pixels[0] = 0
    home = pixels >= config.home_share * np.maximum(totals, 1)[None]
    placed = np.flatnonzero(pixels.sum(axis=0) > 0)
    home[np.argmax(pixels[:, placed], axis=0), placed] = True
    home &= pixels > 0
    homes = home.sum(axis=1)
    size = pixels.sum(axis=1)
    # new_label[r, l]: what a pixel of instance l in region r becomes (region 0: itself).
    new_label = np.broadcast_to(np.arange(n + 1, dtype=np.int32), (count, n + 1)).copy()
    single = np.flatnonzero(homes == 1)
    owner = np.argmax(home[single], axis=1)
    new_label[single] = np.where(home[single], new_label[single], owner[:, None])
    new_scores = list(scores)
    for r in np.flatnonzero((homes == 0) & (size > 0)):
        if size[r] >= min_pixels:
            new_scores.append(scores[np.argmax(pixels[r, 1:])])
            new_label[r] = len(new_scores)
        else:
            new_label[r] = 0
    labels = labels.copy()
    labels.ravel()[at] = new_label[region_at, label_at]
    _follow_neighbours(labels, region, depth_m, config.jump_rel)
    return ranked(labels, np.array(new_scores, dtype=np.float32), min_pixels)


def _follow_neighbours(labels: np.ndarray, region: np.ndarray, depth_m: np.ndarray,
                       jump_rel: float, passes: int = 3) -> None:
    """Give each object pixel outside every region (on a jump) in ``labels`` (H, W), in
    place, the label of a 4-neighbour that lies in a region, or was given one, without a jump
    between them (``passes`` rounds: a box's corner pixel follows its edge pixels)."""
    H, W = labels.shape
    flat, z = labels.ravel(), np.asarray(depth_m, dtype=np.float32).ravel()
    decided = (region > 0).ravel()
    todo = np.flatnonzero((labels > 0).ravel() & ~decided)
    rows, cols = np.divmod(todo, W)
    for _ in range(passes):
        left = np.ones(len(todo), dtype=bool)
        for step, inside in ((-W, rows > 0), (W, rows < H - 1), (-1, cols > 0), (1, cols < W - 1)):
            at = np.flatnonzero(left & inside)
            p, q = todo[at], todo[at] + step
            take = decided[q] & (np.abs(z[p] - z[q]) <= jump_rel * np.minimum(z[p], z[q]))
            flat[p[take]] = flat[q[take]]
            decided[p[take]] = True
            left[at[take]] = False
        if left.all():
            return
        todo, rows, cols = todo[left], rows[left], cols[left]
