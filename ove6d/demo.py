"""The main job on embedded defaults: procedural test objects (never trained on) arranged on a
table, rendered by MuJoCo through the LINEMOD camera; codebooks built (or reused) with the
shipped weights; every visible object's pose estimated from the depth image and its mask;
errors against ground truth tabulated; an overlay of estimated and true 3D boxes written.

(Physical clutter replaces the arrangement once ``envs`` scenes land.)
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
import trimesh
from tqdm import tqdm

from ove6d.camera import Camera
from ove6d.codebook import CodebookDatabase
from ove6d.estimator import EstimatorConfig, PoseEstimate, PoseEstimator
from ove6d.metrics import add_or_adds_error, rotation_error, translation_error
from ove6d.pretrained import DEFAULT_WEIGHTS, load_network, weights_path
from ove6d.render import MeshRenderer
from ove6d.transforms import axis_angle_matrix, look_at_rotation
from ove6d.visualize import colorize_depth, colorize_labels, draw_outline, montage


@dataclass(frozen=True)
class DemoConfig:
    out_dir: str = field(default="outputs/demo", metadata={"help": "output folder"})
    db_dir: str = field(default="outputs/codebooks", metadata={
        "help": "codebook database (built on first use, reused after)"})
    weights: str = field(default=DEFAULT_WEIGHTS, metadata={"help": "shipped name or .safetensors"})
    views: int = field(default=4000, metadata={"help": "codebook viewpoints N"})
    icp: str = field(default="after", metadata={"help": "ICP: off, before or after selection"})
    seed: int = field(default=0, metadata={"help": "seed of the arrangement"})
    num_objects: int = field(default=6, metadata={"help": "objects on the table"})
    split: str = field(default="test", metadata={"help": "object split: test or heldout"})
    distance_m: float = field(default=1.0, metadata={"help": "camera distance to table centre"})
    elevation_deg: float = field(default=55.0, metadata={"help": "camera elevation"})


def arrange_on_table(footprints_m: list[float], heights_m: list[float], rng: np.random.Generator,
                     table_half_m: float = 0.3) -> list[tuple[np.ndarray, np.ndarray]]:
    """Upright, non-overlapping placements on the plane z = 0: ``(R_obj2world, t_obj2world_m)``
    per object, random yaw, discs of radius ``footprints_m`` kept apart (rejection sampling)."""
    placed: list[tuple[np.ndarray, float]] = []
    poses = []
    for radius, height in zip(footprints_m, heights_m):
        for _ in range(2000):
            xy = rng.uniform(-table_half_m, table_half_m, size=2)
            if all(np.linalg.norm(xy - c) >= radius + r + 0.005 for c, r in placed):
                break
        else:
            raise ValueError("arrange_on_table: objects do not fit on the table; use fewer")
        placed.append((xy, radius))
        R = axis_angle_matrix(np.array([0.0, 0.0, 1.0]), rng.uniform(0, 2 * np.pi))
        poses.append((R, np.array([xy[0], xy[1], height / 2])))
    return poses


def run_demo(config: DemoConfig) -> dict:
    """Render one arrangement, estimate every object's pose, write ``overlay.png`` (estimated
    outlines magenta, true ones green), ``montage.png`` and ``results.json``; return the
    summary."""
    from envs.objects.library import make_object, split_keys

    start = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    keys = split_keys(config.split, per_family=3)
    chosen = [keys[i] for i in rng.choice(len(keys), size=config.num_objects, replace=False)]
    objects = [make_object(family, seed) for family, seed in chosen]
    camera, R, t, meshes = table_scene(objects, rng, config.distance_m, config.elevation_deg)
    renderer = MeshRenderer(meshes, camera.width, camera.height)
    frame = renderer.render(camera, R, t)
    labels = np.where(frame.labels == len(objects) + 1, 0, frame.labels)  # table: not an object

    network = load_network(weights_path(config.weights))
    database = CodebookDatabase(config.db_dir)
    for obj in tqdm(objects, desc="codebooks", unit="object"):
        database.ensure(network, obj, config.views, progress=True)
    estimator_config = EstimatorConfig(views=config.views, icp=config.icp)
    with PoseEstimator(network, database, estimator_config) as estimator:
        targets = [(o.name, labels == i + 1) for i, o in enumerate(objects)]
        estimator.prepare([o.name for o in objects])
        results = estimator.estimate(frame.depth_m, camera, targets)

    rows = [_score(obj, result, R[i], t[i], int((labels == i + 1).sum()))
            for i, (obj, result) in enumerate(zip(objects, results))]
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    overlay = colorize_depth(frame.depth_m)
    for i, result in enumerate(results):  # unoccluded silhouettes: true, then estimated
        draw_outline(overlay, renderer.render(camera, R[i : i + 1], t[i : i + 1], [i]).mask(i),
                     (80, 220, 80))
        if result.ok:
            estimated = renderer.render(camera, result.R_obj2cam[None], result.t_obj2cam_m[None],
                                        [i])
            draw_outline(overlay, estimated.mask(i), (255, 0, 255), thickness=1)
    renderer.close()
    cv2.imwrite(str(out / "overlay.png"), overlay)
    cv2.imwrite(str(out / "montage.png"), montage(
        [overlay, colorize_labels(labels, len(objects))],
        ["estimated (magenta) vs true (green) outlines", "instance masks"]))
    summary = {"config": asdict(config), "estimator": asdict(estimator_config),
               "camera_K": camera.K.tolist(), "weights": network.weights_id, "objects": rows,
               "seconds": time.perf_counter() - start}
    (out / "results.json").write_text(json.dumps(summary, indent=2))
    return summary


def table_scene(objects: list, rng: np.random.Generator, distance_m: float = 1.0,
                elevation_deg: float = 55.0
                ) -> tuple[Camera, np.ndarray, np.ndarray, list[trimesh.Trimesh]]:
    """Objects upright on a table seen by the LINEMOD camera from a random azimuth: the camera,
    GT poses R (M+1, 3, 3), t (M+1, 3) in the camera frame and the meshes (the table last)."""
    poses = arrange_on_table([0.5 * float(np.linalg.norm(o.extents_m[:2])) for o in objects],
                             [float(o.extents_m[2]) for o in objects], rng)
    table = trimesh.creation.box(extents=[0.8, 0.8, 0.02])
    table.apply_translation([0.0, 0.0, -0.01])
    camera = Camera.linemod()
    elevation = np.deg2rad(elevation_deg)
    azimuth = rng.uniform(0, 2 * np.pi)
    eye = distance_m * np.array([np.cos(elevation) * np.cos(azimuth),
                                        np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    R_cam2world = look_at_rotation(eye, np.zeros(3), up=np.array([0.0, 0.0, 1.0]))
    R_world2cam, t_world2cam = R_cam2world.T, -R_cam2world.T @ eye
    all_poses = [*poses, (np.eye(3), np.zeros(3))]
    R = np.stack([R_world2cam @ Rw for Rw, _ in all_poses])
    t = np.stack([R_world2cam @ tw + t_world2cam for _, tw in all_poses])
    return camera, R, t, [o.mesh for o in objects] + [table]


def _score(obj, result: PoseEstimate, R_gt: np.ndarray, t_gt: np.ndarray, visible_px: int
           ) -> dict:
    """One table row: errors of the cascade (before ICP) and of the returned pose."""
    row = {**obj.metadata(), "visible_px": visible_px, "status": result.status,
           "score": result.score, "timings_ms": result.timings_ms,
           "R_obj2cam_gt": R_gt.tolist(), "t_obj2cam_m_gt": t_gt.tolist()}
    if not result.ok:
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
