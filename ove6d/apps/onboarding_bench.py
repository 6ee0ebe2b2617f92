"""Onboarding benchmark: time and peak memory of what makes a mesh file usable, per mesh.

For each mesh file, in a process of its own (a fresh memory count; a mesh that kills it is a
row, not the end of the run), with a ceiling on its address space (``--process-memory-mb``):

1. load: :func:`~ove6d.mesh.load_mesh`, recentred (as :func:`load_user_object` does);
2. symmetry: :func:`~ove6d.symmetry_detection.detect_symmetry` (no cache);
3. decomposition: :func:`~ove6d.objects.collision.convex_decomposition` in a fresh cache: the
   CoACD worker process, under its own time and memory limits (the ``--memory-limit-mb`` and
   ``--time-limit-s`` of onboarding), and the fallback it may take;
4. the object: :func:`~ove6d.objects.library.load_user_object` from the caches just filled;
5. codebook: :func:`~ove6d.codebook.build_codebook` with ``--views`` viewpoints;
6. first estimate: :meth:`~ove6d.estimator.PoseEstimator.estimate_one` on a rendered depth
   image of the object (LINEMOD camera, GT mask), the estimator made for it, with its ADD(-S)
   error as a fraction of the diameter.

Peak memory of a step is the process's resident high-water mark during it (``VmHWM``, reset
before each step through ``/proc/self/clear_refs``: Linux), plus, for the decomposition, the
CoACD worker's own peak (``RUSAGE_CHILDREN``; it is the only child). So it counts what the
machine must hold, the network and the earlier steps' objects included.

Meshes: one object of each of ``--families`` (procedural, written as PLY in mm), and generated
hostile ones (``--hostile``): ``huge`` (an icosphere of 20·4^S faces, S =
``--huge-subdivisions``), ``degenerate`` (a brick with every face twice, zero-area slivers and
unused vertices), ``open`` (a bowl cut from a sphere: not watertight), ``components`` (125
separate cubes), ``sheet`` (a flat square: no volume), ``noisy`` (a sphere with 30 % radial
noise: self-intersecting).

Usage::

    python -m ove6d.apps.onboarding_bench --out-dir outputs/onboarding-bench
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal, TypeVar, get_args

import numpy as np
import trimesh
from tqdm import tqdm

from ove6d.apps.reports import write_results
from ove6d.config import add_config_arguments, check_fields, check_range, config_from_args
from ove6d.objects.collision import DecompositionConfig
from ove6d.objects.library import FAMILIES, make_object
from ove6d.pretrained import DEFAULT_WEIGHTS
from ove6d.processes import cap_address_space, peak_rss_mb, reset_peak_rss

HostileMesh = Literal["huge", "degenerate", "open", "components", "sheet", "noisy"]
HOSTILE_MESHES: tuple[str, ...] = get_args(HostileMesh)
T = TypeVar("T")
STEPS = ("load", "symmetry", "decomposition", "object", "codebook", "estimate")


@dataclass(frozen=True)
class OnboardingBenchConfig:
    families: tuple[str, ...] = field(default=("can", "mug", "bracket"), metadata={
        "help": "procedural families, one object each"})
    family_seed: int = field(default=3, metadata={"help": "seed of the procedural objects"})
    hostile: tuple[HostileMesh, ...] = field(default=HOSTILE_MESHES, metadata={
        "help": "generated hostile meshes"})
    huge_subdivisions: int = field(default=7, metadata={
        "help": "subdivisions of the huge icosphere (20·4^S faces: 7 -> 327,680)"})
    views: int = field(default=500, metadata={"help": "codebook viewpoints per mesh"})
    weights: str = field(default=DEFAULT_WEIGHTS, metadata={"help": "network weights"})
    process_memory_mb: int = field(default=12288, metadata={
        "help": "address-space ceiling of each mesh's bench process (RLIMIT_AS), MiB"})
    mesh_timeout_s: float = field(default=900.0, metadata={
        "help": "longest one mesh's steps may take, s"})
    decomposition: DecompositionConfig = field(default_factory=DecompositionConfig)
    out_dir: str = field(default="outputs/onboarding-bench", metadata={
        "help": "results.json and table.md go here"})

    def __post_init__(self) -> None:
        check_fields(self)
        unknown = sorted(set(self.families) - set(FAMILIES))
        if unknown:
            raise ValueError(f"unknown families {unknown}; choose from {sorted(FAMILIES)}")
        check_range(self, "huge_subdivisions", 1, 8)
        check_range(self, "views", 1, 20000)
        check_range(self, "process_memory_mb", 2048)
        check_range(self, "mesh_timeout_s", 0, low_open=True)


# ---------------------------------------------------------------------- meshes
def hostile_meshes(huge_subdivisions: int = 7) -> dict[str, trimesh.Trimesh]:
    """Name -> hostile mesh in metres (see the module docstring), deterministic."""
    rng = np.random.default_rng(0)
    c = trimesh.creation
    brick = c.box((0.06, 0.1, 0.14))
    slivers = np.column_stack([brick.faces[:, 0], brick.faces[:, 0], brick.faces[:, 1]])
    degenerate = trimesh.Trimesh(np.vstack([brick.vertices, rng.uniform(-0.05, 0.05, (40, 3))]),
                                 np.vstack([brick.faces, brick.faces, slivers]), process=False)
    sphere = c.icosphere(subdivisions=4, radius=0.06)
    bowl = trimesh.Trimesh(sphere.vertices, sphere.faces[sphere.triangles_center[:, 2] < 0.02])
    cubes = [c.box((0.01, 0.01, 0.01)) for _ in range(125)]
    for cube, offset in zip(cubes, np.stack(np.meshgrid(*[np.arange(5)] * 3), -1).reshape(-1, 3)):
        cube.apply_translation(0.022 * offset)
    sheet = c.box((0.12, 0.12, 1.0))
    sheet = trimesh.Trimesh(sheet.vertices * [1, 1, 0], sheet.faces, process=False)  # flattened
    noisy = c.icosphere(subdivisions=3, radius=0.05)
    noisy = trimesh.Trimesh(noisy.vertices * rng.uniform(0.7, 1.3, (len(noisy.vertices), 1)),
                            noisy.faces, process=False)
    meshes = {"huge": c.icosphere(subdivisions=huge_subdivisions, radius=0.08),
              "degenerate": degenerate, "open": bowl, "components": trimesh.util.concatenate(cubes),
              "sheet": sheet, "noisy": noisy}
    return meshes


def write_meshes(config: OnboardingBenchConfig, folder: Path) -> list[Path]:
    """The benchmark's mesh files (PLY, millimetres) in ``folder``: families, then hostile."""
    meshes = {f"{family}-{config.family_seed}": make_object(family, config.family_seed).mesh
              for family in config.families}
    hostile = hostile_meshes(config.huge_subdivisions)
    meshes.update({name: hostile[name] for name in config.hostile})
    paths = []
    for name, mesh in meshes.items():
        path = folder / f"{name}.ply"
        trimesh.Trimesh(np.asarray(mesh.vertices) * 1000.0, mesh.faces, process=False).export(path)
        paths.append(path)
    return paths


