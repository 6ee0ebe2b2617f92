"""``ove6d train``: the OVE6D network trained on MuJoCo-rendered views of procedural objects.

Losses as in the paper (weights 100 / 10 / 1, margins 0.1) with the viewpoint loss switchable
between the paper's margin ranking and in-batch InfoNCE. Adam, cosine learning rate
1e-3 -> 1e-5, weight decay 1e-5. Batch k is drawn from ``default_rng([seed, k])`` so a resumed
run sees exactly the batches it would have seen. Checkpoints: ``model.safetensors``,
``optimizer.safetensors`` and ``state.json`` in the run folder, every few minutes; a log
``train_log.csv``. Nothing is unpickled on load. Under ``torchrun`` the ranks share each batch
and compute the step one process would (:mod:`ove6d.training.distributed`).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from ove6d.config import check_fields
from ove6d.devices import DeviceName, module_device, resolve_device
from ove6d.network import PRESETS, NetworkConfig, OVE6DNet, angle_to_cos_sin, rotate_images
from ove6d.objects.library import FamilySet, family_set, make_object, split_keys
from ove6d.pretrained import load_network, weights_path
from ove6d.training import distributed
from ove6d.training.augment import AugmentConfig
from ove6d.training.checkpoint import previous_wall_s, restore_checkpoint, write_checkpoint
from ove6d.training.datagen import load_shard, shard_paths
from ove6d.training.distributed import World
from ove6d.training.losses import (
    inplane_loss,
    verification_loss,
    viewpoint_infonce_loss,
    viewpoint_margin_loss,
)
from ove6d.training.triplets import TripletConfig, TripletSampler

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainConfig:
    out_dir: str = field(default="runs/ove6d", metadata={"help": "run folder (resumed if present)"})
    preset: Literal["paper", "cpu", "tiny"] = field(default="cpu", metadata={
        "help": "network preset"})
    steps: int = field(default=6000, metadata={"help": "optimizer steps (cosine schedule length)"})
    max_minutes: float = field(default=0.0, metadata={"help": "stop after this long (0: never)"})
    stop_at: int = field(default=0, metadata={"help": "pause at this step (0: never); rerun"})
    seed: int = field(default=0, metadata={"help": "seed of batches and initialisation"})
    lr: float = field(default=1e-3, metadata={"help": "initial learning rate"})
    lr_min: float = field(default=1e-5, metadata={"help": "final learning rate"})
    weight_decay: float = field(default=1e-5, metadata={"help": "Adam weight decay"})
    vp_loss: Literal["infonce", "margin"] = field(default="infonce", metadata={
        "help": "viewpoint loss"})
    temperature: float = field(default=0.1, metadata={"help": "InfoNCE temperature"})
    weight_vp: float = field(default=100.0, metadata={"help": "viewpoint loss weight"})
    weight_ocv: float = field(default=10.0, metadata={"help": "verification loss weight"})
    weight_ior: float = field(default=1.0, metadata={"help": "in-plane loss weight"})
    margin: float = field(default=0.1, metadata={"help": "ranking margins"})
    per_family: int = field(default=30, metadata={"help": "train-split objects a family"})
    families: FamilySet = field(default="tabletop", metadata={
        "help": "families to train on: the tabletop ten (the shipped weights), or every one "
                "but the held-out ones (network)"})
    data: str = field(default="", metadata={"help": "'ove6d datagen' folder (default: render)"})
    init: str = field(default="", metadata={
        "help": "start from these weights (shipped name or .safetensors): fine-tuning"})
    bf16: bool = field(default=True, metadata={"help": "bfloat16 autocast (CPU AMX)"})
    workers: int = field(default=1, metadata={"help": "render processes (0: in the trainer)"})
    threads: int = field(default=0, metadata={"help": "torch threads (0: all cores)"})
    device: DeviceName = field(default="cpu", metadata={
        "help": "where the network trains: cpu, cuda, or auto (cuda when torch sees a GPU); "
                "data-parallel ranks (torchrun) train on the CPU"})
    checkpoint_minutes: float = field(default=3.0, metadata={"help": "checkpoint period"})
    log_every: int = field(default=20, metadata={"help": "steps between log rows"})
    val_every: int = field(default=200, metadata={"help": "steps between validations"})

    def __post_init__(self) -> None:
        check_fields(self)
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps}")


def training_objects(per_family: int, split: str = "train", families: FamilySet = "tabletop"
                     ) -> list:
    """Procedural objects of a split of a family set (never the held-out families): ``"network"``,
    every family but the held-out ones, or ``"tabletop"``, the scenes' ten."""
    return [make_object(f, s) for f, s in split_keys(split, per_family, family_set(families))]


