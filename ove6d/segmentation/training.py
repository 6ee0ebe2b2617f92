"""``ove6d seg-train``: the segmentation network trained on ``seg-datagen`` shards.

Losses: binary cross-entropy of the foreground, mean squared error of the centre heatmap
(weight ``heatmap_weight``) and L1 of the offsets over object pixels (Panoptic-DeepLab's
three terms). Adam, cosine learning rate ``lr`` → ``lr_min``, weight decay. Batch k is drawn
from ``default_rng([seed, k])`` (views, and a horizontal mirror with probability 1/2), so a
resumed run sees the batches it would have seen from the same shards (a run may also resume
on a folder that has grown since). The first ``val_shards`` shards are held out for
validation (losses and Overlap F). Checkpoints (``model.safetensors``,
``optimizer.safetensors``, ``state.json``) every few minutes, atomically; a CSV log
``train_log.csv``. Nothing is unpickled on load.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from ove6d.camera import Camera
from ove6d.config import check_fields
from ove6d.segmentation.features import geometry_channels, pad_to_stride
from ove6d.segmentation.instances import GroupingConfig, group_instances, training_targets
from ove6d.segmentation.metrics import segmentation_scores
from ove6d.segmentation.network import SegNet, SegNetConfig
from ove6d.segmentation.shards import load_views, shard_paths
from ove6d.training.checkpoint import previous_wall_s, restore_checkpoint, write_checkpoint

_log = logging.getLogger(__name__)
LOG_COLUMNS = ("step", "wall_s", "lr", "loss", "foreground", "heatmap", "offset", "views_per_s",
               "val_loss", "val_overlap_f", "val_boundary_f")


@dataclass(frozen=True)
class SegTrainConfig:
    out_dir: str = field(default="runs/segmenter", metadata={
        "help": "run folder (resumed if present)"})
    data: str = field(default="data/segmentation", metadata={"help": "seg-datagen folder"})
    steps: int = field(default=2800, metadata={"help": "optimizer steps (cosine schedule length)"})
    batch: int = field(default=12, metadata={"help": "views per batch"})
    max_minutes: float = field(default=0.0, metadata={"help": "stop after this long (0: never)"})
    seed: int = field(default=0, metadata={"help": "seed of batches and initialisation"})
    lr: float = field(default=2e-3, metadata={"help": "initial learning rate"})
    lr_min: float = field(default=1e-5, metadata={"help": "final learning rate"})
    weight_decay: float = field(default=1e-5, metadata={"help": "Adam weight decay"})
    heatmap_weight: float = field(default=100.0, metadata={"help": "weight of the heatmap loss"})
    val_shards: int = field(default=4, metadata={"help": "first shards, held out for validation"})
    val_every: int = field(default=250, metadata={"help": "validate every this many steps"})
    log_every: int = field(default=25, metadata={"help": "log every this many steps"})
    checkpoint_minutes: float = field(default=5.0, metadata={"help": "checkpoint this often"})
    threads: int = field(default=0, metadata={"help": "torch threads (0: torch's default)"})
    network: SegNetConfig = field(default_factory=SegNetConfig)

    def __post_init__(self) -> None:
        check_fields(self)
        for name in ("steps", "batch", "val_every", "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"SegTrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.val_shards < 1:
            raise ValueError(f"val_shards must be >= 1, got {self.val_shards}")


class _Views:
    """Training or validation views in memory, and their network inputs and targets."""

    def __init__(self, arrays: dict[str, np.ndarray], width_px: int) -> None:
        self.depth, self.labels, self.K = arrays["depth_m"], arrays["labels"], arrays["K"]
        self.width_px = width_px

    def __len__(self) -> int:
        return len(self.depth)

    def batch(self, indices: np.ndarray, mirror: np.ndarray) -> dict[str, torch.Tensor]:
        inputs, fg, heat, offset = [], [], [], []
        for i, flip in zip(indices, mirror):
            depth, labels, camera = self.view(int(i), bool(flip))
            targets = training_targets(labels, self.width_px)
            inputs.append(pad_to_stride(geometry_channels(depth, camera)))
            fg.append(pad_to_stride(targets["foreground"]))
            heat.append(pad_to_stride(targets["heatmap"]))
            offset.append(pad_to_stride(targets["offset"]))
        return {"inputs": torch.from_numpy(np.stack(inputs)).contiguous(
                    memory_format=torch.channels_last),
                "foreground": torch.from_numpy(np.stack(fg)),
                "heatmap": torch.from_numpy(np.stack(heat)),
                "offset": torch.from_numpy(np.stack(offset))}

    def view(self, i: int, mirror: bool = False) -> tuple[np.ndarray, np.ndarray, Camera]:
        """Depth, labels and working camera of view ``i`` (mirrored left-right)."""
        depth, labels = self.depth[i], self.labels[i]
        h, w = depth.shape
        camera = Camera.from_K(self.K[i], w, h)
        if mirror:
            depth, labels = depth[:, ::-1].copy(), labels[:, ::-1].copy()
            camera = Camera(w, h, camera.fx, camera.fy, w - 1 - camera.cx, camera.cy)
        return depth, labels, camera


def losses(model: SegNet, batch: dict[str, torch.Tensor], heatmap_weight: float
           ) -> dict[str, torch.Tensor]:
    """The three losses and their weighted sum ``loss`` (see the module docstring)."""
    out = model(batch["inputs"])
    fg = batch["foreground"]
    foreground = F.binary_cross_entropy_with_logits(out[:, 0], fg)
    heatmap = F.mse_loss(out[:, 1], batch["heatmap"])
    pixels = fg.sum().clamp(min=1.0)
    offset = ((out[:, 2:4] - batch["offset"]).abs().sum(dim=1) * fg).sum() / pixels
    return {"loss": foreground + heatmap_weight * heatmap + offset, "foreground": foreground,
            "heatmap": heatmap, "offset": offset}


@torch.no_grad()
def validate(model: SegNet, views: _Views, config: SegTrainConfig) -> dict[str, float]:
    """Mean loss and mean per-view Overlap / Boundary F (working resolution) on ``views``."""
    model.eval()
    grouping = GroupingConfig()
    total, overlap, boundary = 0.0, 0.0, 0.0
    for start in range(0, len(views), config.batch):
        indices = np.arange(start, min(start + config.batch, len(views)))
        batch = views.batch(indices, np.zeros(len(indices), dtype=bool))
        total += float(losses(model, batch, config.heatmap_weight)["loss"]) * len(indices)
        out = model(batch["inputs"])
        for j, i in enumerate(indices):
            labels = views.labels[i]
            h, w = labels.shape
            predicted, _ = group_instances(out[j, :, :h, :w], (h, w), grouping)
            scores = segmentation_scores(predicted, labels)
            overlap += scores["overlap_f"]
            boundary += scores["boundary_f"]
    model.train()
    n = max(len(views), 1)
    return {"loss": total / n, "overlap_f": overlap / n, "boundary_f": boundary / n}


def train(config: SegTrainConfig) -> Path:
    """Train (or resume) into ``config.out_dir``; returns the run folder."""
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if config.threads:
        torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    paths = shard_paths(config.data, config.network.width_px)
    if len(paths) <= config.val_shards:
        raise ValueError(f"{config.data}: {len(paths)} shards, need more than the "
                         f"{config.val_shards} held out for validation")
    val_views = _Views(load_views(paths[: config.val_shards]), config.network.width_px)
    train_views = _Views(load_views(paths[config.val_shards:]), config.network.width_px)
    model = SegNet(config.network).to(memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr,
                                 weight_decay=config.weight_decay)
    step = _resume(out, model, optimizer, config)
    previous_wall = previous_wall_s(out)
    log = _Log(out / "train_log.csv")
    start = last_checkpoint = time.perf_counter()
    meter: dict[str, float] = {}
    views_done = 0
    model.train()
    bar = tqdm(total=config.steps, initial=step, desc="seg-train", unit="step", dynamic_ncols=True)
    try:
        while step < config.steps:
            rng = np.random.default_rng([config.seed, step])
            batch = train_views.batch(rng.integers(len(train_views), size=config.batch),
                                      rng.random(config.batch) < 0.5)
            lr = _cosine_lr(step, config)
            for group in optimizer.param_groups:
                group["lr"] = lr
            parts = losses(model, batch, config.heatmap_weight)
            optimizer.zero_grad(set_to_none=True)
            parts["loss"].backward()
            optimizer.step()
            step += 1
            views_done += config.batch
            for k, v in parts.items():
                meter[k] = meter.get(k, 0.0) + float(v.detach())
            meter["steps"] = meter.get("steps", 0.0) + 1
            bar.update(1)
            now = time.perf_counter()
            if step % config.log_every == 0 or step == config.steps:
                scores = (validate(model, val_views, config)
                          if step % config.val_every == 0 or step == config.steps else None)
                count = meter.pop("steps")
                log.write(step, previous_wall + now - start, lr,
                          {k: v / count for k, v in meter.items()},
                          views_done / max(now - start, 1e-9), scores, bar)
                meter = {}
            out_of_time = bool(config.max_minutes and now - start > 60 * config.max_minutes)
            if now - last_checkpoint > 60 * config.checkpoint_minutes or out_of_time:
                _save(out, model, optimizer, step, config, previous_wall + now - start)
                last_checkpoint = now
            if out_of_time:
                _log.info("paused at step %d of %d; rerun to resume", step, config.steps)
                break
    finally:
        bar.close()
        log.close()
    _save(out, model, optimizer, step, config, previous_wall + time.perf_counter() - start)
    return out


class _Log:
    def __init__(self, path: Path) -> None:
        new = not path.exists()
        self.file = path.open("a", newline="")
        self.csv = csv.writer(self.file)
        if new:
            self.csv.writerow(LOG_COLUMNS)

    def write(self, step: int, wall_s: float, lr: float, rows: dict[str, float],
              views_per_s: float, scores: dict[str, float] | None, bar: tqdm) -> None:
        val = ["", "", ""]
        if scores is not None:
            val = [f"{scores[k]:.5f}" for k in ("loss", "overlap_f", "boundary_f")]
            bar.write(f"step {step}: validation Overlap F {scores['overlap_f']:.3f}, "
                      f"Boundary F {scores['boundary_f']:.3f}, loss {scores['loss']:.3f}")
        self.csv.writerow([step, round(wall_s, 1), f"{lr:.3e}",
                           *(f"{rows[k]:.5f}" for k in ("loss", "foreground", "heatmap", "offset")),
                           round(views_per_s, 2), *val])
        self.file.flush()
        bar.set_postfix(loss=f"{rows['loss']:.3f}")

    def close(self) -> None:
        self.file.close()


def _cosine_lr(step: int, config: SegTrainConfig) -> float:
    progress = min(step / config.steps, 1.0)
    return config.lr_min + 0.5 * (config.lr - config.lr_min) * (1 + math.cos(math.pi * progress))


def _save(out: Path, model: SegNet, optimizer: torch.optim.Optimizer, step: int,
          config: SegTrainConfig, wall_s: float) -> None:
    write_checkpoint(out, model, optimizer, {"step": step, "wall_s": round(wall_s, 1),
                                              "train": asdict(config),
                                              "network": config.network.to_json()})


def _resume(out: Path, model: SegNet, optimizer: torch.optim.Optimizer,
            config: SegTrainConfig) -> int:
    state_path = out / "state.json"
    if not state_path.exists():
        return 0
    state = json.loads(state_path.read_text())
    if state["network"] != config.network.to_json():
        raise ValueError(f"{out} holds a run of another network ({state['network']}); "
                         "use a new --out-dir")
    restore_checkpoint(out, model, optimizer)
    _log.info("resuming %s at step %d", out, state["step"])
    return int(state["step"])
