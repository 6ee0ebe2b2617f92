"""The main job on embedded defaults: procedural test objects (never trained on) dropped into
dense physical clutter on a MuJoCo table (they lean on, stack on and hide each other), seen by
the LINEMOD camera; codebooks built (or reused)
with the shipped weights; every visible object's pose estimated from the depth image and its
visible mask (``--masks predicted``: the segmenter's instance that OVE6D's verification picks);
errors against simulator ground truth tabulated; an overlay of estimated and true outlines
written.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from tqdm import tqdm

from envs.scene import ClutterLevel, ClutterScene, clutter_config
from ove6d.cache import resolve_codebook_dir
from ove6d.camera import Camera
from ove6d.codebook_db import CodebookDatabase
from ove6d.config import check_fields
from ove6d.devices import DeviceName, resolve_device
from ove6d.estimator import EstimatorConfig, PoseEstimate, PoseEstimator
from ove6d.identification import identify
from ove6d.metrics import add_or_adds_error, rotation_error, translation_error
from ove6d.objects.library import make_object, split_keys
from ove6d.pretrained import DEFAULT_WEIGHTS, load_network, weights_path
from ove6d.render import MeshRenderer
from ove6d.segmentation.segmenter import DEFAULT_SEGMENTER, InstanceSegmenter
from ove6d.visualize import colorize_labels, montage, pose_overlay


@dataclass(frozen=True)
class DemoConfig:
    out_dir: str = field(default="outputs/demo", metadata={"help": "output folder"})
    db_dir: str = field(default="", metadata={
        "help": "codebook database (default: the user cache, one folder per N)"})
    weights: str = field(default=DEFAULT_WEIGHTS, metadata={"help": "shipped name or .safetensors"})
    views: int = field(default=4000, metadata={"help": "codebook viewpoints N"})
    device: DeviceName = field(default="cpu", metadata={
        "help": "where the network runs (codebooks, estimates): cpu, cuda, or auto (cuda when "
                "torch sees a GPU)"})
    seed: int = field(default=0, metadata={"help": "seed of the arrangement"})
    clutter: ClutterLevel = field(default="dense", metadata={
        "help": "clutter preset: how the objects are dropped and seen"})
    objects_max: int = field(default=12, metadata={"help": "objects on the table"})
    objects: Literal["test", "heldout"] = field(default="test", metadata={
        "help": "object split"})
    min_visible: float = field(default=0.1, metadata={
        "help": "estimate objects at least this visible (BOP's visib_fract)"})
    masks: Literal["gt", "predicted"] = field(default="gt", metadata={
        "help": "the simulator's visible masks, or the segmenter's instances with each "
                "object's found by OVE6D's verification (ove6d.identification)"})
    segmenter: str = field(default=DEFAULT_SEGMENTER, metadata={
        "help": "with --masks predicted: segmenter weights, shipped name or file"})
    estimator: EstimatorConfig = field(default_factory=lambda: EstimatorConfig(icp="after"))
    """The cascade's settings (ICP after selection by default)."""

    def __post_init__(self) -> None:
        check_fields(self)
        for name in ("views", "objects_max"):
            if getattr(self, name) < 1:
                raise ValueError(f"DemoConfig.{name} must be >= 1, got {getattr(self, name)}")