# ---------------------------------------------------------------------- one mesh
class _Meter(logging.Handler):
    """Times the steps of one mesh into ``row``; keeps ``ove6d``'s log records (INFO and up)
    meanwhile, for the CoACD worker's peak and for the warnings."""

    def __init__(self, row: dict) -> None:
        super().__init__(logging.INFO)
        self.row = row
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)

    def __call__(self, step: str, fn: Callable[[], T]) -> T:
        """``fn()``; its time (s) and peak memory into ``row[step]``: this process's (MiB) plus
        that of the CoACD worker it ran (the ``coacd_worker`` of its log records)."""
        self.row["step"] = step  # where an exception came from
        seen = len(self.records)
        reset_peak_rss()
        start = time.perf_counter()
        value = fn()
        seconds = time.perf_counter() - start
        own = peak_rss_mb()
        worker = max((r.coacd_worker.peak_mb for r in self.records[seen:]
                      if hasattr(r, "coacd_worker")), default=0.0)
        self.row[step] = {"seconds": seconds, "peak_mb": own + worker,
                          "process_peak_mb": own, "worker_peak_mb": worker}
        return value


def measure_mesh(path: str, config: OnboardingBenchConfig) -> dict:
    """The steps of the module docstring on one mesh file (mm); the row (steps not reached are
    absent; ``error`` names the step that raised and the message)."""
    # Imported here, in the mesh's own process: the parent never loads torch or GL.
    from ove6d.camera import Camera
    from ove6d.codebook import build_codebook
    from ove6d.estimator import PoseEstimator
    from ove6d.mesh import load_mesh, recenter
    from ove6d.metrics import add_or_adds_error
    from ove6d.objects.collision import convex_decomposition
    from ove6d.objects.library import load_user_object
    from ove6d.pretrained import load_pretrained
    from ove6d.render import MeshRenderer
    from ove6d.symmetry_detection import detect_symmetry
    from ove6d.transforms import axis_angle_matrix

    network = load_pretrained(config.weights)
    row: dict = {"mesh": Path(path).stem}
    meter = _Meter(row)
    logger = logging.getLogger("ove6d")
    level = logger.level
    logger.addHandler(meter)
    logger.setLevel(logging.INFO)  # the worker's peak comes in an INFO record
    try:
        with tempfile.TemporaryDirectory(prefix="ove6d-onboard-") as cache:
            mesh = meter("load", lambda: recenter(load_mesh(path, "mm", center=False)))
            row.update(faces=len(mesh.faces), watertight=bool(mesh.is_watertight),
                       parts=len(mesh.split(only_watertight=False)))
            symmetry = meter("symmetry", lambda: detect_symmetry(mesh))
            row["symmetry_kind"] = symmetry.kind
            parts = meter("decomposition", lambda: convex_decomposition(
                mesh, config.decomposition, cache_dir=cache))
            row["pieces"] = len(parts)
            obj = meter("object", lambda: load_user_object(
                path, units="mm", symmetry=symmetry, cache_dir=cache,
                decomposition=config.decomposition))
            codebook = meter("codebook", lambda: build_codebook(network, obj, config.views))
            camera = Camera.linemod()
            R = axis_angle_matrix(np.array([1.0, 1.0, 0.0]) / np.sqrt(2), 0.6)
            t = np.array([0.02, -0.01, max(0.6, 4 * obj.diameter_m)])
            with MeshRenderer([obj.mesh]) as renderer:
                frame = renderer.render(camera, R[None], t[None])
            with PoseEstimator(network, {obj.name: codebook}) as estimator:
                estimate = meter("estimate", lambda: estimator.estimate_one(
                    frame.depth_m, camera, obj.name, frame.mask(0)))
            row["status"] = estimate.status
            if estimate.has_pose:
                row["add_d"] = add_or_adds_error(estimate.R_obj2cam, estimate.t_obj2cam_m, R, t,
                                                 obj.mesh.vertices, obj.symmetry) / obj.diameter_m
    except Exception as exc:  # a row that says where and why
        row["error"] = f"{row['step']}: {type(exc).__name__}: {str(exc)[:200]}"
    finally:
        logger.removeHandler(meter)
        logger.setLevel(level)
    row["warnings"] = [r.getMessage() for r in meter.records if r.levelno >= logging.WARNING]
    return row


