"""Segmentation training data on disk: one ``.npz`` shard per settled scene, and the folder's
``dataset.json`` (written by ``ove6d seg-datagen``, :mod:`ove6d.apps.seg_datagen`).

A shard holds V views of one scene at the working resolution: ``depth_m`` (V, h, w) float32
(sensor noise applied at full resolution, then resampled), ``labels`` (V, h, w) uint8 (0 = not
an object, k = the scene's k-th object) and ``K`` (V, 3, 3) float64, the working camera's
intrinsics. Shards load with ``np.load(allow_pickle=False)``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

SHARD_KEYS = ("depth_m", "labels", "K")
MAX_BYTES = 4 * 2**30
"""Most bytes of shards a trainer holds in memory (the whole set is read once)."""


def shard_paths(data_dir: str | Path, width_px: int) -> list[Path]:
    """The shards of a ``seg-datagen`` folder, checked against the network's working width.

    Raises:
        FileNotFoundError: no ``dataset.json`` or no shards. ValueError: another width.
    """
    data = Path(data_dir)
    meta_path = data / "dataset.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"{data}: no dataset.json (not an 'ove6d seg-datagen' folder)")
    meta = json.loads(meta_path.read_text())
    made = meta.get("datagen", {}).get("width_px")
    if made != width_px:
        raise ValueError(f"{data}: views are {made} px wide, the network works at {width_px}")
    paths = sorted(p for p in data.glob("shard_*.npz") if not p.name.endswith(".tmp.npz"))
    if not paths:
        raise FileNotFoundError(f"{data}: no shards")
    return paths


def load_shard(path: Path) -> dict[str, np.ndarray]:
    """One shard's arrays; no pickle.

    Raises:
        ValueError: arrays missing or of inconsistent shapes.
    """
    with np.load(path, allow_pickle=False) as data:
        missing = [k for k in SHARD_KEYS if k not in data]
        if missing:
            raise ValueError(f"{path}: shard lacks {missing}")
        arrays = {k: data[k] for k in SHARD_KEYS}
    views = arrays["depth_m"].shape[0]
    if (arrays["depth_m"].ndim != 3 or arrays["labels"].shape != arrays["depth_m"].shape
            or arrays["K"].shape != (views, 3, 3)):
        raise ValueError(f"{path}: inconsistent shapes "
                         f"{ {k: v.shape for k, v in arrays.items()} }")
    return arrays


def load_views(paths: list[Path]) -> dict[str, np.ndarray]:
    """Every view of ``paths`` stacked (``depth_m``, ``labels``, ``K``).

    Raises:
        MemoryError: more than :data:`MAX_BYTES` (train from fewer shards).
    """
    parts = {k: [] for k in SHARD_KEYS}
    total = 0
    for path in paths:
        arrays = load_shard(path)
        total += sum(a.nbytes for a in arrays.values())
        if total > MAX_BYTES:
            raise MemoryError(f"shards past {path.name} exceed {MAX_BYTES / 2**30:.0f} GiB")
        for k in SHARD_KEYS:
            parts[k].append(arrays[k])
    return {k: np.concatenate(v) for k, v in parts.items()}
