"""Fuzz the file readers: seeded malformed inputs, each must give a clear error or an answer.

Readers: depth and mask images (``.npy``, PNG), intrinsics JSON, codebook folders (opened with
the full check), BOP datasets (every image's camera, depth, instances and masks, and the object
models) and BOP results CSVs, mesh files (OBJ, PLY, STL), onboarding: a PLY through
:func:`~ove6d.objects.library.load_user_object` (symmetry detection, the CoACD worker; caches
in the run's temporary folder), and the segmenter: a depth ``.npy`` segmented by the shipped
weights, and a folder of segmenter weights and config loaded. Each case takes one valid seed
file and breaks it: truncation, flipped, inserted or deleted bytes, random bytes, an empty file,
a duplicated block, or, for JSON, values replaced by other types, NaN-like strings, huge
numbers and deep nesting, keys removed. An outcome is ``answer`` (the reader returned), ``clear``
(``ValueError``, ``TypeError`` or ``FileNotFoundError`` with a message), or a failure:
``traceback`` (any other exception), ``timeout`` (over ``--case-timeout-s``) or ``memory`` (the
process grew by more than ``--memory-mb``, or hit its address-space limit, or a CoACD worker it
started peaked above ``--memory-mb``: the worker's ceiling is ``--memory-mb`` too, and its time
limit half the case's). A CoACD fallback (timed out, memory ceiling, crashed, raised) is an
answer: the object loads with convex hulls; the summary counts them by kind.

Usage::

    python -m ove6d.apps.fuzz --cases 1000 --out-file outputs/fuzz.json

Exit status 1 when any case fails. A small seeded subset runs in the tests.
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import os
import resource
import shutil
import signal
import sys
import tempfile
import time
import traceback
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path

import cv2
import numpy as np
import trimesh
from tqdm import tqdm

from ove6d.bop import BopDataset, read_results_csv, write_results_csv
from ove6d.camera import Camera
from ove6d.codebook import build_codebook, load_codebook, save_codebook
from ove6d.config import add_config_arguments, check_fields, check_range, config_from_args
from ove6d.files import write_atomically
from ove6d.inout import load_depth, load_mask, parse_intrinsics
from ove6d.mesh import export_mesh, load_mesh
from ove6d.network import build_network
from ove6d.objects.collision import DecompositionConfig
from ove6d.objects.library import load_user_object, make_object
from ove6d.pretrained import WEIGHTS_DIR
from ove6d.segmentation.segmenter import DEFAULT_SEGMENTER, InstanceSegmenter, load_segmenter

CLEAR = (ValueError, TypeError, FileNotFoundError)
FAILURES = ("traceback", "timeout", "memory")


@dataclass(frozen=True)
class FuzzConfig:
    cases: int = field(default=1000, metadata={"help": "malformed inputs in all"})
    seed: int = field(default=0, metadata={"help": "seed of the mutations"})
    case_timeout_s: int = field(default=20, metadata={"help": "longest a case may run"})
    memory_mb: int = field(default=2048, metadata={
        "help": "largest growth of the process a case may cause"})
    out_file: str = field(default="", metadata={"help": "also write the summary JSON here"})

    def __post_init__(self) -> None:
        check_fields(self)
        for name in ("cases", "case_timeout_s", "memory_mb"):
            check_range(self, name, 1)


class _Timeout(Exception):
    pass


# ---------------------------------------------------------------------- seed inputs
def _seed_files(root: Path) -> dict[str, Path]:
    """One valid input per reader under ``root`` (created)."""
    root.mkdir(parents=True)
    depth = np.full((48, 64), 0.8, np.float32)
    np.save(root / "depth.npy", depth)
    cv2.imwrite(str(root / "depth.png"), np.rint(depth * 1000).astype(np.uint16))
    mask = np.zeros((48, 64), np.uint8)
    mask[10:30, 20:40] = 255
    cv2.imwrite(str(root / "mask.png"), mask)
    np.save(root / "mask.npy", mask > 0)
    (root / "K.json").write_text(json.dumps({"K": [572.4, 0, 325.3, 0, 573.6, 242.0, 0, 0, 1],
                                             "width": 640, "height": 480, "depth_scale": 1.0}))
    obj = make_object("box", 1)
    for suffix in (".obj", ".ply", ".stl"):
        mesh_path = root / f"mesh{suffix}"
        if suffix == ".stl":
            trimesh.Trimesh(obj.mesh.vertices * 1000, obj.mesh.faces).export(mesh_path)
        else:
            export_mesh(obj.mesh, mesh_path, units="mm")
    network = build_network("tiny")
    network.weights_id = "fuzz"
    save_codebook(build_codebook(network, obj, views=8), root / "codebook")
    _write_bop(root / "bop", obj)
    scene = np.full((120, 160), 0.9, np.float32)  # a table with two boxes on it
    scene[30:60, 40:80] = scene[70:100, 90:140] = 0.84
    np.save(root / "scene.npy", scene)
    (root / "segmenter").mkdir()
    for suffix in (".safetensors", ".json"):
        shutil.copyfile(WEIGHTS_DIR / f"{DEFAULT_SEGMENTER}{suffix}",
                        root / "segmenter" / f"{DEFAULT_SEGMENTER}{suffix}")
    return {"depth.npy": root / "depth.npy", "depth.png": root / "depth.png",
            "mask.png": root / "mask.png", "mask.npy": root / "mask.npy",
            "K.json": root / "K.json", "mesh.obj": root / "mesh.obj",
            "mesh.ply": root / "mesh.ply", "mesh.stl": root / "mesh.stl",
            "codebook": root / "codebook", "bop": root / "bop",
            "results.csv": root / "bop" / "fuzz_ove6dsim-test.csv", "onboard.ply": root / "mesh.ply",
            "segment.npy": root / "scene.npy", "segmenter": root / "segmenter"}


def _write_bop(root: Path, obj) -> None:
    """A one-image BOP dataset of one object (written by hand: the format, not our exporter)."""
    scene = root / "test" / "000001"
    for sub in ("depth", "mask_visib"):
        (scene / sub).mkdir(parents=True)
    (root / "models").mkdir()
    export_mesh(obj.mesh, root / "models" / "obj_000001.ply", units="mm")
    (root / "models" / "models_info.json").write_text(json.dumps(
        {"1": {"diameter": 1000 * obj.diameter_m, **obj.symmetry.to_bop()}}))
    (root / "camera.json").write_text(json.dumps({"width": 64, "height": 48,
                                                  "depth_scale": 1.0}))
    (scene / "scene_camera.json").write_text(json.dumps(
        {"0": {"cam_K": [60.0, 0, 32, 0, 60.0, 24, 0, 0, 1], "depth_scale": 1.0}}))
    (scene / "scene_gt.json").write_text(json.dumps(
        {"0": [{"obj_id": 1, "cam_R_m2c": np.eye(3).ravel().tolist(),
                "cam_t_m2c": [0.0, 0.0, 800.0]}]}))
    (scene / "scene_gt_info.json").write_text(json.dumps({"0": [{"visib_fract": 0.9}]}))
    cv2.imwrite(str(scene / "depth" / "000000.png"), np.full((48, 64), 800, np.uint16))
    mask = np.zeros((48, 64), np.uint8)
    mask[10:30, 20:40] = 255
    cv2.imwrite(str(scene / "mask_visib" / "000000_000000.png"), mask)
    write_results_csv(root / "fuzz_ove6dsim-test.csv", [
        {"scene_id": 1, "im_id": 0, "obj_id": 1, "score": 0.9, "R": np.eye(3),
         "t_m": np.array([0.0, 0.0, 0.8]), "time_s": 0.1}])


# ---------------------------------------------------------------------- readers
def _read_bop(root: Path) -> None:
    dataset = BopDataset(root)
    for scene_id, im_id in dataset.images:
        dataset.camera(scene_id, im_id)
        dataset.depth_m(scene_id, im_id)
        for instance in dataset.instances(scene_id, im_id):
            dataset.mask(instance)
    for obj_id in dataset.object_ids():
        dataset.object_model(obj_id)


def _onboard(path: Path, decomposition: DecompositionConfig | None = None) -> object:
    return load_user_object(path, units="mm", decomposition=decomposition)


@functools.lru_cache(maxsize=1)
def _segmenter() -> InstanceSegmenter:
    return InstanceSegmenter()


def _segment(path: Path) -> object:
    """A depth file through the shipped segmenter, with a LINEMOD-like camera of its size."""
    depth = load_depth(path)
    h, w = depth.shape
    camera = Camera(w, h, 572.4 * w / 640, 573.6 * h / 480, (w - 1) / 2, (h - 1) / 2)
    return _segmenter().segment(depth, camera)


def _load_segmenter(folder: Path) -> object:
    return load_segmenter(str(folder / f"{DEFAULT_SEGMENTER}.safetensors"))


READERS: dict[str, Callable[[Path], object]] = {
    "depth.npy": load_depth, "depth.png": load_depth,
    "mask.png": load_mask, "mask.npy": load_mask,
    "K.json": lambda p: parse_intrinsics(str(p)),
    "mesh.obj": lambda p: load_mesh(p, units="mm"), "mesh.ply": lambda p: load_mesh(p, units="mm"),
    "mesh.stl": lambda p: load_mesh(p, units="mm"),
    "codebook": lambda p: load_codebook(p, full_check=True),
    "bop": _read_bop, "results.csv": read_results_csv,
    "onboard.ply": _onboard, "segment.npy": _segment, "segmenter": _load_segmenter,
}
"""Reader name -> reader. :func:`run_fuzz` gives ``onboard.ply`` its decomposition limits."""


class _WorkerRecords(logging.Handler):
    """The CoACD worker runs (:class:`~ove6d.objects.collision.WorkerRun`) logged meanwhile."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.runs: list = []

    def emit(self, record: logging.LogRecord) -> None:
        if hasattr(record, "coacd_worker"):
            self.runs.append(record.coacd_worker)


