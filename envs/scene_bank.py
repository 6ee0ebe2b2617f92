"""A bank of settled clutter scenes on disk: settle once, restore in a millisecond.

Settling 6-25 dropped objects costs 0.5-6 s of physics; an RL reset should not. A bank holds
``size`` settled scenes of one :class:`~envs.scene.ClutterScene` (its compiled model, pool and
:class:`~envs.scene.SceneConfig`): scene ``i`` is what :meth:`ClutterScene.reset` settles from
the generator ``np.random.default_rng([seed, i])``, stored as a :class:`SettledScene` (scene
objects, ``qpos``, ``qvel``). Entries are made lazily (the first time they are drawn) or all
at once (:meth:`SceneBank.fill`, ``python -m envs.scene_bank``), and every path goes through
:meth:`ClutterScene.restore`, so an episode is the same whether its scene was settled now or
read from disk. An entry read or settled once stays in memory (at most
:data:`MEMORY_BYTES` of arrays per bank, the oldest dropped first), so a warm bank's reset
opens no file and a long run's memory stays bounded however many scenes it draws.

Layout: ``cache_dir("scene_bank")/<key>/<seed>-<i>.npz``, the key a SHA-256 of everything the
settled state depends on (the compiled model's bytes, the scene config, the MuJoCo version,
:data:`BANK_FORMAT`): a changed object, preset or MuJoCo build reads a new folder (stale banks
are never served). Files are written atomically (each writer its own temporary file, then a
rename); concurrent processes may each settle the same entry and both write the same bytes. A
file that does not match the scene (damaged, cut short, other shapes) is settled again and
replaced.

Convention: states in MuJoCo's generalised coordinates of the scene's model (table frame).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import zipfile
from dataclasses import asdict
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from envs.scene import ClutterScene, SettledScene, capped_clutter_config
from ove6d.cache import cache_dir

BANK_FORMAT = 3
"""Bumped whenever the way a scene is settled changes (old banks are then not read)."""
MAX_SIZE = 1_000_000
MEMORY_BYTES = 4 * 2**20
"""Bytes of entries (their arrays) a bank keeps in memory once read, so a reset reads no file:
an entry is ``8 (nq + nv)`` bytes and a little more, 2.2 kB for the default light pool of 20
objects (~1,900 entries kept), 3.3 kB for the bin pool of 30 (~1,250), more for larger user
pools, whose entry count the byte limit scales down. A dropped entry is read from its file
again when it is next drawn."""


def bank_key(scene: ClutterScene) -> str:
    """The SHA-256 (hex, 16 characters) of what a settled state of ``scene`` depends on."""
    digest = hashlib.sha256()
    digest.update(scene.model_digest.encode())
    digest.update(json.dumps(asdict(scene.config), sort_keys=True).encode())
    digest.update(f"mujoco {mujoco.__version__} format {BANK_FORMAT}".encode())
    return digest.hexdigest()[:16]


def check_bank_arguments(size: int, seed: int, off_allowed: bool = False) -> None:
    """Raise TypeError for a non-integer size or seed, ValueError for a size outside
    1 … 1,000,000 (0 too when ``off_allowed``: no bank) or a negative seed."""
    for name, value in (("size", size), ("seed", seed)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise TypeError(f"scene bank {name} must be an int, got {value!r}")
    if not (off_allowed and size == 0) and not 1 <= size <= MAX_SIZE:
        raise ValueError(f"scene bank size must be in [1, {MAX_SIZE}]"
                         f"{' or 0 (no bank)' if off_allowed else ''}, got {size}")
    if seed < 0:
        raise ValueError(f"scene bank seed must be >= 0, got {seed}")


class SceneBank:
    """``size`` settled scenes of ``scene`` (see the module docstring).

    Args:
        scene: the scene whose model, pool and config the entries belong to.
        size: number of scenes, 1 … 1,000,000.
        seed: the bank's seed; scene ``i`` settles from ``default_rng([seed, i])``.
        root: the folder of banks (default ``cache_dir("scene_bank")``).

    Raises:
        TypeError: a non-integer size or seed. ValueError: size out of range, negative seed.
    """

    def __init__(self, scene: ClutterScene, size: int, seed: int = 0,
                 root: str | Path | None = None) -> None:
        check_bank_arguments(size, seed)
        self.scene, self.size, self.seed = scene, int(size), int(seed)
        self.folder = Path(root or cache_dir("scene_bank")) / bank_key(scene)
        self._memory: dict[int, SettledScene] = {}  # oldest first, at most MEMORY_BYTES
        self._memory_bytes = 0

    def path(self, index: int) -> Path:
        return self.folder / f"{self.seed}-{index}.npz"

    def get(self, index: int) -> SettledScene:
        """Settled scene ``index``: read from disk, or settled now and stored. The scene is
        left in an arbitrary state (call :meth:`ClutterScene.restore`)."""
        if not 0 <= index < self.size:
            raise ValueError(f"scene index must be in [0, {self.size}), got {index}")
        settled = self._memory.get(index)
        if settled is None:
            settled = self._read(index)
            if settled is None:
                settled = self._settle(index)
            self._remember(index, settled)
        return settled

    def fill(self, progress: bool = False) -> int:
        """Settle every entry missing on disk; returns how many were settled."""
        missing = []
        for i in range(self.size):  # what is read here is kept: resets after a fill open no file
            settled = self._read(i)
            if settled is None:
                missing.append(i)
            else:
                self._remember(i, settled)
        for i in tqdm(missing, desc="settling scenes", unit="scene", disable=not progress):
            self._remember(i, self._settle(i))
        return len(missing)

    def stored(self) -> int:
        """Entries present on disk and matching the scene."""
        return sum(self._read(i) is not None for i in range(self.size))

    def _settle(self, index: int) -> SettledScene:
        """Settle entry ``index`` now and store it."""
        self.scene.reset(np.random.default_rng([self.seed, index]))
        settled = self.scene.settled_state()
        self._write(index, settled)
        return settled

    def _remember(self, index: int, settled: SettledScene) -> None:
        """Keep ``settled`` in memory, dropping the oldest entries beyond
        :data:`MEMORY_BYTES`."""
        self._forget(index)
        size = _entry_bytes(settled)
        while self._memory and self._memory_bytes + size > MEMORY_BYTES:
            self._forget(next(iter(self._memory)))
        for array in (settled.active, settled.qpos, settled.qvel):
            array.setflags(write=False)  # shared by every restore of this entry
        self._memory[index] = settled
        self._memory_bytes += size

    def _forget(self, index: int) -> None:
        settled = self._memory.pop(index, None)
        if settled is not None:
            self._memory_bytes -= _entry_bytes(settled)

    # ------------------------------------------------------------------ files
    def _write(self, index: int, settled: SettledScene) -> None:
        """A temporary file of this writer's own, then a rename: two processes settling the
        same entry never write into one file."""
        self.folder.mkdir(parents=True, exist_ok=True)
        handle, tmp = tempfile.mkstemp(dir=self.folder, prefix=f".{self.path(index).stem}-",
                                       suffix=".npz")
        try:
            with os.fdopen(handle, "wb") as file:
                np.savez(file, active=settled.active, qpos=settled.qpos, qvel=settled.qvel,
                         settle_steps=np.int64(settled.settle_steps))
            os.replace(tmp, self.path(index))
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    def _read(self, index: int) -> SettledScene | None:
        """The stored entry, or None when absent or not a state of this scene."""
        path = self.path(index)
        try:
            with np.load(path, allow_pickle=False) as stored:
                arrays = {k: stored[k] for k in ("active", "qpos", "qvel", "settle_steps")}
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
            return None
        model, pool = self.scene.model, len(self.scene.pool)
        active, qpos, qvel = arrays["active"], arrays["qpos"], arrays["qvel"]
        if not (active.dtype.kind == "i" and active.ndim == 1
                and 1 <= len(active) <= self.scene.config.objects_max
                and np.all(np.diff(active) > 0) and active.min() >= 0 and active.max() < pool
                and qpos.shape == (model.nq,) and qvel.shape == (model.nv,)
                and qpos.dtype == qvel.dtype == np.float64
                and np.isfinite(qpos).all() and np.isfinite(qvel).all()
                and arrays["settle_steps"].shape == ()):
            return None
        return SettledScene(active.astype(np.int64), qpos, qvel, int(arrays["settle_steps"]))


def _entry_bytes(settled: SettledScene) -> int:
    """Bytes of an entry's arrays."""
    return settled.active.nbytes + settled.qpos.nbytes + settled.qvel.nbytes


