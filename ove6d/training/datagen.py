"""Training batches on disk: shards, one ``.npz`` per batch, and the folder's ``dataset.json``.

Each shard holds the arrays of one :class:`ove6d.training.triplets.TripletBatch` (crops,
in-plane angles, rotations, object indices, negatives, the ignore mask); ``dataset.json``
describes how they were made (the writer's configs and the objects). Shards load with
``np.load(allow_pickle=False)``; ``ove6d train --data DIR`` trains from them instead of
rendering on the fly (batch k reads shard k mod count). ``ove6d datagen``
(:mod:`ove6d.apps.datagen`) chooses the samplers: object-centred views, clutter scenes or both.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Protocol

import numpy as np
from tqdm import tqdm

from ove6d.files import write_atomically
from ove6d.training.triplets import TripletBatch

SHARD_KEYS = ("anchors", "queries", "theta_rad", "R_anchor", "object_index", "negative", "ignore")


class BatchSampler(Protocol):
    def sample(self, rng: np.random.Generator) -> TripletBatch: ...


def open_shard_folder(out_dir: str | Path, meta: dict) -> Path:
    """Create (or reopen) a shard folder and write its ``dataset.json``. ``meta`` is JSON-able,
    with ``meta["datagen"]["input_size"]``.

    Raises:
        ValueError: the folder holds shards made with other settings (``meta`` differs in
            anything but the number of batches).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta_path = out / "dataset.json"
    meta = json.loads(json.dumps(meta))  # as it reads back (tuples become lists)
    if meta_path.is_file():
        old = json.loads(meta_path.read_text())
        if _without_batches(old) != _without_batches(meta):
            raise ValueError(f"{out} holds shards made with other settings; use a new folder")
    write_atomically(meta_path, lambda p: Path(p).write_text(json.dumps(meta, indent=2)))
    return out


def shard_path(out_dir: str | Path, k: int) -> Path:
    return Path(out_dir) / f"shard_{k:06d}.npz"


def write_shards(out_dir: str | Path, samplers: Sequence[BatchSampler], shards: Sequence[int],
                 seed: int) -> None:
    """Write the shards ``shards``: shard k is ``samplers[k % len(samplers)]``'s batch for
    ``default_rng([seed, k])``, written atomically; shards already there are kept, so an
    interrupted run resumes, and writers of disjoint shards can run side by side."""
    for k in tqdm(shards, desc="datagen", unit="batch"):
        path = shard_path(out_dir, k)
        if path.exists():
            continue
        arrays = samplers[k % len(samplers)].sample(np.random.default_rng([seed, k])).to_arrays()
        write_atomically(path, partial(np.savez_compressed, **arrays))


def _without_batches(meta: dict) -> dict:
    return {**meta, "datagen": {k: v for k, v in meta.get("datagen", {}).items()
                                if k not in ("batches", "out_dir")}}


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
