"""Training batches of OVE6D views rendered by MuJoCo, preprocessed exactly as queries are.

Per object, ``views_per_object`` anchor viewpoints ``R`` (a share of them 10-45° from another
anchor: hard negatives). For each anchor: ``V`` rendered at ``R`` (clean, codebook-like) and
``V_θ`` at ``Rz(θ) R`` (same viewpoint, turned in-plane; augmented, query-like). The paper's
``V_γ`` (another viewpoint) is the nearest other anchor of the same object, so no extra render.

Rendering goes straight into a small object-centred canvas whose focal already matches the
zoomed crop (no full frame), preprocessed like any query (:class:`ove6d.views.ViewRenderer`).
Symmetric objects: pairs whose viewpoints coincide up to a symmetry (and pairs within
``same_view_deg``) are flagged in ``ignore`` so they are never used as negatives.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ove6d.config import check_fields
from ove6d.mesh import ObjectModel
from ove6d.training.augment import AugmentConfig
from ove6d.transforms import axis_angle_matrix, inplane_rotation, random_rotations
from ove6d.views import ViewRenderer


@dataclass(frozen=True)
class TripletConfig:
    objects_per_batch: int = field(default=8, metadata={"help": "objects per batch"})
    views_per_object: int = field(default=12, metadata={"help": "anchor viewpoints per object"})
    hard_fraction: float = field(default=0.5, metadata={"help": "anchors 10-45° from another"})
    distance_factors: tuple[float, ...] = field(default=(4.0, 7.0),
                                                metadata={"help": "camera distance / diameter"})
    crop_margin: float = field(default=1.3, metadata={"help": "crop side / diameter"})
    canvas_scale: float = field(default=1.5, metadata={"help": "render canvas side / crop side"})
    same_view_deg: float = field(default=8.0, metadata={"help": "closer pairs are not negatives"})

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class TripletBatch:
    """Arrays of one batch, N = objects × views.

    Attributes:
        anchors: (N, S, S) float32 clean crops ``V``.
        queries: (N, S, S) float32 augmented in-plane-rotated crops ``V_θ``.
        theta_rad: (N,) in-plane angle with ``query ≈ rotate(anchor, θ)``.
        R_anchor: (N, 3, 3) anchor rotations in the anchor crop's virtual camera.
        object_index: (N,) index into the sampler's objects.
        negative: (N,) index of each anchor's ``V_γ`` (same object, another viewpoint).
        ignore: (N, N) bool, pairs that must not be negatives (same viewpoint up to symmetry).
    """

    anchors: np.ndarray
    queries: np.ndarray
    theta_rad: np.ndarray
    R_anchor: np.ndarray
    object_index: np.ndarray
    negative: np.ndarray
    ignore: np.ndarray

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


class TripletSampler:
    """Renders :class:`TripletBatch` es from a fixed list of objects.

    Args:
        objects: training objects (meshes in metres, symmetries).
        input_size: crop side S of the network.
        config: batch composition; augment: query augmentation.
    """

    def __init__(self, objects: list[ObjectModel], input_size: int,
                 config: TripletConfig | None = None, augment: AugmentConfig | None = None) -> None:
        if len(objects) < 2:
            raise ValueError("TripletSampler needs at least 2 objects")
        self.objects = objects
        self.size = int(input_size)
        self.config = config or TripletConfig()
        self.augment = augment or AugmentConfig()
        self.views = ViewRenderer([o.mesh for o in objects], [o.diameter_m for o in objects],
                                  self.size,
                                  self.config.crop_margin, self.config.canvas_scale)

    def render_crops(self, index: int, R: np.ndarray, distance_m: float,
                     rng: np.random.Generator | None = None,
                     augment: AugmentConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
        """See :meth:`ove6d.views.ViewRenderer.render_crops`; ``augment`` defaults to the
        sampler's own (used when ``rng`` is given)."""
        return self.views.render_crops(index, R, distance_m, rng, augment or self.augment)

    def sample(self, rng: np.random.Generator, part: int = 0, parts: int = 1) -> TripletBatch:
        """A batch of ``objects_per_batch`` blocks, one per chosen object, each rendered from
        its own seed stream (drawn from ``rng`` with the objects); ``part`` of ``parts``: only
        that contiguous share of the blocks (a rank's share under data-parallel training; the
        parts of one ``rng`` state together are the whole batch).

        Raises:
            ValueError: ``parts`` does not divide ``objects_per_batch``, or ``part`` is not
                below ``parts``.
        """
        cfg = self.config
        if parts < 1 or cfg.objects_per_batch % parts or not 0 <= part < parts:
            raise ValueError(f"part {part} of {parts}: the parts must split the "
                             f"{cfg.objects_per_batch} objects of a batch evenly")
        chosen = rng.choice(len(self.objects), size=cfg.objects_per_batch,
                            replace=len(self.objects) < cfg.objects_per_batch)
        seeds = rng.integers(0, 2**63, size=len(chosen))
        share = cfg.objects_per_batch // parts
        blocks = [self._block(int(chosen[j]), np.random.default_rng(seeds[j]))
                  for j in range(part * share, (part + 1) * share)]
        return assemble_batch(blocks, self.objects, cfg.same_view_deg)

    def _block(self, index: int, rng: np.random.Generator) -> ViewBlock:
        cfg = self.config
        R = _anchor_rotations(rng, cfg.views_per_object, cfg.hard_fraction)
        theta = rng.uniform(-np.pi, np.pi, size=len(R))
        distance = rng.uniform(*cfg.distance_factors) * self.views.diameters[index]
        V, R_virtual = self.render_crops(index, R, distance)
        Q, _ = self.render_crops(index, inplane_rotation(theta) @ R, distance, rng)
        return ViewBlock(index, V, Q, theta, R_virtual)

    def close(self) -> None:
        self.views.close()