def run_demo(config: DemoConfig) -> dict:
    """Drop objects into clutter, estimate every visible object's pose, write ``overlay.png``
    (estimated outlines magenta, true ones green), ``montage.png`` and ``results.json``; return
    the summary."""

    start = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    keys = split_keys(config.objects, per_family=3)
    chosen = [keys[i] for i in rng.choice(len(keys), size=config.objects_max, replace=False)]
    objects = [make_object(family, seed) for family, seed in chosen]
    scene = ClutterScene(objects, clutter_config(config.clutter, config.objects_max,
                                                 config.objects_max), Camera.linemod())
    settle_steps = scene.reset(rng)
    frame = scene.render()
    scene.close()
    objects, camera = scene.objects, frame.camera  # scene order

    network = load_network(weights_path(config.weights)).to(resolve_device(config.device))
    database = CodebookDatabase(resolve_codebook_dir(config.db_dir, config.views))
    for obj in tqdm(objects, desc="codebooks", unit="object"):
        database.ensure(network, obj, config.views, progress=True)
    targets = [k for k in range(len(objects)) if frame.visible_fraction[k] >= config.min_visible]
    predicted = None
    with PoseEstimator(network, database, config.estimator) as estimator:
        estimator.prepare([objects[k].name for k in targets])
        if config.masks == "predicted":
            predicted = InstanceSegmenter(config.segmenter).segment(frame.depth_m, camera)
            found = identify(estimator, frame.depth_m, camera, predicted.labels,
                             [objects[k].name for k in targets])
            results = [a.estimate for a in found]
        else:
            results = estimator.estimate(frame.depth_m, camera, [(objects[k].name,
                                                                  frame.mask_visible(k))
                                                                 for k in targets])
    estimated = dict(zip(targets, results))
    with MeshRenderer([o.mesh for o in objects], camera.width, camera.height) as renderer:
        overlay = pose_overlay(frame.depth_m, camera, renderer, [
            (k, frame.R_obj2cam[k], frame.t_obj2cam_m[k], r.R_obj2cam, r.t_obj2cam_m)
            for k, r in estimated.items()])

    rows = [_score(objects[k], estimated.get(k), frame, k) for k in range(len(objects))]
    if predicted is not None:
        for k, answer in zip(targets, found):
            mask = answer.mask(predicted.labels)
            rows[k].update(instances=list(answer.instances), instance_correct=bool(
                mask.any() and np.bincount(frame.labels[mask], minlength=k + 2).argmax()
                == k + 1))
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out / "overlay.png"), overlay)
    panels = [overlay, colorize_labels(frame.labels, len(objects))]
    titles = ["estimated (magenta) vs true (green) outlines", "visible instance masks"]
    if predicted is not None:
        panels.append(colorize_labels(predicted.labels, predicted.count))
        titles.append(f"predicted instances ({predicted.count}), what the estimator used")
    cv2.imwrite(str(out / "montage.png"), montage(panels, titles))
    summary = {"config": asdict(config), "estimator": asdict(config.estimator),
               "camera_K": camera.K.tolist(), "weights": network.weights_id,
               "settle_steps": settle_steps, "objects": rows,
               "seconds": time.perf_counter() - start}
    (out / "results.json").write_text(json.dumps(summary, indent=2))
    return summary


def _score(obj, result: PoseEstimate | None, frame, k: int) -> dict:
    """One table row: errors of the cascade (before ICP) and of the returned pose."""
    R_gt, t_gt = frame.R_obj2cam[k], frame.t_obj2cam_m[k]
    row = {**obj.metadata(), "visible_fraction": float(frame.visible_fraction[k]),
           "status": "not visible" if result is None else result.status,
           "R_obj2cam_gt": R_gt.tolist(), "t_obj2cam_m_gt": t_gt.tolist()}
    if result is None:
        return row
    row.update(score=result.score, timings_ms=result.timings_ms)
    if not result.has_pose:
        return row
    points = obj.mesh.vertices
    cascade = result.hypotheses[0]
    row.update({
        "R_obj2cam": result.R_obj2cam.tolist(), "t_obj2cam_m": result.t_obj2cam_m.tolist(),
        "add_cascade_m": add_or_adds_error(cascade.R_obj2cam, cascade.t_obj2cam_m, R_gt, t_gt,
                                           points, obj.symmetry),
        "add_m": add_or_adds_error(result.R_obj2cam, result.t_obj2cam_m, R_gt, t_gt, points,
                                   obj.symmetry),
        "rotation_error_deg": float(np.rad2deg(rotation_error(result.R_obj2cam, R_gt,
                                                              obj.symmetry))),
        "translation_error_m": translation_error(result.t_obj2cam_m, t_gt)})
    return row
