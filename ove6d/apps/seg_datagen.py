"""``ove6d seg-datagen``: segmentation training shards from settled MuJoCo clutter scenes.

Shard k settles one scene of a preset drawn from ``clutters`` with a pool drawn from the
training split of the chosen families (the test split and the held-out families stay
unseen), through a camera whose intrinsics are the LINEMOD camera's jittered, and renders
``cameras`` random views of it; each view gets a sensor noise level drawn from ``noise``.
Everything comes from ``default_rng([seed, k])``, so shards are resumable (those on disk are
kept) and written by parallel tasks alike (``--ray-workers``). Format: :mod:`ove6d.segmentation.shards`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
from tqdm import tqdm

from envs.scene import ClutterLevel, ClutterScene, clutter_config
from envs.sensor import DepthNoiseLevel, apply_depth_noise
from ove6d.camera import Camera
from ove6d.config import check_fields
from ove6d.files import write_atomically
from ove6d.objects.library import FamilySet
from ove6d.parallel import ParallelConfig, parallel_map, work_parts
from ove6d.segmentation.features import resample_labels, to_working
from ove6d.training.datagen import open_shard_folder, shard_path
from ove6d.training.trainer import training_objects

FOCAL_JITTER = (0.8, 1.25)
"""Focal lengths of a shard's camera: the LINEMOD camera's times U(this)."""
PRINCIPAL_JITTER_PX = 15.0


@dataclass(frozen=True)
class SegDatagenConfig:
    out_dir: str = field(default="data/segmentation", metadata={"help": "output folder"})
    batches: int = field(default=300, metadata={
        "help": "number of shards (one settled scene each)"})
    cameras: int = field(default=24, metadata={"help": "views of each scene"})
    width_px: int = field(default=160, metadata={"help": "working width the views are kept at"})
    per_family: int = field(default=10, metadata={"help": "train-split objects a family"})
    families: FamilySet = field(default="network", metadata={
        "help": "families: every family but the held-out ones (network), or the tabletop ten"})
    clutters: tuple[ClutterLevel, ...] = field(default=("light", "dense", "bin"), metadata={
        "help": "clutter presets, in turn"})
    noise: tuple[DepthNoiseLevel, ...] = field(default=("none", "low", "kinect", "high"),
                                               metadata={"help": "sensor noise levels drawn "
                                                                 "per view"})
    seed: int = field(default=0, metadata={"help": "shard k uses default_rng([seed, k])"})
    parallel: ParallelConfig = field(default_factory=ParallelConfig)

    def __post_init__(self) -> None:
        check_fields(self)
        if self.batches < 1 or self.cameras < 1 or self.per_family < 1:
            raise ValueError(f"batches, cameras and per_family must be >= 1, got "
                             f"{self.batches}, {self.cameras}, {self.per_family}")
        if not (self.clutters and self.noise):
            raise ValueError("clutters and noise need at least one level each")


def generate(config: SegDatagenConfig) -> Path:
    """Write the missing shards of ``config.batches`` and ``dataset.json``; returns the folder."""
    objects = training_objects(config.per_family, "train", config.families)
    meta = {"datagen": {k: v for k, v in asdict(config).items() if k != "parallel"},
            "objects": [{"name": o.name, "family": o.family} for o in objects]}
    out = open_shard_folder(config.out_dir, meta)
    todo = [k for k in range(config.batches) if not shard_path(out, k).exists()]
    parts = work_parts(len(todo), config.parallel)
    parallel_map(_write_part, [(config, [todo[i] for i in part]) for part in parts],
                 config.parallel, desc="seg-datagen parts", unit="part")
    return out


def scene_views(objects: list, config: SegDatagenConfig, rng: np.random.Generator
                ) -> dict[str, np.ndarray]:
    """One shard's arrays: a settled scene seen by ``config.cameras`` cameras."""
    clutter = config.clutters[int(rng.integers(len(config.clutters)))]
    scene_config = clutter_config(clutter, pool_size=len(objects))
    pool = rng.choice(len(objects), size=scene_config.objects_max, replace=False)
    camera = _jittered_camera(rng)
    scene = ClutterScene([objects[i] for i in pool], scene_config, camera)
    depths, labels, Ks = [], [], []
    try:
        scene.reset(rng)
        for _ in range(config.cameras):
            scene.place_camera(*scene.sample_camera(rng))
            frame = scene.render(full_masks=False)
            level = config.noise[int(rng.integers(len(config.noise)))]
            noisy = apply_depth_noise(frame.depth_m, camera, level, rng)
            working = to_working(noisy, camera, config.width_px)
            depths.append(working.depth_m)
            labels.append(resample_labels(frame.labels, working.depth_m.shape).astype(np.uint8))
            Ks.append(working.camera.K)
    finally:
        scene.close()
    return {"depth_m": np.stack(depths), "labels": np.stack(labels), "K": np.stack(Ks)}


def _jittered_camera(rng: np.random.Generator) -> Camera:
    base = Camera.linemod()
    focal = rng.uniform(*FOCAL_JITTER)
    du, dv = rng.uniform(-PRINCIPAL_JITTER_PX, PRINCIPAL_JITTER_PX, size=2)
    return Camera(base.width, base.height, base.fx * focal, base.fy * focal, base.cx + du,
                  base.cy + dv, base.znear_m, base.zfar_m)


def _write_part(work: tuple[SegDatagenConfig, list[int]]) -> None:
    """Write some shards (a Ray task, or the whole run in this process)."""
    config, shards = work
    objects = training_objects(config.per_family, "train", config.families)
    for k in tqdm(shards, desc="seg-datagen", unit="scene"):
        path = shard_path(config.out_dir, k)
        if path.exists():
            continue
        arrays = scene_views(objects, config, np.random.default_rng([config.seed, k]))
        write_atomically(path, partial(np.savez_compressed, **arrays))
