"""Convex collision pieces for user meshes (MuJoCo collides each mesh geom as its convex hull).

CoACD (approximate convex decomposition) takes seconds per mesh, so results are cached on disk
by the hash of the mesh and the parameters, as ``.npz`` files loaded without pickle.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import trimesh

from ove6d.cache import cache_dir
from ove6d.files import write_atomically
from ove6d.mesh import mesh_hash


def default_cache_dir() -> Path:
    """The user cache's ``collision`` folder (:func:`ove6d.cache.cache_dir`)."""
    return cache_dir("collision")


def convex_decomposition(mesh: trimesh.Trimesh, threshold: float = 0.05, max_parts: int = 32,
                         seed: int = 0, cache_dir: str | Path | None = None
                         ) -> list[trimesh.Trimesh]:
    """Convex pieces of ``mesh`` by CoACD, cached by mesh hash.

    Args:
        mesh: watertight-ish triangle mesh in metres.
        threshold: CoACD concavity threshold (smaller: more, tighter pieces).
        max_parts: cap on the number of pieces (-1 for none).
        seed: CoACD's random seed (results are deterministic per seed).
        cache_dir: where decompositions are kept; default :func:`default_cache_dir`.
    """
    key = hashlib.sha256(f"{mesh_hash(mesh)}:{threshold}:{max_parts}:{seed}".encode()).hexdigest()
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = cache / f"{key[:32]}.npz"
    if path.is_file():
        return _load_parts(path)
    import coacd  # imported lazily: only user meshes need it

    coacd.set_log_level("error")
    pieces = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces)),
        threshold=threshold, max_convex_hull=max_parts, seed=seed)
    parts = [trimesh.Trimesh(np.asarray(v), np.asarray(f), process=True) for v, f in pieces]
    parts = [p.convex_hull for p in parts if len(p.faces) >= 4]
    if not parts:
        parts = [mesh.convex_hull]
    _save_parts(path, parts)
    return parts


def _save_parts(path: Path, parts: list[trimesh.Trimesh]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {}
    for i, part in enumerate(parts):
        arrays[f"v{i}"] = np.asarray(part.vertices, dtype=np.float64)
        arrays[f"f{i}"] = np.asarray(part.faces, dtype=np.int64)
    # atomic: a concurrent reader never sees half a file
    write_atomically(path, lambda p: np.savez_compressed(p, count=np.array(len(parts)), **arrays))


def _load_parts(path: Path) -> list[trimesh.Trimesh]:
    with np.load(path, allow_pickle=False) as data:
        return [trimesh.Trimesh(data[f"v{i}"], data[f"f{i}"], process=False)
                for i in range(int(data["count"]))]
