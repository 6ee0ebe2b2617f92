"""``run_bench``: every method on the very same frames, scored, written."""

from __future__ import annotations

import functools
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from envs.masks import MASK_LEVELS, mask_degradation
from ove6d.apps.clutter_bench.config import BenchConfig
from ove6d.apps.clutter_bench.frames import Frame, bop_frames, object_pool, sim_frames
from ove6d.apps.clutter_bench.methods import Peers, make_estimators, run_method
from ove6d.apps.clutter_bench.predicted import (
    PredictedMasks,
    charge_identification,
    identity_summary,
)
from ove6d.apps.clutter_bench.report import write_outputs, write_rows_csv
from ove6d.apps.clutter_bench.scoring import aggregate, score_target
from ove6d.bop import BopDataset, results_csv_name, write_results_csv
from ove6d.camera import Camera
from ove6d.codebook_db import CodebookDatabase, store_codebooks
from ove6d.mesh import ObjectModel
from ove6d.parallel import parallel_map, work_parts
from ove6d.pretrained import shared_network
from ove6d.render import MeshRenderer
from ove6d.visualize import pose_overlay


@dataclass(frozen=True)
class _Source:
    """Where the frames come from: the object pool, its integer ids, the image size, the
    number of frames and, for a BOP dataset, the dataset and its images."""

    pool: list[ObjectModel]
    ids: dict[str, int]
    size: tuple[int, int]
    count: int
    dataset: BopDataset | None = None
    images: list[tuple[int, int]] | None = None

    def frames(self, config: BenchConfig, part: range) -> Iterator[Frame]:
        if self.dataset is None:
            return sim_frames(config, self.pool, self.ids, part)
        obj_ids = dict(zip(self.ids.values(), self.pool))
        return bop_frames(self.dataset, [self.images[i] for i in part], config, obj_ids)


def run_bench(config: BenchConfig) -> dict:
    """Run the benchmark; write the outputs (only once it has finished); return
    ``results.json``'s contents. With Ray (``config.parallel``) the codebooks are built and
    the frames scored in parallel tasks; the results are the serial ones."""
    config = config.resolved()
    if not (config.predicted_masks or (config.bop_root and config.masks not in MASK_LEVELS)):
        mask_degradation(config.masks)  # fail early on bad names
    start = time.perf_counter()
    source = _source(config)
    network = shared_network(config.weights, config.device)
    store_codebooks(config.weights, config.db_dir, source.pool, config.views, config.parallel,
                    device=config.device)
    parts = work_parts(source.count, config.parallel)
    scored = parallel_map(_score_part, [(config, part) for part in parts], config.parallel,
                          desc="bench parts", unit="part")
    rows = [r for s in scored for r in s.rows]
    results = {"config": asdict(config), "weights": network.weights_id,
               "dataset": source.dataset.name if source.dataset else "simulated clutter",
               "object_ids": source.ids,
               "targets": len(rows) // len(config.methods),
               "seconds": time.perf_counter() - start,
               "methods": {m: {**aggregate([r for r in rows if r["method"] == m]),
                               **_stage_summaries([t for s in scored for t in s.stages[m]])}
                           for m in config.methods}}
    if config.predicted_masks:
        segment_ms = np.array([t for s in scored for t in s.segment_ms])
        results["masks"] = {"source": "predicted", "identity": config.identity,
                            "segmenter": config.segmenter,
                            "identity_rows": identity_summary([r for s in scored
                                                               for r in s.identity]),
                            "segment_ms": {"median": float(np.median(segment_ms)),
                                           "mean": float(segment_ms.mean()),
                                           "p90": float(np.percentile(segment_ms, 90))}}
    out = Path(config.out_dir)
    write_outputs(out, rows, results)
    if config.predicted_masks:  # which instances each target was given, and were they right
        write_rows_csv(out / "identity.csv", [
            {**r, "instances": "+".join(map(str, r["instances"]))}
            for s in scored for r in s.identity])
    overlays = [image for s in scored for image in s.overlays][: config.overlays]
    for n, image in enumerate(overlays):
        cv2.imwrite(str(out / f"overlay_{n}.png"), image)
    if source.dataset:
        split = config.bop_split.split("_")[0]  # test_primesense
        for method in config.methods:
            name = results_csv_name(method.replace("+", "-"), source.dataset.name, split)
            write_results_csv(out / name, [e for s in scored for e in s.estimates[method]])
    return results


