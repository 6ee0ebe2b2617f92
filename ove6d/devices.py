"""Where the network runs: ``"auto"``, ``"cpu"`` or ``"cuda"``, resolved to a ``torch.device``.

The estimator, codebook building and encoding run the network where its parameters are (move
it with ``network.to(device)``); arrays go in and come out on the CPU as NumPy. CPU is the
default and the tested path; ``python -m ove6d.apps.cuda_check`` checks the CUDA path end to end
on a machine that has a GPU.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal, get_args

if TYPE_CHECKING:  # torch is imported where it is used: the CLI reads DEVICE_NAMES without it
    import numpy as np
    import torch
    from torch import nn

DeviceName = Literal["auto", "cpu", "cuda"]
DEVICE_NAMES: tuple[str, ...] = get_args(DeviceName)


def resolve_device(name: str) -> torch.device:
    """``"auto"`` → CUDA when torch sees a GPU, else the CPU; ``"cpu"``; ``"cuda"`` (the current
    GPU).

    Raises:
        ValueError: an unknown name, or ``"cuda"`` where torch sees no GPU (a CPU build of
            torch, or no driver).
    """
    import torch

    if name not in DEVICE_NAMES:
        raise ValueError(f"device must be one of {DEVICE_NAMES}, got {name!r}")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device 'cuda' asked for, but torch {torch.__version__} sees no GPU "
                         "(torch.cuda.is_available() is False: a CPU build of torch, or no "
                         "driver); use --device cpu or auto")
    return torch.device(name)


def module_device(module: nn.Module) -> torch.device:
    """The device of ``module``'s parameters (the CPU for a module without any)."""
    import torch

    for parameter in module.parameters():
        return parameter.device
    return torch.device("cpu")


def to_numpy(tensor: torch.Tensor) -> np.ndarray:
    """``tensor`` as a NumPy array on the CPU (a copy only when it was elsewhere)."""
    return tensor.detach().cpu().numpy()
