"""A codebook database: one folder of codebooks, safe under kills and concurrent writers.

Layout (``DB/``)::

    DB/<object_id>/CURRENT        the name of the live version, one line, replaced atomically
    DB/<object_id>/v-<token>/     a codebook folder (see :mod:`ove6d.codebook`)
    DB/.locks/<object_id>.lock    an advisory lock per object id (``fcntl.flock``)

A writer (:meth:`CodebookDatabase.add`, :meth:`~CodebookDatabase.ensure`,
:meth:`~CodebookDatabase.remove`) holds the object's lock for its whole operation: it writes a
new version beside the live one, points ``CURRENT`` at it (an atomic rename), then deletes the
other versions and whatever killed writers left behind. A reader resolves ``CURRENT`` once and
reads that version only, so it sees the old codebook or the new one, never a mix; a version
deleted under a reader keeps its open memory maps (POSIX), and a reader that loses the race
before opening re-resolves. The lock is released by the kernel when a writer dies, and the
next writer of that id cleans up. Removal renames the object folder away first (atomic), then
deletes it.

Convention: object ids are 1–128 characters of letters, digits, ``.``, ``_`` and ``-``, not
starting with ``.``. POSIX only (``fcntl``).
"""

from __future__ import annotations

import fcntl
import logging
import os
import re
import secrets
import shutil
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Literal

from ove6d.codebook import (
    Codebook,
    build_codebook,
    check_codebook,
    load_codebook,
    save_codebook,
)
from ove6d.files import write_atomically
from ove6d.mesh import ObjectModel
from ove6d.network import OVE6DNet
from ove6d.parallel import ParallelConfig, parallel_map
from ove6d.pretrained import shared_network

log = logging.getLogger(__name__)
OBJECT_ID = re.compile(r"[A-Za-z0-9_\-][A-Za-z0-9._\-]{0,127}")
CURRENT = "CURRENT"
LOCK_TIMEOUT_S = 600.0
OPEN_RETRIES = 3


