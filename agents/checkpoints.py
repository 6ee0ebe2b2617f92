"""Numbered training checkpoints of stable-baselines3 models that load without unpickling.

A checkpoint is the folder ``RUN/checkpoints/STEP`` (zero-padded environment steps) holding
``state.pt`` (the model's torch state: policy, optimizers, entropy coefficient; read with
``torch.load(weights_only=True)``, which executes no code), ``replay.npz`` for off-policy
algorithms (the replay buffer's arrays, ``allow_pickle=False``) and ``meta.json`` (steps,
updates, episodes). A checkpoint appears whole or not at all: it is written under a temporary
name and renamed; once it is, the older checkpoints' replay buffers are deleted (they are
tens of MB each; their policies stay). :func:`restore_latest` puts the newest one back into a
freshly built model of the same configuration, so training resumes where it stopped rather
than from scratch.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.save_util import recursive_getattr

REPLAY_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts",
                 "ep_start", "ep_length", "_current_ep_start")
"""The replay buffer's state; dict observations are stored per key (``observations.KEY``), and
the last three are hindsight replay's episode bookkeeping (absent from other buffers)."""


def _replay_arrays(buffer) -> dict[str, np.ndarray]:
    """Name → the buffer's own array (writing into it restores the buffer)."""
    arrays = {}
    for name in REPLAY_ARRAYS:
        value = getattr(buffer, name, None)
        if isinstance(value, dict):
            arrays.update({f"{name}.{key}": array for key, array in value.items()})
        elif value is not None:
            arrays[name] = value
    return arrays


def save_checkpoint(model: BaseAlgorithm, run_dir: str | Path) -> Path:
    """Write the model's checkpoint at its current step; return its folder."""
    root = Path(run_dir) / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"{model.num_timesteps:010d}"
    partial = Path(tempfile.mkdtemp(prefix=".partial-", dir=root))
    try:
        state_dicts, variables = model._get_torch_save_params()
        state = {name: recursive_getattr(model, name).state_dict() for name in state_dicts}
        state.update({name: recursive_getattr(model, name).detach().cpu() for name in variables})
        torch.save(state, partial / "state.pt")
        if isinstance(model, OffPolicyAlgorithm):
            buffer = model.replay_buffer
            np.savez(partial / "replay.npz", pos=np.array(buffer.pos),
                     full=np.array(buffer.full), **_replay_arrays(buffer))
        meta = {"num_timesteps": int(model.num_timesteps), "n_updates": int(model._n_updates),
                "episodes": int(model._episode_num)}
        (partial / "meta.json").write_text(json.dumps(meta, indent=2))
        if final.exists():
            shutil.rmtree(final)
        os.replace(partial, final)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    for older in root.glob("[0-9]*"):  # one buffer on disk: the newest checkpoint's
        if older != final and older.name < final.name:
            (older / "replay.npz").unlink(missing_ok=True)
    return final


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The newest complete checkpoint folder of a run, or None."""
    root = Path(run_dir) / "checkpoints"
    done = sorted(p for p in root.glob("[0-9]*") if (p / "meta.json").is_file()) \
        if root.is_dir() else []
    return done[-1] if done else None


def restore_latest(model: BaseAlgorithm, run_dir: str | Path) -> int:
    """Load the run's newest checkpoint into ``model`` (built with the run's configuration);
    return its step count (0 when there is none). A checkpoint without ``replay.npz`` (a run
    carried to another machine without its buffer, which can be large) resumes with an empty
    replay buffer, and learning waits for ``learning_starts`` new steps to refill it.

    Raises:
        ValueError: a checkpoint that does not fit the model (another algorithm or shape).
    """
    folder = latest_checkpoint(run_dir)
    if folder is None:
        return 0
    meta = json.loads((folder / "meta.json").read_text())
    state = torch.load(folder / "state.pt", weights_only=True)
    state_dicts, variables = model._get_torch_save_params()
    missing = sorted((set(state_dicts) | set(variables)) - set(state))
    if missing:
        raise ValueError(f"{folder}: checkpoint lacks {missing}: written by another algorithm")
    try:
        for name in state_dicts:
            recursive_getattr(model, name).load_state_dict(state[name])
        for name in variables:
            recursive_getattr(model, name).data.copy_(state[name])
        if isinstance(model, OffPolicyAlgorithm) and not (folder / "replay.npz").is_file():
            model.learning_starts += int(meta["num_timesteps"])
        elif isinstance(model, OffPolicyAlgorithm):
            with np.load(folder / "replay.npz", allow_pickle=False) as replay:
                buffer = model.replay_buffer
                for key, array in _replay_arrays(buffer).items():
                    if array.shape != replay[key].shape:
                        raise ValueError(f"replay {key} has shape {replay[key].shape}, the "
                                         f"model's buffer {array.shape}")
                    array[...] = replay[key]
                buffer.pos, buffer.full = int(replay["pos"]), bool(replay["full"])
    except (RuntimeError, KeyError) as error:
        raise ValueError(f"{folder}: checkpoint does not fit the model: {error}") from error
    model.num_timesteps = meta["num_timesteps"]
    model._n_updates = meta["n_updates"]
    model._episode_num = meta["episodes"]
    return int(meta["num_timesteps"])
