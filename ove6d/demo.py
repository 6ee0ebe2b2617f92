"""The main job on embedded defaults: procedural test objects arranged on a table, rendered by
MuJoCo through the LINEMOD camera, written as a depth / instance-mask montage.

(The pose-estimation demo grows from this once the estimator lands.)
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
import trimesh

from ove6d.camera import Camera
from ove6d.render import MeshRenderer
from ove6d.transforms import axis_angle_matrix, look_at_rotation
from ove6d.visualize import colorize_depth, colorize_labels, montage


@dataclass(frozen=True)
class DemoConfig:
    out_dir: str = field(default="outputs/demo", metadata={"help": "output folder"})
    seed: int = field(default=0, metadata={"help": "seed of the arrangement"})
    num_objects: int = field(default=8, metadata={"help": "objects on the table"})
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
    """Render one arrangement, write ``montage.png`` and ``scene.json``; return the summary."""
    from envs.objects.library import make_object, split_keys

    start = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    keys = split_keys(config.split, per_family=3)
    chosen = [keys[i] for i in rng.choice(len(keys), size=config.num_objects, replace=False)]
    objects = [make_object(family, seed) for family, seed in chosen]
    poses = arrange_on_table([0.5 * float(np.linalg.norm(o.extents_m[:2])) for o in objects],
                             [float(o.extents_m[2]) for o in objects], rng)
    table = trimesh.creation.box(extents=[0.8, 0.8, 0.02])
    table.apply_translation([0.0, 0.0, -0.01])
    camera = Camera.linemod()
    elevation = np.deg2rad(config.elevation_deg)
    azimuth = rng.uniform(0, 2 * np.pi)
    eye = config.distance_m * np.array([np.cos(elevation) * np.cos(azimuth),
                                        np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    R_cam2world = look_at_rotation(eye, np.zeros(3), up=np.array([0.0, 0.0, 1.0]))
    R_world2cam, t_world2cam = R_cam2world.T, -R_cam2world.T @ eye
    all_poses = [*poses, (np.eye(3), np.zeros(3))]
    R = np.stack([R_world2cam @ Rw for Rw, _ in all_poses])
    t = np.stack([R_world2cam @ tw + t_world2cam for _, tw in all_poses])
    with MeshRenderer([o.mesh for o in objects] + [table], camera.width, camera.height) as renderer:
        frame = renderer.render(camera, R, t)
    labels = np.where(frame.labels == len(objects) + 1, 0, frame.labels)  # table: not an object
    image = montage([colorize_depth(frame.depth_m), colorize_labels(labels, len(objects))],
                    ["depth (m)", "instance masks"])
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out / "montage.png"), image)
    summary = {
        "config": asdict(config), "camera_K": camera.K.tolist(),
        "objects": [{**o.metadata(), "visible_px": int((labels == i + 1).sum()),
                     "R_obj2cam": R[i].tolist(), "t_obj2cam_m": t[i].tolist()}
                    for i, o in enumerate(objects)],
        "seconds": time.perf_counter() - start,
    }
    (out / "scene.json").write_text(json.dumps(summary, indent=2))
    return summary