@torch.no_grad()
def validate(model: OVE6DNet, batches: list[dict[str, torch.Tensor]], config: TrainConfig
             ) -> dict[str, float]:
    """Losses and in-batch retrieval accuracy (query -> its own anchor ranked first among
    the batch's anchors, symmetry-equivalent pairs excluded) on fixed validation batches."""
    model.eval()
    device = module_device(model)
    sums: dict[str, float] = {}
    for batch in batches:
        batch = {k: v.to(device) for k, v in batch.items()}
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=config.bf16):
            losses = compute_losses(model, batch, config)
            n = len(batch["anchors"])
            features = model.features(torch.cat([batch["anchors"], batch["queries"]]).unsqueeze(1))
            e = model.embed(features).float()
        similarity = (e[n:] @ e[:n].T).masked_fill(batch["ignore"], float("-inf"))
        accuracy = (similarity.argmax(dim=1) == torch.arange(n, device=device)).float().mean()
        for k, v in {**losses, "top1": accuracy}.items():
            sums[k] = sums.get(k, 0.0) + float(v) / len(batches)
    model.train()
    return sums


class _Batches(torch.utils.data.IterableDataset):
    """Batches ``start, start + 1, ...``: read from shards, or rendered in whichever process
    iterates (this rank's share of each, see :meth:`TripletSampler.sample`)."""

    def __init__(self, objects: tuple[int, FamilySet], input_size: int, triplets: TripletConfig,
                 augment: AugmentConfig, seed: int, start: int, data: str = "",
                 world: World = distributed.ALONE) -> None:
        if data and world.size > 1:
            raise ValueError("--data shards hold whole batches; data-parallel training renders "
                             "its batches (leave out --data under torchrun)")
        self.args = (objects, input_size, triplets, augment)
        self.seed, self.start, self.world = seed, start, world
        self.shards = shard_paths(data, input_size) if data else []

    def __iter__(self) -> Iterator[dict[str, np.ndarray]]:
        (per_family, families), input_size, triplets, augment = self.args
        step = self.start
        while self.shards:
            yield load_shard(self.shards[step % len(self.shards)])
            step += 1
        sampler = TripletSampler(training_objects(per_family, "train", families), input_size,
                                 triplets, augment)
        while True:
            rng = np.random.default_rng([self.seed, step])
            yield sampler.sample(rng, self.world.rank, self.world.size).to_arrays()
            step += 1


def compute_losses(model: OVE6DNet, batch: dict[str, torch.Tensor], config: TrainConfig,
                   world: World = distributed.ALONE) -> dict[str, torch.Tensor]:
    """All three losses and their weighted sum for one batch (see the module docstring); in a
    ``world`` of several ranks, ``batch`` is this rank's share and InfoNCE spans the whole."""
    anchors = batch["anchors"].unsqueeze(1)
    queries = batch["queries"].unsqueeze(1)
    n = len(anchors)
    memory = torch.channels_last
    features = model.features(torch.cat([anchors, queries]).contiguous(memory_format=memory))
    f_anchor, f_query = features[:n], features[n:]
    e_anchor, e_query = model.embed(f_anchor).float(), model.embed(f_query).float()
    negative = batch["negative"]
    if config.vp_loss == "infonce":
        ignore = distributed.gather_ignore(batch["ignore"], batch["object_index"], world)
        vp = viewpoint_infonce_loss(distributed.gather_rows(e_query, world),
                                    distributed.gather_rows(e_anchor, world), ignore,
                                    config.temperature)
    else:
        vp = viewpoint_margin_loss(e_anchor, e_query, e_anchor[negative], config.margin)
    true = angle_to_cos_sin(batch["theta_rad"])
    predicted = model.inplane(f_query, f_anchor).float()
    ior = inplane_loss(anchors, predicted, true)
    rotated = rotate_images(f_anchor, true.to(f_anchor.dtype))
    s_pos = model.verify(f_query, rotated).float()
    s_neg = model.verify(f_query[negative], rotated).float()
    ocv = verification_loss(s_pos, s_neg, config.margin)
    total = config.weight_vp * vp + config.weight_ocv * ocv + config.weight_ior * ior
    return {"loss": total, "vp": vp, "ocv": ocv, "ior": ior}


class _Losses(nn.Module):
    """:func:`compute_losses` as a module, for ``DistributedDataParallel`` to wrap."""

    def __init__(self, model: OVE6DNet, config: TrainConfig, world: World) -> None:
        super().__init__()
        self.model, self.config, self.world = model, config, world

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return compute_losses(self.model, batch, self.config, self.world)