@dataclass(frozen=True)
class ViewBlock:
    """The pairs of one object in a batch: anchors (B, S, S), queries (B, S, S) with
    ``query ≈ rotate(anchor, θ)``, θ (B,) and the anchors' virtual-camera rotations (B, 3, 3)."""

    index: int
    anchors: np.ndarray
    queries: np.ndarray
    theta_rad: np.ndarray
    R_anchor: np.ndarray


def assemble_batch(blocks: Sequence[ViewBlock], objects: Sequence[ObjectModel],
                   same_view_deg: float) -> TripletBatch:
    """One :class:`TripletBatch` from per-object blocks of any sizes (each ≥ 2 pairs).

    Each anchor's negative ``V_γ`` is the nearest other anchor of its block that is not the same
    viewpoint up to the object's symmetry (or within ``same_view_deg``); such pairs, and anchors
    of the same object in different blocks, are flagged in ``ignore``.

    Raises:
        ValueError: a block with fewer than 2 pairs (it would have no negative).
    """
    sizes = [len(b.anchors) for b in blocks]
    if not blocks or min(sizes) < 2:
        raise ValueError(f"every block needs at least 2 pairs, got sizes {sizes}")
    starts = np.cumsum([0, *sizes])
    n = int(starts[-1])
    ignore = np.zeros((n, n), dtype=bool)
    negatives = []
    for block, start in zip(blocks, starts):
        angles = objects[block.index].symmetry.viewpoint_angles(block.R_anchor, block.R_anchor)
        same = angles < np.deg2rad(same_view_deg)
        size = len(block.anchors)
        ignore[start : start + size, start : start + size] = same & ~np.eye(size, dtype=bool)
        masked = np.where(same, np.inf, angles)
        nearest = masked.argmin(axis=1)
        alike = ~np.isfinite(masked.min(axis=1))  # every other view alike: take any
        nearest[alike] = (np.flatnonzero(alike) + 1) % size
        negatives.append(nearest + start)
    # The same object in two blocks: its anchors across blocks are not negatives.
    owner = np.concatenate([np.full(len(b.anchors), b.index) for b in blocks])
    block_of = np.repeat(np.arange(len(blocks)), sizes)
    ignore |= (owner[:, None] == owner[None, :]) & (block_of[:, None] != block_of[None, :])
    return TripletBatch(np.concatenate([b.anchors for b in blocks]).astype(np.float32),
                        np.concatenate([b.queries for b in blocks]).astype(np.float32),
                        np.concatenate([b.theta_rad for b in blocks]).astype(np.float32),
                        np.concatenate([b.R_anchor for b in blocks]), owner,
                        np.concatenate(negatives), ignore)


def _anchor_rotations(rng: np.random.Generator, count: int, hard_fraction: float) -> np.ndarray:
    """``count`` rotations; the last ``hard_fraction`` of them 10-45° away from an earlier one."""
    hard = int(round(count * hard_fraction))
    base = random_rotations(rng, count - hard)
    if hard == 0:
        return base
    parents = base[rng.integers(0, len(base), size=hard)]
    axes = rng.normal(size=(hard, 3))
    angles = np.deg2rad(rng.uniform(10.0, 45.0, size=hard))
    turns = np.stack([axis_angle_matrix(a, g) for a, g in zip(axes, angles)])
    return np.concatenate([base, turns @ parents])
