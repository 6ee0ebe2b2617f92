"""Convex collision pieces for user meshes (MuJoCo collides each mesh geom as its convex hull).

CoACD (approximate convex decomposition) takes seconds per mesh, so results are cached on disk
by the hash of the mesh and the parameters, as ``.npz`` files loaded without pickle. It runs in
a fresh interpreter (``python -m ove6d.objects.coacd_worker``, the mesh passed as ``.npy``
files): no ``multiprocessing`` child, so a caller's script without an ``if __name__ ==
"__main__":`` guard is not run again. The worker is bounded in time (``time_limit_s``, 30 s:
then it is killed) and in memory (``memory_limit_mb``, 2 GB of address space, ``RLIMIT_AS``
set in the worker). When it gives no pieces — timed out, exceeded its memory ceiling, crashed
or raised, which the warning says — the convex hulls of the mesh's connected parts stand in.
Those are cached too (under the limits: larger limits try again), except after a crash. Its
manifold preprocessing is off: on non-watertight meshes it ran for minutes (a 672-face open can:
over 100 s with it, 13 s without), and MuJoCo only needs convex pieces near the surface.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
import trimesh
from scipy.spatial import QhullError

from ove6d.cache import cache_dir
from ove6d.config import check_fields, check_range
from ove6d.files import write_atomically
from ove6d.mesh import mesh_hash
from ove6d.objects.coacd_worker import MEMORY_EXIT, RAISED_EXIT, read_pieces, write_pieces
from ove6d.processes import peak_rss_mb

log = logging.getLogger(__name__)
PACKAGE_ROOT = Path(__file__).resolve().parents[2]
"""The folder holding the ``ove6d`` package: the worker imports the same code as its parent."""
WORKER_MODULE = "ove6d.objects.coacd_worker"
"""What ``python -m`` runs to decompose (see that module for its files and exit status)."""
POLL_S = 0.05
"""How often the parent looks at the worker (exit, time, peak memory), s."""
OUT_OF_MEMORY_TEXT = ("std::bad_alloc", "MemoryError", "Cannot allocate memory")
"""What a worker's output shows when an allocation failed outside Python (then it aborts)."""


@dataclass(frozen=True)
class DecompositionConfig:
    """Settings of :func:`convex_decomposition`."""

    threshold: float = field(default=0.05, metadata={
        "help": "CoACD concavity threshold (smaller: more, tighter pieces)"})
    max_parts: int = field(default=32, metadata={
        "help": "cap on the number of pieces (-1: none)"})
    seed: int = field(default=0, metadata={
        "help": "CoACD's random seed (pieces are deterministic per seed)"})
    time_limit_s: float = field(default=30.0, metadata={
        "help": "longest the decomposition may run, s; then the hulls of the connected parts"})
    memory_limit_mb: int = field(default=2048, metadata={
        "help": "address-space ceiling of the decomposition's process (RLIMIT_AS), MiB; "
                "past it the hulls of the connected parts"})

    def __post_init__(self) -> None:
        check_fields(self)
        check_range(self, "threshold", 0.01, 1.0)
        if self.max_parts != -1:
            check_range(self, "max_parts", 1)
        check_range(self, "time_limit_s", 0, 86400, low_open=True)
        check_range(self, "memory_limit_mb", 64, 2**20)

    def cache_key(self, mesh: trimesh.Trimesh) -> str:
        """Name of the cache entry of ``mesh``'s pieces (hex); the limits do not enter it."""
        text = f"{mesh_hash(mesh)}:{self.threshold}:{self.max_parts}:{self.seed}"
        return hashlib.sha256(text.encode()).hexdigest()[:32]


WorkerOutcome = Literal["decomposed", "timed out", "memory ceiling", "crashed", "raised"]


@dataclass(frozen=True)
class WorkerRun:
    """What one CoACD worker did.

    Attributes:
        pieces: CoACD's convex pieces ``[(vertices (V, 3) m, faces (F, 3)), ...]``, or None.
        outcome: ``decomposed`` (pieces), else why there are none.
        failure: what happened, in words, when there are none ("timed out after 30 s",
            "exceeded its memory ceiling of 2048 MB", "crashed (signal SIGSEGV: ...)",
            "raised ValueError: ...").
        seconds: wall time of the worker.
        peak_mb: the worker's resident high-water mark, MiB: its own report when it exits by
            itself, else the last of the samples taken every :data:`POLL_S` (``/proc``).
    """

    pieces: list[tuple[np.ndarray, np.ndarray]] | None
    outcome: WorkerOutcome
    failure: str
    seconds: float
    peak_mb: float

    @property
    def cacheable(self) -> bool:
        """Whether the outcome is the mesh's: not a crash (which may be the machine's)."""
        return self.outcome != "crashed"


def default_cache_dir() -> Path:
    """The user cache's ``collision`` folder (:func:`ove6d.cache.cache_dir`)."""
    return cache_dir("collision")