def main(argv: list[str] | None = None) -> int:
    """``python -m envs.scene_bank``: fill the bank an environment's resets will draw from."""
    import gymnasium as gym

    import envs  # noqa: F401  (registers the ids)

    parser = argparse.ArgumentParser(prog="python -m envs.scene_bank", description=(
        "Settle the scenes of a scene bank ahead of training (resets then restore them "
        "instead of settling). The bank is the one gym.make(ENV, clutter=…, objects=…, "
        "scene_bank=SIZE) draws from."))
    parser.add_argument("--env", default="OVE6D/ClutterPick-v0")
    parser.add_argument("--clutter", default="light", help="clutter preset (light, dense, bin)")
    parser.add_argument("--objects", default="train", help="object split (train, val, test, heldout)")
    parser.add_argument("--objects-max", type=int, default=0, help=(
        "objects a scene at most, from half of it up, as agents.train's --objects-max "
        "(0: the preset's)"))
    parser.add_argument("--size", type=int, default=1000, help="scenes in the bank")
    parser.add_argument("--seed", type=int, default=0, help="the bank's seed")
    args = parser.parse_args(argv)
    if args.size < 1:
        parser.error(f"--size must be >= 1, got {args.size}")
    try:
        env = gym.make(args.env, scene_config=capped_clutter_config(args.clutter, args.objects_max),
                       objects=args.objects, scene_bank=args.size, scene_bank_seed=args.seed)
    except (TypeError, ValueError) as exc:
        parser.error(str(exc))
    bank = env.unwrapped.bank
    settled = bank.fill(progress=True)
    print(f"{bank.folder}: {args.size} scenes ({settled} settled now, "
          f"{args.size - settled} already stored)")
    env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
