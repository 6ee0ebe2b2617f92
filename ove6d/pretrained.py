"""Shipped network weights: loading (safetensors + JSON, no pickle) and exporting from a run.

The package carries ``ove6d/weights/<name>.safetensors`` with ``<name>.json`` (network config,
training config, step) and ``<name>_train_log.csv``. :func:`weights_id` identifies weights by
content so codebooks made with other weights can be refused.
"""

from __future__ import annotations

import functools
import hashlib
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from safetensors.torch import load_file, save_file

from ove6d.devices import resolve_device
from ove6d.network import NetworkConfig, OVE6DNet

WEIGHTS_DIR = Path(__file__).parent / "weights"
DEFAULT_WEIGHTS = "ove6d-cpu"
T = TypeVar("T")


def weights_path(name: str = DEFAULT_WEIGHTS) -> Path:
    """Path of shipped weights ``name`` (or of a ``.safetensors`` file given directly)."""
    path = Path(name)
    if path.suffix != ".safetensors":
        path = WEIGHTS_DIR / f"{name}.safetensors"
    if not path.is_file():
        shipped = sorted(p.stem for p in WEIGHTS_DIR.glob("*.safetensors"))
        raise FileNotFoundError(f"no weights {name!r} ({path}); shipped: {shipped}")
    return path


def weights_id(path: str | Path) -> str:
    """SHA-256 (first 16 hex digits) of a weights file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def load_network(path: str | Path) -> OVE6DNet:
    """Network from a ``.safetensors`` file with its ``.json`` config beside it, in eval mode.

    Raises:
        FileNotFoundError: weights or config missing. ValueError: config or tensors mismatch.
    """
    return load_weights(path, lambda network: OVE6DNet(NetworkConfig(**network)))


def load_weights(path: str | Path, build: Callable[[dict], T]) -> T:
    """A model made by ``build(config["network"])`` from the ``.json`` beside a
    ``.safetensors`` file, its tensors loaded and checked, in eval mode, with ``weights_id``.

    Raises:
        FileNotFoundError: weights or config missing.
        ValueError: a config ``build`` refuses, an unreadable file, tensors that do not fit,
            NaN or inf.
    """
    path = Path(path)
    meta_path = path.with_suffix(".json")
    if not meta_path.is_file():
        raise FileNotFoundError(f"{path}: config {meta_path.name} is missing beside the weights")
    try:
        model = build(json.loads(meta_path.read_text())["network"])
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{meta_path}: not a network config ({exc})") from exc
    try:
        tensors = load_file(path)
    except Exception as exc:  # safetensors' own error type: truncated, not safetensors
        raise ValueError(f"{path}: not a readable .safetensors file ({exc})") from exc
    try:
        model.load_state_dict(tensors)
    except RuntimeError as exc:
        raise ValueError(f"{path}: weights do not fit the network in {meta_path.name} ({exc})") \
            from exc
    if not all(bool(t.isfinite().all()) for t in tensors.values() if t.is_floating_point()):
        raise ValueError(f"{path}: weights hold NaN or inf")
    model.eval()
    model.weights_id = weights_id(path)
    return model


def load_pretrained(name: str = DEFAULT_WEIGHTS) -> OVE6DNet:
    """The shipped network (default: the CPU preset trained by ``ove6d train``)."""
    return load_network(weights_path(name))


def export_run(run_dir: str | Path, name: str, out_dir: str | Path = WEIGHTS_DIR) -> Path:
    """Copy a training run's weights (model only), config and log into ``out_dir/name.*``: a
    ``ove6d train`` run or a ``ove6d seg-train`` one (whatever configs its state holds)."""
    run = Path(run_dir)
    state = json.loads((run / "state.json").read_text())
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_file(load_file(run / "model.safetensors"), out / f"{name}.safetensors")
    meta = {**{k: v for k, v in state.items() if k != "wall_s"}, "train_wall_s": state["wall_s"]}
    (out / f"{name}.json").write_text(json.dumps(meta, indent=2))
    shutil.copyfile(run / "train_log.csv", out / f"{name}_train_log.csv")
    return out / f"{name}.safetensors"


@functools.lru_cache(maxsize=2)
def shared_network(weights: str, device: str = "cpu") -> OVE6DNet:
    """The network of ``weights`` (a shipped name or a file) on ``device`` (``"auto"``,
    ``"cpu"`` or ``"cuda"``, see :func:`~ove6d.devices.resolve_device`), loaded once per process
    and shared (inference only: estimators put it in eval mode)."""
    return load_network(weights_path(weights)).to(resolve_device(device))