def convex_decomposition(mesh: trimesh.Trimesh, config: DecompositionConfig | None = None,
                         cache_dir: str | Path | None = None) -> list[trimesh.Trimesh]:
    """Convex pieces of ``mesh`` by CoACD, cached by mesh hash (see the module docstring).

    Args:
        mesh: triangle mesh in metres (watertight or not).
        config: CoACD's parameters and the worker's time and memory limits.
        cache_dir: where decompositions are kept; default :func:`default_cache_dir`.

    Returns:
        Convex pieces in the mesh's frame (metres): CoACD's, or the convex hulls of the
        connected parts when it gave none (with a warning saying why).
    """
    config = config or DecompositionConfig()
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    key = config.cache_key(mesh)
    path = cache / f"{key}.npz"
    fallback_path = cache / f"{key}-hulls-{config.time_limit_s:g}s-{config.memory_limit_mb}MB.npz"
    for cached in (path, fallback_path):
        if cached.is_file():
            return _load_parts(cached)
    run = _decompose(np.asarray(mesh.vertices, dtype=np.float64),
                     np.asarray(mesh.faces, dtype=np.int64), config)
    extra = {"coacd_worker": run}  # for callers that measure (the onboarding bench, fuzz)
    if run.pieces is None:
        parts = _hulls_of_parts(mesh)
        log.warning("CoACD %s on a %d-face mesh: using the convex hulls of its %d connected "
                    "part(s)", run.failure, len(mesh.faces), len(parts), extra=extra)
        path = fallback_path if run.cacheable else None
    else:
        log.info("CoACD: %d pieces of a %d-face mesh in %.1f s (worker peak %.0f MB)",
                 len(run.pieces), len(mesh.faces), run.seconds, run.peak_mb, extra=extra)
        parts = [trimesh.Trimesh(np.asarray(v), np.asarray(f), process=True)
                 for v, f in run.pieces]
        parts = [p.convex_hull for p in parts if len(p.faces) >= 4 and p.area > 0]
    if not parts:
        parts = [mesh.convex_hull]
    if path is not None:
        _save_parts(path, parts)
    return parts


def _hulls_of_parts(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """Convex hulls of the parts of ``mesh`` whose vertices faces join (flat parts left out).

    Vertex components of the face graph, then qhull of each part's vertices; no sub-meshes
    are built. On a 1.3 M-face icosphere: 67 s and 1.05 GB above the process's size, against
    83 s and 1.6 GB for hulls of ``mesh.split`` parts (one run each, 2 busy cores; qhull of
    its 655k vertices, all on the hull, is most of it). Duplicate faces do not split a part
    (``mesh.split`` made 32 parts of a 36-face brick with its faces twice)."""
    faces = np.asarray(mesh.faces)
    count = len(mesh.vertices)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    graph = scipy.sparse.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])),
                                    shape=(count, count))
    _, labels = scipy.sparse.csgraph.connected_components(graph, directed=False)
    used = np.zeros(count, dtype=bool)
    used[faces.ravel()] = True
    vertices = np.asarray(mesh.vertices)
    hulls = []
    for label in np.unique(labels[used]):
        points = vertices[used & (labels == label)]
        if len(points) < 4:
            continue
        spread = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
        if spread[2] <= 1e-9 * spread[0]:  # a flat part: no volume to collide with
            continue
        try:
            hulls.append(trimesh.convex.convex_hull(points))
        except QhullError:  # nearly flat after all
            continue
    return hulls


def _decompose(vertices: np.ndarray, faces: np.ndarray, config: DecompositionConfig
               ) -> WorkerRun:
    """Run a :mod:`ove6d.objects.coacd_worker` process on the mesh, within the limits."""
    job = {"threshold": config.threshold, "max_parts": config.max_parts, "seed": config.seed,
           "memory_limit_mb": config.memory_limit_mb}
    with tempfile.TemporaryDirectory(prefix="ove6d-coacd-") as tmp:
        folder = Path(tmp)
        np.save(folder / "vertices.npy", vertices)
        np.save(folder / "faces.npy", faces)
        (folder / "job.json").write_text(json.dumps(job))
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(
            [str(PACKAGE_ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
        start = time.perf_counter()
        with open(folder / "output.txt", "wb") as output:
            child = subprocess.Popen([sys.executable, "-m", WORKER_MODULE, str(folder)],
                                     cwd=folder, env=env, stdin=subprocess.DEVNULL,
                                     stdout=output, stderr=subprocess.STDOUT)
            peak_mb = 0.0
            try:
                while (code := child.poll()) is None and \
                        time.perf_counter() - start < config.time_limit_s:
                    peak_mb = max(peak_mb, peak_rss_mb(child.pid))
                    time.sleep(POLL_S)
            finally:
                if child.poll() is None:
                    child.kill()
                    child.wait()
        seconds = time.perf_counter() - start

        def failed(outcome: WorkerOutcome, what: str) -> WorkerRun:
            return WorkerRun(None, outcome, what, seconds, peak_mb)

        if code is None:
            return failed("timed out", f"timed out after {config.time_limit_s:g} s")
        if (folder / "peak.json").is_file():  # its own last word: later than the last sample
            peak_mb = max(peak_mb, json.loads((folder / "peak.json").read_text())["peak_rss_mb"])
        text = (folder / "output.txt").read_text(errors="replace")
        if code == 0:
            return WorkerRun(read_pieces(folder / "pieces.npz"), "decomposed", "", seconds,
                             peak_mb)
        if code == RAISED_EXIT:
            error = json.loads((folder / "error.json").read_text())["error"]
            return failed("raised", f"raised {error}")
    if code == MEMORY_EXIT or any(sign in text for sign in OUT_OF_MEMORY_TEXT):
        return failed("memory ceiling",
                      f"exceeded its memory ceiling of {config.memory_limit_mb} MB")
    how = f"signal {_signal_name(-code)}" if code < 0 else f"exit code {code}"
    last = text.strip().splitlines()[-1][:200] if text.strip() else "no output"
    return failed("crashed", f"crashed ({how}: {last})")


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:  # a real-time signal
        return str(number)


def _save_parts(path: Path, parts: list[trimesh.Trimesh]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pieces = [(part.vertices, part.faces) for part in parts]
    # atomic: a concurrent reader never sees half a file
    write_atomically(path, lambda p: write_pieces(p, pieces, compress=True))


def _load_parts(path: Path) -> list[trimesh.Trimesh]:
    return [trimesh.Trimesh(v, f, process=False) for v, f in read_pieces(path)]
