"""``ove6d datagen``: write training batches to disk as shards, one ``.npz`` per batch.

Each shard holds the arrays of one :class:`ove6d.training.triplets.TripletBatch` (crops,
in-plane angles, rotations, object indices, negatives, the ignore mask); ``dataset.json`` lists
the objects (name, family, seed, diameter, symmetry) and the configs. Shards load with
``np.load(allow_pickle=False)``; ``ove6d train --data DIR`` trains from them instead of
rendering on the fly (batch k reads shard k mod count).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ove6d.training.augment import AugmentConfig
from ove6d.training.triplets import TripletConfig, TripletSampler

SHARD_KEYS = ("anchors", "queries", "theta_rad", "R_anchor", "object_index", "negative", "ignore")


@dataclass(frozen=True)
class DatagenConfig:
    out_dir: str = field(default="data/triplets", metadata={"help": "output folder"})
    batches: int = field(default=100, metadata={"help": "number of shards (batches)"})
    input_size: int = field(default=64, metadata={"help": "crop side (the network's)"})
    per_family: int = field(default=30, metadata={"help": "train-split objects a family"})
    seed: int = field(default=0, metadata={"help": "batch k uses default_rng([seed, k])"})


def generate(config: DatagenConfig, triplets: TripletConfig | None = None,
             augment: AugmentConfig | None = None) -> Path:
    """Write ``config.batches`` shards and ``dataset.json``; existing shards are kept."""
    from ove6d.training.trainer import training_objects

    triplets = triplets or TripletConfig()
    augment = augment or AugmentConfig()
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    objects = training_objects(config.per_family)
    meta = {"datagen": asdict(config), "triplets": asdict(triplets), "augment": asdict(augment),
            "objects": [{"name": o.name, "family": o.family, "seed": o.seed,
                         "diameter_m": o.diameter_m, "symmetry": o.symmetry.to_json()}
                        for o in objects]}
    (out / "dataset.json").write_text(json.dumps(meta, indent=2))
    sampler = TripletSampler(objects, config.input_size, triplets, augment)
    for k in tqdm(range(config.batches), desc="datagen", unit="batch"):
        path = out / f"shard_{k:06d}.npz"
        if path.exists():
            continue
        arrays = sampler.sample(np.random.default_rng([config.seed, k])).to_arrays()
        tmp = path.with_name(path.stem + ".tmp.npz")
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
    sampler.close()
    return out


def shard_paths(data_dir: str | Path, input_size: int) -> list[Path]:
    """The shards of a datagen folder, checked against the network's crop size."""
    data = Path(data_dir)
    meta_path = data / "dataset.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"{data}: no dataset.json (not an 'ove6d datagen' folder)")
    meta = json.loads(meta_path.read_text())
    if meta["datagen"]["input_size"] != input_size:
        raise ValueError(f"{data}: crops are {meta['datagen']['input_size']} px, the network "
                         f"takes {input_size} px")
    paths = sorted(data.glob("shard_*.npz"))
    paths = [p for p in paths if not p.name.endswith(".tmp.npz")]
    if not paths:
        raise FileNotFoundError(f"{data}: no shards")
    return paths


def load_shard(path: Path) -> dict[str, np.ndarray]:
    """One batch's arrays; no pickle. Raises ValueError on a shard missing arrays."""
    with np.load(path, allow_pickle=False) as data:
        missing = [k for k in SHARD_KEYS if k not in data]
        if missing:
            raise ValueError(f"{path}: shard lacks {missing}")
        return {k: data[k] for k in SHARD_KEYS}