# ---------------------------------------------------------------------- mutations
def _mutate_bytes(data: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    n = len(data)
    kind = str(rng.choice(["truncate", "flip", "insert", "delete", "random", "empty",
                           "duplicate", "header"]))
    at = int(rng.integers(0, max(n, 1)))
    if kind == "truncate":
        return kind, data[:at]
    if kind == "flip":
        out = bytearray(data)
        for i in rng.integers(0, max(n, 1), int(rng.integers(1, 9))):
            if n:
                out[i] ^= int(rng.integers(1, 256))
        return kind, bytes(out)
    if kind == "insert":
        return kind, data[:at] + rng.bytes(int(rng.integers(1, 64))) + data[at:]
    if kind == "delete":
        return kind, data[:at] + data[at + int(rng.integers(1, 64)):]
    if kind == "random":
        return kind, rng.bytes(int(rng.integers(1, 4096)))
    if kind == "empty":
        return kind, b""
    if kind == "duplicate":
        size = int(rng.integers(1, 256))
        return kind, data[:at] + data[at : at + size] * int(rng.integers(2, 50)) + data[at:]
    return kind, data[: min(n, 128)]


ODD_VALUES = (None, "", "nan", "1e999", [], {}, True, -1, 0, 1e308, -1e308, 2**63, "x" * 300,
              [[[[[[[[1]]]]]]]], [1, 2], {"a": 1})


def _mutate_json(data, rng: np.random.Generator):
    """A copy of ``data`` with one value replaced or one key removed, somewhere inside."""
    if isinstance(data, dict) and data:
        key = list(data)[int(rng.integers(len(data)))]
        out = dict(data)
        choice = rng.random()
        if choice < 0.2:
            del out[key]
        elif choice < 0.6:
            out[key] = ODD_VALUES[int(rng.integers(len(ODD_VALUES)))]
        else:
            out[key] = _mutate_json(data[key], rng)
        return out
    if isinstance(data, list) and data:
        out = list(data)
        i = int(rng.integers(len(out)))
        out[i] = (ODD_VALUES[int(rng.integers(len(ODD_VALUES)))] if rng.random() < 0.5
                  else _mutate_json(out[i], rng))
        return out
    return ODD_VALUES[int(rng.integers(len(ODD_VALUES)))]


def _files_of(target: Path) -> list[Path]:
    return sorted(p for p in target.rglob("*") if p.is_file()) if target.is_dir() else [target]


def _mutate(target: Path, rng: np.random.Generator) -> str:
    """Break one file of ``target`` (a file or a folder) in place; returns what was done."""
    files = _files_of(target)
    path = files[int(rng.integers(len(files)))]
    name = path.relative_to(target.parent)
    if path.suffix == ".json" and rng.random() < 0.6:
        try:
            data = json.loads(path.read_text())
        except (ValueError, UnicodeDecodeError):
            data = {}
        path.write_text(json.dumps(_mutate_json(data, rng)))
        return f"{name}: json value"
    if rng.random() < 0.05 and len(files) > 1:
        path.unlink()
        return f"{name}: deleted"
    kind, data = _mutate_bytes(path.read_bytes(), rng)
    path.write_bytes(data)
    return f"{name}: {kind}"


# ---------------------------------------------------------------------- running
def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _run_case(reader: Callable[[Path], object], path: Path, timeout_s: int, memory_mb: int,
              workers: _WorkerRecords) -> tuple[str, str]:
    """(outcome, detail) of one reader call; the CoACD workers it started count (``workers``)."""
    before = _rss_mb()
    seen = len(workers.runs)
    signal.alarm(timeout_s)
    try:
        reader(path)
        outcome, detail = "answer", ""
    except _Timeout:
        outcome, detail = "timeout", f"over {timeout_s} s"
    except MemoryError:
        outcome, detail = "memory", "MemoryError"
    except CLEAR as exc:
        outcome, detail = ("clear", str(exc)[:200]) if str(exc) else ("traceback", repr(exc))
    except Exception as exc:  # what the fuzzing looks for
        outcome, detail = "traceback", "".join(traceback.format_exception_only(exc)).strip()
    finally:
        signal.alarm(0)
    if outcome != "timeout" and _rss_mb() - before > memory_mb:
        outcome, detail = "memory", f"grew by {_rss_mb() - before:.0f} MB"
    worker_mb = max((run.peak_mb for run in workers.runs[seen:]), default=0.0)
    if outcome != "timeout" and worker_mb > memory_mb:
        outcome, detail = "memory", f"a CoACD worker peaked at {worker_mb:.0f} MB"
    return outcome, detail


def run_fuzz(config: FuzzConfig, progress: bool = True) -> dict:
    """Run ``config.cases`` cases, spread over the readers in turn; the summary."""
    def on_alarm(signum, frame):
        raise _Timeout

    limits = DecompositionConfig(time_limit_s=config.case_timeout_s / 2,
                                 memory_limit_mb=max(config.memory_mb, 64))
    readers = {**READERS, "onboard.ply": partial(_onboard, decomposition=limits)}
    previous = signal.signal(signal.SIGALRM, on_alarm)
    previous_cache = os.environ.get("OVE6D_CACHE")
    workers = _WorkerRecords()
    collision_log = logging.getLogger("ove6d.objects.collision")
    collision_level = collision_log.level
    collision_log.addHandler(workers)
    collision_log.setLevel(logging.INFO)  # the worker runs come in INFO and WARNING records
    try:
        with tempfile.TemporaryDirectory(prefix="ove6d-fuzz-") as tmp:
            os.environ["OVE6D_CACHE"] = str(Path(tmp) / "cache")  # onboarding's caches: here
            summary = _run_cases(config, readers, Path(tmp), workers, progress)
    finally:
        signal.signal(signal.SIGALRM, previous)
        collision_log.removeHandler(workers)
        collision_log.setLevel(collision_level)
        if previous_cache is None:
            os.environ.pop("OVE6D_CACHE", None)
        else:
            os.environ["OVE6D_CACHE"] = previous_cache
    return summary


def _run_cases(config: FuzzConfig, readers: dict[str, Callable[[Path], object]], tmp: Path,
               workers: _WorkerRecords, progress: bool) -> dict:
    """The cases of :func:`run_fuzz`, in ``tmp``; the summary."""
    rng = np.random.default_rng(config.seed)
    start = time.perf_counter()
    outcomes: dict[str, Counter] = {name: Counter() for name in readers}
    failures = []
    seeds = _seed_files(tmp / "seed")
    for reader_name, reader in readers.items():  # the seeds themselves must read
        outcome, detail = _run_case(reader, seeds[reader_name], config.case_timeout_s,
                                    config.memory_mb, workers)
        if outcome != "answer":
            raise RuntimeError(f"fuzz seed {reader_name} does not read: {detail}")
    names = list(readers)
    for case in tqdm(range(config.cases), desc="fuzz", unit="case", disable=not progress):
        name = names[case % len(names)]
        work = tmp / f"case-{case}"
        work.mkdir()
        target = work / seeds[name].name
        copy = shutil.copytree if seeds[name].is_dir() else shutil.copyfile
        copy(seeds[name], target)
        what = _mutate(target, rng)
        outcome, detail = _run_case(readers[name], target, config.case_timeout_s,
                                    config.memory_mb, workers)
        outcomes[name][outcome] += 1
        if outcome in FAILURES:
            failures.append({"case": case, "reader": name, "mutation": what,
                             "outcome": outcome, "detail": detail})
        shutil.rmtree(work)
    totals = sum(outcomes.values(), Counter())
    return {"config": asdict(config), "cases": config.cases,
            "outcomes": {k: dict(v) for k, v in outcomes.items()}, "totals": dict(totals),
            "coacd_workers": dict(Counter(run.outcome for run in workers.runs)),
            "coacd_worker_peak_mb": max((run.peak_mb for run in workers.runs), default=0.0),
            "failures": failures, "seconds": time.perf_counter() - start}


def format_summary(summary: dict) -> str:
    """The terminal table: outcomes per reader."""
    columns = ("answer", "clear", *FAILURES)
    lines = ["| reader | " + " | ".join(columns) + " |", "| --- |" + " ---: |" * len(columns)]
    for name, counts in [*summary["outcomes"].items(), ("all", summary["totals"])]:
        lines.append(f"| {name} | " + " | ".join(str(counts.get(c, 0)) for c in columns) + " |")
    workers = summary["coacd_workers"]
    lines.append(f"CoACD workers: {sum(workers.values())} ("
                 + ", ".join(f"{n} {outcome}" for outcome, n in sorted(workers.items()))
                 + f"), peak {summary['coacd_worker_peak_mb']:.0f} MB")
    lines += [f"- case {f['case']} {f['reader']} ({f['mutation']}): {f['outcome']}: "
              f"{f['detail']}" for f in summary["failures"][:20]]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ove6d.apps.fuzz", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_arguments(parser, FuzzConfig)
    config = config_from_args(FuzzConfig, parser.parse_args(argv))
    summary = run_fuzz(config)
    print(format_summary(summary))
    print(f"{summary['cases']} cases in {summary['seconds']:.0f} s, "
          f"{len(summary['failures'])} failures")
    if config.out_file:
        write_atomically(config.out_file, lambda tmp: Path(tmp).write_text(
            json.dumps(summary, indent=2)))
    return 1 if summary["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