def train(config: TrainConfig, triplets: TripletConfig | None = None,
          augment: AugmentConfig | None = None) -> Path:
    """Train (or resume) into ``config.out_dir``; returns the run folder. Under ``torchrun``,
    every rank calls this (see :mod:`ove6d.training.distributed`)."""
    triplets = triplets or TripletConfig()
    world = distributed.world_from_env()
    if triplets.objects_per_batch % world.size:
        raise ValueError(f"{world.size} ranks cannot share the {triplets.objects_per_batch} "
                         f"objects of a batch evenly (--objects-per-batch)")
    distributed.start(world)
    try:
        return _train(config, triplets, augment or AugmentConfig(), world)
    finally:
        distributed.stop(world)


def _train(config: TrainConfig, triplets: TripletConfig, augment: AugmentConfig,
           world: World) -> Path:
    device = resolve_device(config.device)
    if world.size > 1 and device.type != "cpu":
        raise ValueError(f"data-parallel training (torchrun, {world.size} ranks) runs on the CPU "
                         f"(gloo); got device {config.device!r}")
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if config.threads or world.local_size > 1:
        torch.set_num_threads(config.threads or max(1, (os.cpu_count() or 1) // world.local_size))
    torch.manual_seed(config.seed)
    net_config = PRESETS[config.preset]
    model = OVE6DNet(net_config).to(device, memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr,
                                 weight_decay=config.weight_decay)
    step = _resume(out, model, optimizer, config, net_config, triplets, augment)
    if step == 0 and config.init:
        _initialise(model, config.init, net_config)
    if step >= config.steps:
        _log.info("%s: already trained for %d steps", out, step)
        return out
    losses_of = _Losses(model, config, world)
    if world.size > 1:
        distributed.synchronise_batch_norm(model, world)
        losses_of = torch.nn.parallel.DistributedDataParallel(losses_of)
    data = _Batches((config.per_family, config.families), net_config.input_size, triplets, augment,
                    config.seed, step, config.data, world)
    # Workers are spawned, not forked: a forked child inherits this process's GL state, which
    # is fork-safe only with llvmpipe's rasteriser threads off (ove6d.gl), and a user may
    # have turned them on.
    loader = torch.utils.data.DataLoader(
        data, batch_size=None, num_workers=config.workers,
        prefetch_factor=4 if config.workers else None,
        multiprocessing_context="spawn" if config.workers else None)
    log = _Log(out / "train_log.csv") if world.main else None
    val_batches = (_validation_batches(config.families, net_config.input_size, triplets, augment,
                                       config.seed)
                   if world.main else [])
    start = time.perf_counter()
    last_checkpoint = start
    previous_wall = previous_wall_s(out)
    meter: dict[str, float] = {}
    images = 0
    model.train()
    bar = tqdm(total=config.steps, initial=step, desc="train", unit="step", dynamic_ncols=True,
               disable=not world.main)
    try:
        for arrays in loader:
            if step >= config.steps:
                break
            lr = _cosine_lr(step, config)
            for group in optimizer.param_groups:
                group["lr"] = lr
            batch = {k: torch.as_tensor(v).to(device) for k, v in arrays.items()}
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=config.bf16):
                losses = losses_of(batch)
            optimizer.zero_grad(set_to_none=True)
            losses["loss"].backward()
            optimizer.step()
            step += 1
            images += 2 * len(batch["anchors"]) * world.size
            for k, v in losses.items():
                meter[k] = meter.get(k, 0.0) + v.item()
            bar.update(1)
            now = time.perf_counter()
            if step % config.log_every == 0:
                rows = distributed.mean_over_ranks(
                    {k: v / config.log_every for k, v in meter.items()}, world)
                meter = {}
                if world.main:
                    scores = (validate(model, val_batches, config)
                              if step % config.val_every == 0 or step == config.steps else None)
                    log.write(step, round(previous_wall + now - start, 1), lr, rows,
                              images / max(now - start, 1e-9), scores, bar)
            out_of_time = distributed.any_rank(
                bool(config.max_minutes and now - start > 60 * config.max_minutes)
                or step == config.stop_at, world)
            if world.main and (now - last_checkpoint > 60 * config.checkpoint_minutes
                               or out_of_time):
                save_checkpoint(out, model, optimizer, step, config, net_config, triplets,
                                augment, previous_wall + now - start)
                last_checkpoint = now
            if out_of_time:
                _log.info("paused at step %d of %d; rerun to resume", step, config.steps)
                break
    finally:
        bar.close()
        if log is not None:
            log.close()
    if world.main:
        save_checkpoint(out, model, optimizer, step, config, net_config, triplets, augment,
                        previous_wall + time.perf_counter() - start)
    return out


class _Log:
    """``train_log.csv``: one row every ``log_every`` steps, validation columns when run."""

    COLUMNS = ["step", "wall_s", "lr", "loss", "vp", "ocv", "ior", "images_per_s", "val_loss",
               "val_vp", "val_ocv", "val_ior", "val_top1"]

    def __init__(self, path: Path) -> None:
        new = not path.exists()
        self.file = path.open("a", newline="")
        self.csv = csv.writer(self.file)
        if new:
            self.csv.writerow(self.COLUMNS)

    def write(self, step: int, wall_s: float, lr: float, rows: dict[str, float],
              images_per_s: float, scores: dict[str, float] | None, bar: tqdm) -> None:
        val = []
        if scores is not None:
            val = [f"{scores[k]:.5f}" for k in ("loss", "vp", "ocv", "ior", "top1")]
            bar.write(f"step {step}: validation top-1 {scores['top1']:.3f}, "
                      f"vp {scores['vp']:.3f}, ior {scores['ior']:.3f}")
        self.csv.writerow([step, wall_s, f"{lr:.3e}",
                           *(f"{rows[k]:.5f}" for k in ("loss", "vp", "ocv", "ior")),
                           round(images_per_s, 1), *val])
        self.file.flush()
        bar.set_postfix(loss=f"{rows['loss']:.3f}", vp=f"{rows['vp']:.3f}",
                        ior=f"{rows['ior']:.3f}")

    def close(self) -> None:
        self.file.close()


def _validation_batches(families: FamilySet, input_size: int, triplets: TripletConfig,
                        augment: AugmentConfig, seed: int) -> list[dict[str, torch.Tensor]]:
    """Two fixed batches of validation-split objects of the families trained on."""
    sampler = TripletSampler(training_objects(2, "val", families), input_size, triplets, augment)
    try:
        return [{k: torch.as_tensor(v) for k, v in sampler.sample(
                    np.random.default_rng([seed, 1_000_000_007, i])).to_arrays().items()}
                for i in range(2)]
    finally:
        sampler.close()


def _cosine_lr(step: int, config: TrainConfig) -> float:
    progress = min(step / max(config.steps, 1), 1.0)
    return config.lr_min + 0.5 * (config.lr - config.lr_min) * (1 + math.cos(math.pi * progress))


def save_checkpoint(out: Path, model: OVE6DNet, optimizer: torch.optim.Optimizer, step: int,
                    config: TrainConfig, net_config: NetworkConfig, triplets: TripletConfig,
                    augment: AugmentConfig, wall_s: float) -> None:
    """Write model, optimizer and state atomically (temporary files, then rename)."""
    write_checkpoint(out, model, optimizer, {
        "step": step, "wall_s": wall_s, "train": asdict(config), "network": asdict(net_config),
        "triplets": asdict(triplets), "augment": asdict(augment)})


def _initialise(model: OVE6DNet, weights: str, net_config: NetworkConfig) -> None:
    """Copy the weights ``weights`` (a shipped name or a ``.safetensors`` path) into ``model``.

    Raises:
        ValueError: the weights belong to another network preset.
    """
    source = load_network(weights_path(weights))
    if source.config != net_config:
        raise ValueError(f"--init {weights}: a {source.config} network, this run trains "
                         f"{net_config}")
    model.load_state_dict(source.state_dict())
    _log.info("initialised from %s", weights)


def _resume(out: Path, model: OVE6DNet, optimizer: torch.optim.Optimizer, config: TrainConfig,
            net_config: NetworkConfig, triplets: TripletConfig, augment: AugmentConfig) -> int:
    state_path = out / "state.json"
    if not state_path.exists():
        return 0
    state = json.loads(state_path.read_text())
    if state["network"] != asdict(net_config):
        raise ValueError(f"{out} holds a run of another network ({state['network']}); "
                         "use a new --out-dir")
    free = ("steps", "max_minutes", "stop_at", "workers", "threads", "data", "device")
    saved = {**state["train"], **{k: getattr(config, k) for k in free}}
    if config != TrainConfig(**saved):
        _log.warning("resuming %s with changed options; the log keeps both", out)
    restore_checkpoint(out, model, optimizer)
    _log.info("resuming %s at step %d", out, state["step"])
    return int(state["step"])