def _measure_child(path: str, config: OnboardingBenchConfig, send) -> None:
    cap_address_space(config.process_memory_mb)
    send.send(measure_mesh(path, config))
    send.close()


def measure_in_own_process(path: Path, config: OnboardingBenchConfig) -> dict:
    """:func:`measure_mesh` in a spawned process under ``process_memory_mb`` and
    ``mesh_timeout_s``; a process that died or hung is a row saying so."""
    context = multiprocessing.get_context("spawn")  # our own script: it has a main guard
    receive, send = context.Pipe(duplex=False)
    child = context.Process(target=_measure_child, args=(str(path), config, send), daemon=True)
    child.start()
    send.close()
    try:
        if not receive.poll(config.mesh_timeout_s):
            return {"mesh": path.stem, "error": f"timed out after {config.mesh_timeout_s:g} s"}
        row = receive.recv()
        child.join(timeout=30)  # let it exit by itself: no leaked semaphores
        return row
    except EOFError:
        child.join()
        return {"mesh": path.stem, "error": f"bench process died (exit status {child.exitcode})"}
    finally:
        if child.is_alive():
            child.kill()
            child.join()
        receive.close()


# ---------------------------------------------------------------------- report
def _cell(row: dict, step: str) -> str:
    if step not in row:
        return "–"
    return f"{row[step]['seconds']:.1f} s, {row[step]['peak_mb']:.0f} MB"


def format_table(rows: list[dict]) -> str:
    """Markdown: per mesh, time and peak memory of each step, and what came out."""
    lines = ["| mesh | faces | symmetry | decomposition (pieces; worker peak) | codebook | "
             "first estimate "
             "(ADD(-S)/d) | peak MB |", "| --- | ---: | --- | --- | --- | --- | ---: |"]
    for row in rows:
        peaks = [row[s]["peak_mb"] for s in STEPS if s in row]
        peak = f"{max(peaks):.0f}" if peaks else "–"
        symmetry = f"{_cell(row, 'symmetry')} ({row['symmetry_kind']})" if "symmetry" in row \
            else "–"
        pieces = (f"{_cell(row, 'decomposition')} ({row['pieces']}; worker "
                  f"{row['decomposition']['worker_peak_mb']:.0f} MB)") if "pieces" in row else "–"
        estimate = _cell(row, "estimate")
        if "add_d" in row:
            estimate += f" ({row['add_d']:.3f})"
        elif "status" in row:
            estimate += f" ({row['status']})"
        lines.append(f"| {row['mesh']} | {row.get('faces', '–')} | {symmetry} | {pieces} | "
                     f"{_cell(row, 'codebook')} | {estimate} | {peak} |")
    lines += [f"- {row['mesh']}: {row['error']}" for row in rows if "error" in row]
    lines += [f"- {row['mesh']}: {message}" for row in rows for message in row.get("warnings", [])]
    return "\n".join(lines)


def run_bench(config: OnboardingBenchConfig, progress: bool = True) -> dict:
    """Every mesh in its own process; the rows and the run's wall time."""
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="ove6d-onboard-meshes-") as folder:
        paths = write_meshes(config, Path(folder))
        rows = [measure_in_own_process(p, config)
                for p in tqdm(paths, desc="onboarding", unit="mesh", disable=not progress)]
    return {"config": asdict(config), "rows": rows, "seconds": time.perf_counter() - start}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ove6d.apps.onboarding_bench",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_arguments(parser, OnboardingBenchConfig)
    config = config_from_args(OnboardingBenchConfig, parser.parse_args(argv))
    results = run_bench(config)
    table = format_table(results["rows"]) + f"\n\n{len(results['rows'])} meshes in " \
                                            f"{results['seconds']:.0f} s"
    write_results(results, table, config.out_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
