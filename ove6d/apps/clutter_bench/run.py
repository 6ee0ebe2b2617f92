"""``run_bench``: every method on the very same frames, scored, written."""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from envs.masks import MASK_LEVELS, mask_degradation
from ove6d.apps.clutter_bench.config import BenchConfig
from ove6d.apps.clutter_bench.frames import bop_frames, object_pool, sim_frames
from ove6d.apps.clutter_bench.methods import Peers, make_estimators, run_method
from ove6d.apps.clutter_bench.report import write_outputs
from ove6d.apps.clutter_bench.scoring import aggregate, score_target
from ove6d.bop import BopDataset, results_csv_name, write_results_csv
from ove6d.camera import Camera
from ove6d.codebook_db import CodebookDatabase
from ove6d.pretrained import load_network, weights_path
from ove6d.render import MeshRenderer
from ove6d.visualize import pose_overlay


def run_bench(config: BenchConfig) -> dict:
    """Run the benchmark; write the outputs (only once it has finished); return
    ``results.json``'s contents."""
    config = config.resolved()
    if not (config.bop_root and config.masks not in MASK_LEVELS):
        mask_degradation(config.masks)  # fail early on bad names
    start = time.perf_counter()
    dataset, csv_names = None, {}
    if config.bop_root:
        dataset = BopDataset(config.bop_root, config.bop_split, config.targets or None,
                             "mask_visib" if config.masks in MASK_LEVELS else config.masks,
                             config.bop_models, config.bop_camera)
        csv_names = {m: results_csv_name(m.replace("+", "-"), dataset.name,
                                         config.bop_split.split("_")[0])  # test_primesense
                     for m in config.methods}
        images = dataset.images[: config.images or None]
        obj_ids = sorted({i.obj_id for im in images for i in dataset.instances(*im)})
        pool = [dataset.object_model(i) for i in obj_ids]
        ids = dict(zip((o.name for o in pool), obj_ids))
        size = (int(dataset.camera_info["width"]), int(dataset.camera_info["height"]))
        frames = bop_frames(dataset, images, config, dict(zip(obj_ids, pool)))
        count = len(images)
    else:
        pool = object_pool(config)
        ids = {o.name: i + 1 for i, o in enumerate(pool)}
        size = (Camera.linemod().width, Camera.linemod().height)
        frames = sim_frames(config, pool, ids)
        count = config.scenes
    network = load_network(weights_path(config.weights))
    database = CodebookDatabase(config.db_dir)
    for obj in tqdm(pool, desc="codebooks", unit="object"):
        database.ensure(network, obj, config.views, progress=True)
    estimators = make_estimators(config, network, database)
    peers = Peers(pool, config.estimator)
    by_name = {o.name: o for o in pool}
    index = {o.name: i for i, o in enumerate(pool)}
    rows: list[dict] = []
    stages: dict[str, list[dict]] = {m: [] for m in config.methods}
    estimates: dict[str, list[dict]] = {m: [] for m in config.methods}
    overlays: list[np.ndarray] = []
    with MeshRenderer([o.mesh for o in pool], *size) as renderer:
        for f in tqdm(frames, total=count, desc="bench", unit="image"):
            gt_depth = [renderer.render(f.camera, t.R_gt[None], t.t_gt[None],
                                        [index[t.name]]).depth_m for t in f.targets]
            poses = {m: run_method(m, f, estimators, peers) for m in config.methods}
            for method, results in poses.items():
                time_s = sum(r.timings_ms["total"] for r in results) / 1000
                estimates[method] += [{"scene_id": f.scene_id, "im_id": f.im_id,
                                       "obj_id": t.obj_id, "score": r.score, "R": r.R_obj2cam,
                                       "t_m": r.t_obj2cam_m, "time_s": time_s}
                                      for t, r in zip(f.targets, results) if r.has_pose]
                stages[method] += [r.timings_ms for r in results]
                rows += [score_target(f, t, by_name[t.name], method, r, renderer,
                                      index[t.name], gt_depth[j])
                         for j, (t, r) in enumerate(zip(f.targets, results))]
            if len(overlays) < config.overlays:
                shown = poses.get("ove6d+icp", poses[config.methods[0]])
                overlays.append(pose_overlay(f.depth_m, f.camera, renderer, [
                    (index[t.name], t.R_gt, t.t_gt, r.R_obj2cam, r.t_obj2cam_m)
                    for t, r in zip(f.targets, shown)]))
    for estimator in estimators.values():
        estimator.close()
    results = {"config": asdict(config), "weights": network.weights_id,
               "dataset": dataset.name if dataset else "simulated clutter",
               "object_ids": ids,
               "targets": len(rows) // len(config.methods),
               "seconds": time.perf_counter() - start,
               "methods": {m: {**aggregate([r for r in rows if r["method"] == m]),
                               "stage_ms_median": _stage_medians(stages[m])}
                           for m in config.methods}}
    out = Path(config.out_dir)
    write_outputs(out, rows, results)
    for n, image in enumerate(overlays):
        cv2.imwrite(str(out / f"overlay_{n}.png"), image)
    if dataset:
        for method, rows_m in estimates.items():
            write_results_csv(out / csv_names[method], rows_m)
    return results


def _stage_medians(timings: list[dict]) -> dict[str, float]:
    return {k: float(np.median([t.get(k, 0.0) for t in timings]))
            for k in sorted({k for t in timings for k in t})}
