"""``ove6d datagen``: training shards from object-centred views, clutter scenes, or both.

``--source views``: :class:`ove6d.training.triplets.TripletSampler` (objects rendered alone,
queries occluded by synthetic shapes). ``--source clutter``:
:class:`envs.clutter_triplets.ClutterTripletSampler` (queries cut from settled MuJoCo clutter
scenes with their true visible masks). ``--source mixed``: even shards views, odd shards
clutter. Same shard format either way (:mod:`ove6d.training.datagen`); the objects are the
train split's, so ``object_index`` means the same in every shard.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

from envs.clutter_triplets import ClutterTripletConfig, ClutterTripletSampler
from ove6d.config import check_fields
from ove6d.objects.library import FamilySet
from ove6d.parallel import ParallelConfig, parallel_map, work_parts
from ove6d.training.augment import AugmentConfig
from ove6d.training.datagen import open_shard_folder, shard_path, write_shards
from ove6d.training.trainer import training_objects
from ove6d.training.triplets import TripletConfig, TripletSampler

Source = Literal["views", "clutter", "mixed"]


@dataclass(frozen=True)
class DatagenConfig:
    out_dir: str = field(default="data/triplets", metadata={"help": "output folder"})
    batches: int = field(default=100, metadata={"help": "number of shards (batches)"})
    input_size: int = field(default=64, metadata={"help": "crop side (the network's)"})
    per_family: int = field(default=30, metadata={"help": "train-split objects a family"})
    families: FamilySet = field(default="tabletop", metadata={
        "help": "families: the tabletop ten (the shipped weights), or all but the "
                "held-out ones (network)"})
    seed: int = field(default=0, metadata={"help": "batch k uses default_rng([seed, k])"})
    source: Source = field(default="views", metadata={
        "help": "queries from object-centred views, clutter scenes, or both (alternating)"})
    scenes: ClutterTripletConfig = field(default_factory=ClutterTripletConfig)
    parallel: ParallelConfig = field(default_factory=ParallelConfig)

    def __post_init__(self) -> None:
        check_fields(self)
        if self.batches < 1:
            raise ValueError(f"batches must be >= 1, got {self.batches}")


def generate(config: DatagenConfig, triplets: TripletConfig | None = None,
             augment: AugmentConfig | None = None) -> Path:
    """Write ``config.batches`` shards and ``dataset.json`` (existing shards are kept); with Ray
    (``config.parallel``) parts of the shards are written by parallel tasks (the same bytes:
    shard k depends on ``seed`` and k only)."""
    triplets = triplets or TripletConfig()
    augment = augment or AugmentConfig()
    objects = training_objects(config.per_family, "train", config.families)
    meta = {"datagen": {k: v for k, v in asdict(config).items() if k != "parallel"},
            "triplets": asdict(triplets), "augment": asdict(augment),
            "sources": [type_.__name__ for type_ in _sampler_types(config.source)],
            "objects": [{"name": o.name, "family": o.family, "seed": o.seed,
                         "diameter_m": o.diameter_m, "symmetry": o.symmetry.to_json()}
                        for o in objects]}
    out = open_shard_folder(config.out_dir, meta)
    todo = [k for k in range(config.batches) if not shard_path(out, k).exists()]
    parts = work_parts(len(todo), config.parallel)
    parallel_map(_write_part, [(config, triplets, augment, [todo[i] for i in part])
                               for part in parts], config.parallel, desc="datagen parts",
                 unit="part")
    return out


def _sampler_types(source: Source) -> list[type]:
    return ([TripletSampler] if source in ("views", "mixed") else []) + \
        ([ClutterTripletSampler] if source in ("clutter", "mixed") else [])


def _write_part(work: tuple[DatagenConfig, TripletConfig, AugmentConfig, list[int]]) -> None:
    """Write some shards (a Ray task, or the whole run in this process)."""
    config, triplets, augment, shards = work
    objects = training_objects(config.per_family, "train", config.families)
    samplers = []
    try:
        for type_ in _sampler_types(config.source):
            samplers.append(TripletSampler(objects, config.input_size, triplets, augment)
                            if type_ is TripletSampler else
                            ClutterTripletSampler(objects, config.input_size, config.scenes,
                                                  triplets, augment))
        write_shards(config.out_dir, samplers, shards, config.seed)
    finally:
        for sampler in samplers:
            sampler.close()
