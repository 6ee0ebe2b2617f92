"""The tabletop object library: procedural families by ``(family, seed)``, user mesh files,
train/validation/test splits and families held out of training entirely.

Convention: metres, canonical frame at the bounding-box centre, z up as generated.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Literal, get_args

import numpy as np
import trimesh

from ove6d.mesh import ObjectModel, load_mesh, recenter
from ove6d.objects.collision import DecompositionConfig, convex_decomposition
from ove6d.objects.families import TABLETOP_FAMILIES
from ove6d.objects.wide_families import WIDE_FAMILIES
from ove6d.symmetry import Symmetry
from ove6d.symmetry_detection import mesh_file_symmetry

FAMILIES = {**TABLETOP_FAMILIES, **WIDE_FAMILIES}
"""Family name -> generator, tabletop families first. Order is part of the public contract."""
HELDOUT_FAMILIES = ("mug", "bracket")
"""Never used for training: the "unseen category" test objects."""
TRAIN_FAMILIES = tuple(f for f in TABLETOP_FAMILIES if f not in HELDOUT_FAMILIES)
"""The tabletop families of the scenes' pools (train/val/test splits of envs and benchmarks)."""
NETWORK_FAMILIES = tuple(f for f in FAMILIES if f not in HELDOUT_FAMILIES)
"""What the network trains on: the tabletop families and the training-breadth ones
(:mod:`ove6d.objects.wide_families`)."""
FamilySet = Literal["network", "tabletop"]
"""Names of the training family sets: :data:`NETWORK_FAMILIES` or :data:`TRAIN_FAMILIES`."""
Split = Literal["train", "val", "test", "heldout"]
SPLITS: tuple[str, ...] = get_args(Split)
DEFAULT_DENSITY_KG_M3 = 800.0


@dataclass(frozen=True, eq=False)
class TabletopObject(ObjectModel):
    """An :class:`ObjectModel` with what physics needs.

    Attributes:
        family: procedural family name, or ``"user"`` / ``"shapenet"``.
        seed: generator seed (-1 for files).
        collision_parts: convex pieces in the canonical frame (metres).
        density_kg_m3: material density; mass = density × mesh volume.
    """

    family: str = "user"
    seed: int = -1
    collision_parts: list[trimesh.Trimesh] = field(default_factory=list)
    density_kg_m3: float = DEFAULT_DENSITY_KG_M3

    @cached_property
    def volume_m3(self) -> float:
        """Enclosed volume; the convex hull's for meshes that are not watertight."""
        mesh = self.mesh if self.mesh.is_watertight else self.mesh.convex_hull
        return float(abs(mesh.volume))

    @cached_property
    def mass_kg(self) -> float:
        return self.density_kg_m3 * self.volume_m3

    def metadata(self) -> dict:
        """JSON-safe summary: family, seed, diameter, extents, symmetry, volume, mass."""
        return {"name": self.name, "family": self.family, "seed": self.seed,
                "diameter_m": self.diameter_m, "extents_m": self.extents_m.tolist(),
                "symmetry": self.symmetry.kind, "volume_m3": self.volume_m3,
                "mass_kg": self.mass_kg, "collision_parts": len(self.collision_parts)}


def object_name(family: str, seed: int) -> str:
    return f"{family}-{seed:05d}"


def object_key(name: str) -> tuple[str, int] | None:
    """``(family, seed)`` of a procedural object's name (:func:`object_name`), else None."""
    family, _, seed = name.rpartition("-")
    if family in FAMILIES and len(seed) == 5 and seed.isdigit():
        return family, int(seed)
    return None


def make_object(family: str, seed: int) -> TabletopObject:
    """The procedural object ``(family, seed)``: same arguments, same object, on any machine."""
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}; choose from {sorted(FAMILIES)}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng([zlib.crc32(family.encode()), int(seed)])
    shape = FAMILIES[family](rng)
    offset = -np.asarray(shape.mesh.bounds).mean(axis=0)
    mesh = recenter(shape.mesh)
    parts = [p.copy().apply_translation(offset) for p in shape.collision_parts]
    return TabletopObject(name=object_name(family, int(seed)), mesh=mesh,
                          symmetry=shape.symmetry, family=family, seed=int(seed),
                          collision_parts=parts, density_kg_m3=float(shape.density_kg_m3))


def split_of(family: str, seed: int) -> str:
    """Split of a procedural object: held-out families are ``"heldout"``; otherwise seeds ending
    in 0-7 are train, 8 validation, 9 test."""
    if family in HELDOUT_FAMILIES:
        return "heldout"
    return {8: "val", 9: "test"}.get(seed % 10, "train")


def per_family_for(split: str, objects: int, given: int = 0, least: int = 2) -> int:
    """Objects per family of a pool of ``split``: ``given`` when it is > 0, else the fewest
    (at least ``least``) that make ``objects`` objects, enough for scenes of that many."""
    if given > 0:
        return given
    families = len(HELDOUT_FAMILIES if split == "heldout" else TRAIN_FAMILIES)
    return max(least, -(-objects // families))


def family_set(name: FamilySet) -> tuple[str, ...]:
    """The families of a training family set (see :data:`FamilySet`)."""
    sets = {"network": NETWORK_FAMILIES, "tabletop": TRAIN_FAMILIES}
    if name not in sets:
        raise ValueError(f"unknown family set {name!r}; choose from {sorted(sets)}")
    return sets[name]


def split_keys(split: str, per_family: int, families: tuple[str, ...] | None = None
               ) -> list[tuple[str, int]]:
    """The first ``per_family`` ``(family, seed)`` keys of ``split`` for each family, in a fixed
    order (families in library order, seeds ascending)."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; choose from {SPLITS}")
    if families is None:
        families = HELDOUT_FAMILIES if split == "heldout" else TRAIN_FAMILIES
    keys = []
    for family in families:
        seed, found = 0, 0
        while found < per_family:
            if split_of(family, seed) == split:
                keys.append((family, seed))
                found += 1
            seed += 1
    return keys


def load_user_object(path: str | Path, units: str = "m", name: str | None = None,
                     symmetry: Symmetry | None = None, density_kg_m3: float = DEFAULT_DENSITY_KG_M3,
                     cache_dir: str | Path | None = None,
                     decomposition: DecompositionConfig | None = None) -> TabletopObject:
    """A mesh file as a tabletop object (recentred); collision pieces from CoACD
    (:func:`~ove6d.objects.collision.convex_decomposition` with ``decomposition``: a worker
    process bounded in time and memory, cached by mesh hash in ``cache_dir``); the symmetry
    given, else the file's (:func:`~ove6d.symmetry_detection.mesh_file_symmetry`: a
    ``STEM.symmetry.json`` beside it, or detected)."""
    path = Path(path)
    raw = load_mesh(path, units=units, center=False)
    mesh = recenter(raw)
    if symmetry is None:
        shift = np.asarray(mesh.bounds).mean(axis=0) - np.asarray(raw.bounds).mean(axis=0)
        symmetry = mesh_file_symmetry(path, mesh, shift)
    return TabletopObject(name=name or path.stem, mesh=mesh, symmetry=symmetry,
                          family="user", seed=-1,
                          collision_parts=convex_decomposition(mesh, decomposition,
                                                               cache_dir=cache_dir),
                          density_kg_m3=density_kg_m3)
