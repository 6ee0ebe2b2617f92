"""Reader for a ShapeNetCore v2 folder: ``ROOT/<synset>/<model_id>/models/model_normalized.obj``.

Convention: ShapeNet models are y-up and normalised to a unit bounding-box diagonal; objects
come out z-up (rotated +90° about x), recentred, and scaled to a physical size in metres.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ove6d.mesh import load_mesh, recenter, validate_mesh
from ove6d.objects.collision import convex_decomposition
from ove6d.objects.library import DEFAULT_DENSITY_KG_M3, SPLITS, TabletopObject

MODEL_RELPATH = Path("models") / "model_normalized.obj"
_Y_UP_TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])


@dataclass(frozen=True)
class ShapeNetEntry:
    synset: str
    model_id: str
    path: Path

    @property
    def name(self) -> str:
        return f"shapenet-{self.synset}-{self.model_id}"


class ShapeNetCore:
    """Index of a ShapeNetCore v2 tree, optionally restricted to some synsets.

    Args:
        root: folder holding one sub-folder per synset id.
        synsets: synset ids to keep (default: all present).
        size_range_m: objects are scaled so their largest bounding-box side is drawn from this
            range, deterministically per model id (ShapeNet carries no real sizes).

    Raises:
        FileNotFoundError: ``root`` is missing or holds no model.
    """

    def __init__(self, root: str | Path, synsets: list[str] | None = None,
                 size_range_m: tuple[float, float] = (0.08, 0.22)) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"ShapeNet root is not a folder: {self.root}")
        if not 0 < size_range_m[0] <= size_range_m[1]:
            raise ValueError(f"size_range_m must be increasing and positive, got {size_range_m}")
        self.size_range_m = size_range_m
        wanted = set(synsets) if synsets else None
        self.entries = sorted(
            (ShapeNetEntry(p.parents[2].name, p.parents[1].name, p)
             for p in self.root.glob(f"*/*/{MODEL_RELPATH.as_posix()}")
             if wanted is None or p.parents[2].name in wanted),
            key=lambda e: (e.synset, e.model_id))
        if not self.entries:
            raise FileNotFoundError(
                f"no ShapeNetCore v2 models under {self.root} (expected "
                f"<synset>/<model_id>/{MODEL_RELPATH.as_posix()})")

    def __len__(self) -> int:
        return len(self.entries)

    def split(self, name: str) -> list[ShapeNetEntry]:
        """Entries of ``"train"``/``"val"``/``"test"`` by a stable hash of the model id (80/10/10)."""
        if name not in SPLITS[:3]:
            raise ValueError(f"ShapeNet splits are train, val and test, got {name!r}")
        return [e for e in self.entries if _split_of(e.model_id) == name]

    def load(self, entry: ShapeNetEntry, with_collision: bool = False,
             cache_dir: str | Path | None = None) -> TabletopObject:
        """Load one model as a z-up, recentred object of physical size.

        Collision pieces (CoACD, seconds per mesh, cached) are computed only when asked for:
        rendering training views needs none.
        """
        mesh = load_mesh(entry.path, units="m", center=True)
        mesh.apply_transform(_Y_UP_TO_Z_UP)
        rng = np.random.default_rng(zlib.crc32(entry.model_id.encode()))
        mesh.apply_scale(rng.uniform(*self.size_range_m) / float(np.max(mesh.extents)))
        mesh = recenter(mesh)
        validate_mesh(mesh, str(entry.path))
        parts = convex_decomposition(mesh, cache_dir=cache_dir) if with_collision else []
        return TabletopObject(name=entry.name, mesh=mesh, family="shapenet", seed=-1,
                              collision_parts=parts, density_kg_m3=DEFAULT_DENSITY_KG_M3)


def _split_of(model_id: str) -> str:
    bucket = zlib.crc32(model_id.encode()) % 10
    return {8: "val", 9: "test"}.get(bucket, "train")
