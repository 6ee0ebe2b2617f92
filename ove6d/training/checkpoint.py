"""An optimizer's state as flat named tensors, so checkpoints are safetensors (no pickle)."""

from __future__ import annotations

import torch


def optimizer_tensors(optimizer: torch.optim.Optimizer) -> dict[str, torch.Tensor]:
    """``{"<param id>.<name>": tensor}`` of every tensor in the optimizer's per-parameter state."""
    state = optimizer.state_dict()["state"]
    return {f"{pid}.{name}": value.contiguous() for pid, entry in state.items()
            for name, value in entry.items() if isinstance(value, torch.Tensor)}


def restore_optimizer(optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor]) -> None:
    """Load what :func:`optimizer_tensors` gave back into ``optimizer`` (same parameters)."""
    opt = optimizer.state_dict()
    for key, value in tensors.items():
        pid, name = key.split(".", 1)
        opt["state"].setdefault(int(pid), {})[name] = value
    optimizer.load_state_dict(opt)