class CodebookDatabase:
    """A folder of codebooks, one per object id (see the module docstring).

    Args:
        root: the folder; created by the first write. ``lock_timeout_s``: how long a writer
            waits for another writer of the same object id before giving up.
    """

    def __init__(self, root: str | Path, lock_timeout_s: float = LOCK_TIMEOUT_S) -> None:
        self.root = Path(root)
        self.lock_timeout_s = lock_timeout_s

    # ---------------------------------------------------------------- reading
    def folder(self, object_id: str) -> Path:
        """The object's folder (raises ValueError for an invalid id)."""
        if not isinstance(object_id, str) or not OBJECT_ID.fullmatch(object_id):
            shown = object_id if len(str(object_id)) <= 40 else f"{str(object_id)[:40]}…"
            raise ValueError(f"invalid object id {shown!r}: use 1-128 letters, digits, '.', "
                             f"'_' or '-', not starting with '.'")
        return self.root / object_id

    def version(self, object_id: str) -> Path | None:
        """The live version folder of ``object_id``, or None when there is none."""
        try:
            name = (self.folder(object_id) / CURRENT).read_text().strip()
        except (FileNotFoundError, NotADirectoryError):
            return None
        if not name.startswith("v-") or "/" in name:
            raise ValueError(f"{self.folder(object_id) / CURRENT}: damaged (holds {name[:40]!r})")
        return self.folder(object_id) / name

    def ids(self) -> list[str]:
        """Object ids with a folder in the database (usable or not), sorted."""
        self._check_root()
        return sorted(p.name for p in self.root.iterdir()
                      if p.is_dir() and OBJECT_ID.fullmatch(p.name))

    def list(self) -> list[dict]:
        """``meta.json`` of every usable object, sorted by id (see :meth:`problems`)."""
        return [entry for entry in (self._entry(i) for i in self.ids()) if isinstance(entry, dict)]

    def problems(self) -> dict[str, str]:
        """Object id → why its codebook is unusable (partial, corrupt, old format)."""
        return {i: entry for i in self.ids() if isinstance(entry := self._entry(i), str)}

    def open(self, object_id: str, weights_id: str | None = None,
             full_check: bool = False, defer_checks: bool = False) -> Codebook:
        """The live codebook of ``object_id`` (see :func:`~ove6d.codebook.load_codebook`)."""
        self._check_root()
        for _ in range(OPEN_RETRIES):
            folder = self.version(object_id)
            if folder is None:
                known = [m["object_id"] for m in self.list()]
                raise ValueError(f"unknown object id {object_id!r} in {self.root}; the database "
                                 f"has {known}")
            try:
                return load_codebook(folder, weights_id, full_check, defer_checks)
            except FileNotFoundError:  # a writer deleted this version after we resolved it
                if self.version(object_id) == folder:  # not a writer's replacement: gone
                    raise
        raise ValueError(f"{object_id!r} in {self.root} keeps changing while being opened")

    def verify(self, object_id: str) -> dict:
        """Check every byte of the live codebook of ``object_id``; its ``meta.json``."""
        return self.open(object_id, full_check=True).meta

    # ---------------------------------------------------------------- writing
    def add(self, network: OVE6DNet, obj: ObjectModel, views: int = 4000,
            overwrite: bool = False, progress: bool = False) -> Codebook:
        """Build and store the codebook of ``obj`` under its name.

        Raises:
            ValueError: the id is invalid, the root is not a folder, or the id is taken (unless
                ``overwrite``: then the new codebook replaces the old one atomically).
        """
        with self._writing(obj.name):
            if not overwrite and self.version(obj.name) is not None:
                raise ValueError(f"{obj.name!r} is already in {self.root}; remove it or "
                                 f"overwrite")
            return self._store(build_codebook(network, obj, views, progress=progress))

    def ensure(self, network: OVE6DNet, obj: ObjectModel, views: int = 4000,
               progress: bool = False) -> bool:
        """Build the codebook of ``obj`` unless a usable one made from the same mesh, weights
        and number of views is stored; returns whether it was (re)built. A partial, corrupt or
        old-format codebook is rebuilt; two processes ensuring the same object build it once."""
        with self._writing(obj.name):
            wanted = (getattr(network, "weights_id", "untrained"), views, obj.mesh_hash)
            entry = self._entry(obj.name)
            if isinstance(entry, dict) and (
                    entry["weights_id"], entry["views"], entry["mesh_hash"]) == wanted:
                return False
            if isinstance(entry, str):
                log.warning("rebuilding %s: %s", obj.name, entry)
            self._store(build_codebook(network, obj, views, progress=progress))
            return True

    def remove(self, object_id: str) -> None:
        """Delete the codebook of ``object_id`` (ValueError when there is none)."""
        self._check_root()
        with self._writing(object_id):
            folder = self.folder(object_id)
            if not folder.is_dir():
                raise ValueError(f"unknown object id {object_id!r} in {self.root}")
            trash = self.root / f".removed-{object_id}-{secrets.token_hex(4)}"
            os.replace(folder, trash)  # atomic: readers now find no CURRENT
            shutil.rmtree(trash, ignore_errors=True)

    # ---------------------------------------------------------------- internals
    def _check_root(self) -> None:
        if not self.root.exists():
            raise FileNotFoundError(f"codebook database folder {self.root} does not exist")
        if not self.root.is_dir():
            raise ValueError(f"codebook database {self.root} is a file, not a folder")

    def _entry(self, object_id: str) -> dict | str | None:
        """The live codebook's meta.json, the reason it is unusable, or None (no such id)."""
        if not self.folder(object_id).is_dir():
            return None
        try:
            folder = self.version(object_id)
            if folder is None:
                legacy = (self.folder(object_id) / "meta.json").is_file()
                return ("made by an older version of ove6d (no CURRENT); rebuild it" if legacy
                        else "partial: no CURRENT (a writer was interrupted)")
            return check_codebook(folder)[0]
        except (ValueError, FileNotFoundError) as exc:
            return str(exc)

    def _store(self, codebook: Codebook) -> Codebook:
        """Write a new version of the codebook's object and make it live (lock held)."""
        folder = self.folder(codebook.object_id)
        folder.mkdir(parents=True, exist_ok=True)
        token = f"v-{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}-{secrets.token_hex(3)}"
        save_codebook(codebook, folder / token)
        write_atomically(folder / CURRENT, lambda tmp: Path(tmp).write_text(token + "\n"))
        self._clean(codebook.object_id)
        return codebook

    def _clean(self, object_id: str) -> None:
        """Delete everything of ``object_id`` but its live version (lock held): older versions,
        killed writers' temporaries, files of the older layout, interrupted removals."""
        folder = self.folder(object_id)
        live = self.version(object_id)
        for path in folder.iterdir() if folder.is_dir() else ():
            if path.name != CURRENT and path != live:
                shutil.rmtree(path) if path.is_dir() else path.unlink()
        for path in self.root.glob(f".removed-{object_id}-*"):
            shutil.rmtree(path, ignore_errors=True)

    @contextmanager
    def _writing(self, object_id: str) -> Iterator[None]:
        """Hold the writer's lock of ``object_id`` (waiting up to ``lock_timeout_s``)."""
        self.folder(object_id)  # a bad id fails before anything is built or created
        if self.root.exists() and not self.root.is_dir():
            raise ValueError(f"codebook database {self.root} is a file, not a folder")
        locks = self.root / ".locks"
        locks.mkdir(parents=True, exist_ok=True)
        with open(locks / f"{object_id}.lock", "a") as handle:
            deadline = time.monotonic() + self.lock_timeout_s
            waiting = False
            while True:
                try:
                    fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() > deadline:
                        raise TimeoutError(f"another process has been writing {object_id!r} in "
                                         f"{self.root} for over {self.lock_timeout_s:.0f} s; "
                                         f"try again later") from None
                    if not waiting:
                        log.info("waiting for another writer of %s in %s", object_id, self.root)
                        waiting = True
                    time.sleep(0.1)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)



