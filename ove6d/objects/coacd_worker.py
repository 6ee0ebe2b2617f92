"""CoACD in a fresh interpreter: ``python -m ove6d.objects.coacd_worker FOLDER``.

Started by :func:`ove6d.objects.collision.convex_decomposition`, never by hand. A new
interpreter (not a ``multiprocessing`` child) imports nothing of its caller: a caller's script
without an ``if __name__ == "__main__":`` guard is not run again. Everything crosses in files
that load without code execution:

- in ``FOLDER``: ``vertices.npy`` (V, 3) float64 metres, ``faces.npy`` (F, 3) int64, and
  ``job.json`` with ``threshold``, ``max_parts``, ``seed`` and ``memory_limit_mb``;
- out: ``pieces.npz`` (``count``, then ``v0``, ``f0``, ... per convex piece) or ``error.json``
  (``{"error": "Type: message"}``), and ``peak.json`` (``{"peak_rss_mb": ...}``, its resident
  high-water mark).

The worker caps its own address space (``RLIMIT_AS``) at ``memory_limit_mb`` before it reads
the mesh or imports CoACD. Exit status: 0 pieces written, :data:`RAISED_EXIT` CoACD raised
(``error.json``), :data:`MEMORY_EXIT` an allocation failed under the ceiling.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from ove6d.processes import cap_address_space, peak_rss_mb

RAISED_EXIT = 2
MEMORY_EXIT = 3


def decompose(folder: Path) -> None:
    """Read the job in ``folder``, run CoACD, write ``pieces.npz`` (see the module docstring)."""
    job = json.loads((folder / "job.json").read_text())
    cap_address_space(int(job["memory_limit_mb"]))
    vertices = np.load(folder / "vertices.npy", allow_pickle=False)
    faces = np.load(folder / "faces.npy", allow_pickle=False)
    import coacd  # imported under the ceiling: only user meshes need it

    coacd.set_log_level("error")
    pieces = coacd.run_coacd(coacd.Mesh(vertices, faces), threshold=float(job["threshold"]),
                             max_convex_hull=int(job["max_parts"]), seed=int(job["seed"]),
                             preprocess_mode="off")
    write_pieces(folder / "pieces.npz", pieces)


def write_pieces(path: str | Path, pieces: Iterable[Sequence[np.ndarray]],
                 compress: bool = False) -> None:
    """Save ``[(vertices (V, 3) m, faces (F, 3)), ...]`` as ``.npz``: ``count``, ``v0``, ``f0``, ..."""
    arrays = {}
    for i, (v, f) in enumerate(pieces):
        arrays[f"v{i}"] = np.asarray(v, dtype=np.float64)
        arrays[f"f{i}"] = np.asarray(f, dtype=np.int64)
    save = np.savez_compressed if compress else np.savez
    save(path, count=np.array(len(pieces)), **arrays)


def read_pieces(path: str | Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """The pieces :func:`write_pieces` saved (no pickle)."""
    with np.load(path, allow_pickle=False) as data:
        return [(data[f"v{i}"], data[f"f{i}"]) for i in range(int(data["count"]))]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m ove6d.objects.coacd_worker FOLDER", file=sys.stderr)
        return 1
    folder = Path(argv[0])
    try:
        decompose(folder)
        code = 0
    except MemoryError:
        os._exit(MEMORY_EXIT)  # nothing more to allocate: the exit status says it
    except Exception as exc:  # the parent decides what to do
        (folder / "error.json").write_text(json.dumps({"error": f"{type(exc).__name__}: {exc}"}))
        code = RAISED_EXIT
    (folder / "peak.json").write_text(json.dumps({"peak_rss_mb": peak_rss_mb()}))
    return code


if __name__ == "__main__":
    sys.exit(main())