@dataclass(frozen=True)
class _Scored:
    """One part's scored targets, BOP estimates and stage timings per method, overlays."""

    rows: list[dict]
    estimates: dict[str, list[dict]]
    stages: dict[str, list[dict]]
    overlays: list[np.ndarray]
    identity: list[dict] = field(default_factory=list)
    segment_ms: list[float] = field(default_factory=list)


def _score_part(work: tuple[BenchConfig, range]) -> _Scored:
    """Every method on the frames ``part`` (a Ray task, or the whole run in this process)."""
    config, part = work
    source = _source(config)
    network = shared_network(config.weights, config.device)
    estimators = make_estimators(config, network, CodebookDatabase(config.db_dir))
    for estimator in estimators.values():  # one-time set-up (Open3D, renderer) not timed
        estimator.prepare([o.name for o in source.pool])
    peers = Peers(source.pool, config.estimator, config.methods)
    by_name = {o.name: o for o in source.pool}
    index = {o.name: i for i, o in enumerate(source.pool)}
    scored = _Scored([], {m: [] for m in config.methods}, {m: [] for m in config.methods}, [])
    predicted = PredictedMasks(config) if config.predicted_masks else None
    try:
        with MeshRenderer([o.mesh for o in source.pool], *source.size) as renderer:
            for f in tqdm(source.frames(config, part), total=len(part), desc="bench",
                          unit="image"):
                gt_depth = [renderer.render(f.camera, t.R_gt[None], t.t_gt[None],
                                            [index[t.name]]).depth_m for t in f.targets]
                found: dict[str, list] = {}
                if predicted is not None:
                    f, found, identity_rows = predicted.apply(f, estimators)
                    scored.identity.extend(identity_rows)
                poses = {m: found[m] if m in found else run_method(m, f, estimators, peers)
                         for m in config.methods}
                charge_identification(poses, found)
                for method, results in poses.items():
                    time_s = sum(r.timings_ms["total"] for r in results) / 1000
                    scored.estimates[method].extend(
                        {"scene_id": f.scene_id, "im_id": f.im_id, "obj_id": t.obj_id,
                         "score": r.score, "R": r.R_obj2cam, "t_m": r.t_obj2cam_m,
                         "time_s": time_s}
                        for t, r in zip(f.targets, results) if r.has_pose)
                    scored.stages[method].extend(r.timings_ms for r in results)
                    scored.rows.extend(
                        score_target(f, t, by_name[t.name], method, r, renderer,
                                     index[t.name], gt_depth[j])
                        for j, (t, r) in enumerate(zip(f.targets, results)))
                if len(scored.overlays) < config.overlays:
                    shown = poses.get("ove6d+icp", poses[config.methods[0]])
                    scored.overlays.append(pose_overlay(f.depth_m, f.camera, renderer, [
                        (index[t.name], t.R_gt, t.t_gt, r.R_obj2cam, r.t_obj2cam_m)
                        for t, r in zip(f.targets, shown)]))
    finally:
        for estimator in estimators.values():
            estimator.close()
    if predicted is not None:
        scored.segment_ms.extend(predicted.segment_ms)
    return scored


@functools.lru_cache(maxsize=2)
def _source(config: BenchConfig) -> _Source:
    """The run's objects and frames (cached: the serial run asks twice)."""
    if not config.bop_root:
        pool = object_pool(config)
        camera = Camera.linemod()
        return _Source(pool, {o.name: i + 1 for i, o in enumerate(pool)},
                       (camera.width, camera.height), config.scenes)
    dataset = BopDataset(config.bop_root, config.bop_split, config.targets or None,
                         "mask_visib" if config.masks in MASK_LEVELS or config.predicted_masks
                         else config.masks,
                         config.bop_models, config.bop_camera)
    images = dataset.images[: config.images or None]
    obj_ids = sorted({i.obj_id for im in images for i in dataset.instances(*im)})
    pool = [dataset.object_model(i) for i in obj_ids]
    size = (int(dataset.camera_info["width"]), int(dataset.camera_info["height"]))
    return _Source(pool, dict(zip((o.name for o in pool), obj_ids)), size, len(images),
                   dataset, images)


def _stage_summaries(timings: list[dict]) -> dict[str, dict[str, float]]:
    """``stage_ms_median`` and ``stage_ms_mean``: per stage over the targets (0 where a
    target's cascade did not reach the stage), so the means show where the mean time goes."""
    stages = sorted({k for t in timings for k in t})
    ms = {k: np.array([t.get(k, 0.0) for t in timings]) for k in stages}
    return {"stage_ms_median": {k: float(np.median(v)) for k, v in ms.items()},
            "stage_ms_mean": {k: float(v.mean()) for k, v in ms.items()}}