StoreMode = Literal["ensure", "add", "overwrite"]


def store_codebooks(weights: str, db_dir: str | Path,
                    objects: Sequence[ObjectModel | Callable[[], ObjectModel]], views: int,
                    parallel: ParallelConfig | None = None, mode: StoreMode = "ensure",
                    device: str = "cpu") -> list[tuple[str, bool]]:
    """Codebooks of every object with the network ``weights`` (a shipped name or a file), built
    here one after another, or as parallel Ray tasks (one writer per object id; the
    database's locks keep concurrent writers apart).

    Args:
        objects: models, or picklable functions that make one (then a mesh is loaded, and its
            symmetry found, where its codebook is built).
        mode: ``ensure`` (:meth:`CodebookDatabase.ensure`: up-to-date ones are kept), ``add``
            (a taken id is an error) or ``overwrite`` (:meth:`CodebookDatabase.add`).
        device: where the network encodes the views (:func:`~ove6d.devices.resolve_device`).

    Returns:
        ``(object id, whether it was (re)built)`` per object, in order.
    """
    work = [(weights, str(db_dir), obj, views, mode, device) for obj in objects]
    return parallel_map(_ensure_one, work, parallel or ParallelConfig(), desc="codebooks",
                        unit="object")


def _ensure_one(work: tuple) -> tuple[str, bool]:
    weights, db_dir, source, views, mode, device = work
    obj = source if isinstance(source, ObjectModel) else source()
    database, network = CodebookDatabase(db_dir), shared_network(weights, device)
    if mode == "ensure":
        return obj.name, database.ensure(network, obj, views, progress=True)
    database.add(network, obj, views, overwrite=mode == "overwrite", progress=True)
    return obj.name, True
