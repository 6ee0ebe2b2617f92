"""Convex collision pieces for user meshes (MuJoCo collides each mesh geom as its convex hull).

CoACD (approximate convex decomposition) takes seconds per mesh, so results are cached on disk
by the hash of the mesh and the parameters, as ``.npz`` files loaded without pickle. It runs in
a child process bounded in time (``time_limit_s``, 30 s): past it the child is killed and the
convex hulls of the mesh's connected parts stand in, with a warning (and are cached too). Its
manifold preprocessing is off: on non-watertight meshes it ran for minutes (a 672-face open can:
over 100 s with it, 13 s without), and MuJoCo only needs convex pieces near the surface.
"""

from __future__ import annotations

import hashlib
import logging
import multiprocessing
from pathlib import Path

import numpy as np
import trimesh

from ove6d.cache import cache_dir
from ove6d.files import write_atomically
from ove6d.mesh import mesh_hash

log = logging.getLogger(__name__)
TIME_LIMIT_S = 30.0


def default_cache_dir() -> Path:
    """The user cache's ``collision`` folder (:func:`ove6d.cache.cache_dir`)."""
    return cache_dir("collision")


def convex_decomposition(mesh: trimesh.Trimesh, threshold: float = 0.05, max_parts: int = 32,
                         seed: int = 0, cache_dir: str | Path | None = None,
                         time_limit_s: float = TIME_LIMIT_S) -> list[trimesh.Trimesh]:
    """Convex pieces of ``mesh`` by CoACD, cached by mesh hash.

    Args:
        mesh: triangle mesh in metres (watertight or not).
        threshold: CoACD concavity threshold (smaller: more, tighter pieces).
        max_parts: cap on the number of pieces (-1 for none).
        seed: CoACD's random seed (results are deterministic per seed).
        cache_dir: where decompositions are kept; default :func:`default_cache_dir`.
        time_limit_s: longest CoACD may run; then the convex hulls of the connected parts.
    """
    key = hashlib.sha256(f"{mesh_hash(mesh)}:{threshold}:{max_parts}:{seed}".encode()).hexdigest()
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = cache / f"{key[:32]}.npz"
    if path.is_file():
        return _load_parts(path)
    pieces = _decompose(np.asarray(mesh.vertices, dtype=np.float64),
                        np.asarray(mesh.faces, dtype=np.int64), threshold, max_parts, seed,
                        time_limit_s)
    if pieces is None:
        log.warning("CoACD did not decompose a %d-face mesh within %.0f s: using the convex "
                    "hulls of its connected parts", len(mesh.faces), time_limit_s)
        pieces = [(c.vertices, c.faces) for c in mesh.split(only_watertight=False)]
    parts = [trimesh.Trimesh(np.asarray(v), np.asarray(f), process=True) for v, f in pieces]
    parts = [p.convex_hull for p in parts if len(p.faces) >= 4 and p.area > 0]
    if not parts:
        parts = [mesh.convex_hull]
    _save_parts(path, parts)
    return parts


def _decompose(vertices: np.ndarray, faces: np.ndarray, threshold: float, max_parts: int,
               seed: int, time_limit_s: float) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """CoACD's pieces, from a child process killed after ``time_limit_s`` (then None)."""
    context = multiprocessing.get_context("spawn")  # no fork of a process holding GL or torch
    receive, send = context.Pipe(duplex=False)
    child = context.Process(target=_coacd_child, daemon=True,
                            args=(vertices, faces, threshold, max_parts, seed, send))
    child.start()
    send.close()
    try:
        result = receive.recv() if receive.poll(time_limit_s) else None
    except EOFError:  # the child died
        result = None
    finally:
        child.kill()
        child.join()
        receive.close()
    if isinstance(result, str):
        log.warning("CoACD failed (%s)", result)
        return None
    return result


def _coacd_child(vertices, faces, threshold, max_parts, seed, send) -> None:
    """Run CoACD and send its pieces [(vertices, faces), ...], or the error's text."""
    try:
        import coacd  # imported here: only user meshes need it

        coacd.set_log_level("error")
        pieces = coacd.run_coacd(coacd.Mesh(vertices, faces), threshold=threshold,
                                 max_convex_hull=max_parts, seed=seed, preprocess_mode="off")
        send.send([(np.asarray(v), np.asarray(f)) for v, f in pieces])
    except Exception as exc:  # the parent decides what to do
        send.send(f"{type(exc).__name__}: {exc}")
    finally:
        send.close()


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
