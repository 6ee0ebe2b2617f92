"""A training run's checkpoint in its folder: ``model.safetensors``, ``optimizer.safetensors``
(the optimizer's state as flat named tensors) and ``state.json``, written atomically, read
without unpickling. Shared by ``ove6d train`` and ``ove6d seg-train``."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file
from torch import nn

from ove6d.files import write_atomically


def write_checkpoint(out: Path, model: nn.Module, optimizer: torch.optim.Optimizer,
                     meta: dict) -> None:
    """Write the model, the optimizer and ``meta`` (JSON: step, wall_s, configs) into ``out``."""
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    write_atomically(out / "model.safetensors", lambda p: save_file(state, p))
    tensors = optimizer_tensors(optimizer)
    write_atomically(out / "optimizer.safetensors", lambda p: save_file(tensors, p))
    write_atomically(out / "state.json", lambda p: Path(p).write_text(json.dumps(meta, indent=2)))


def restore_checkpoint(out: Path, model: nn.Module, optimizer: torch.optim.Optimizer) -> None:
    """Load what :func:`write_checkpoint` wrote into ``model`` and ``optimizer``."""
    model.load_state_dict(load_file(out / "model.safetensors"))
    restore_optimizer(optimizer, load_file(out / "optimizer.safetensors"))


def previous_wall_s(out: Path) -> float:
    """Training seconds a run folder's checkpoint has recorded (0 for a new run)."""
    state = out / "state.json"
    return float(json.loads(state.read_text()).get("wall_s", 0.0)) if state.exists() else 0.0


def optimizer_tensors(optimizer: torch.optim.Optimizer) -> dict[str, torch.Tensor]:
    """``{"<param id>.<name>": tensor}`` of every tensor in the optimizer's per-parameter state."""
    state = optimizer.state_dict()["state"]
    return {f"{pid}.{name}": value.cpu().contiguous() for pid, entry in state.items()
            for name, value in entry.items() if isinstance(value, torch.Tensor)}


def restore_optimizer(optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor]) -> None:
    """Load what :func:`optimizer_tensors` gave back into ``optimizer`` (same parameters)."""
    opt = optimizer.state_dict()
    for key, value in tensors.items():
        pid, name = key.split(".", 1)
        opt["state"].setdefault(int(pid), {})[name] = value
    optimizer.load_state_dict(opt)
