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
from ove6d.training.augment import AugmentConfig
from ove6d.training.datagen import write_shards
from ove6d.training.trainer import training_objects
from ove6d.training.triplets import TripletConfig, TripletSampler

Source = Literal["views", "clutter", "mixed"]


@dataclass(frozen=True)
class DatagenConfig:
    out_dir: str = field(default="data/triplets", metadata={"help": "output folder"})
    batches: int = field(default=100, metadata={"help": "number of shards (batches)"})
    input_size: int = field(default=64, metadata={"help": "crop side (the network's)"})
    per_family: int = field(default=30, metadata={"help": "train-split objects a family"})
    seed: int = field(default=0, metadata={"help": "batch k uses default_rng([seed, k])"})
    source: Source = field(default="views", metadata={
        "help": "queries from object-centred views, clutter scenes, or both (alternating)"})
    scenes: ClutterTripletConfig = field(default_factory=ClutterTripletConfig)

    def __post_init__(self) -> None:
        check_fields(self)
        if self.batches < 1:
            raise ValueError(f"batches must be >= 1, got {self.batches}")


def generate(config: DatagenConfig, triplets: TripletConfig | None = None,
             augment: AugmentConfig | None = None) -> Path:
    """Write ``config.batches`` shards and ``dataset.json`` (existing shards are kept)."""
    triplets = triplets or TripletConfig()
    augment = augment or AugmentConfig()
    objects = training_objects(config.per_family)
    samplers = []
    if config.source in ("views", "mixed"):
        samplers.append(TripletSampler(objects, config.input_size, triplets, augment))
    if config.source in ("clutter", "mixed"):
        samplers.append(ClutterTripletSampler(objects, config.input_size, config.scenes,
                                              triplets, augment))
    meta = {"datagen": asdict(config), "triplets": asdict(triplets), "augment": asdict(augment),
            "sources": [type(s).__name__ for s in samplers],
            "objects": [{"name": o.name, "family": o.family, "seed": o.seed,
                         "diameter_m": o.diameter_m, "symmetry": o.symmetry.to_json()}
                        for o in objects]}
    try:
        return write_shards(config.out_dir, samplers, config.batches, config.seed, meta)
    finally:
        for sampler in samplers:
            sampler.close()
