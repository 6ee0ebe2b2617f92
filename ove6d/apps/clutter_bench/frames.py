"""The benchmark's frames: seeded simulated clutter scenes or a BOP dataset's images, each
with its targets (ground-truth pose, the mask the methods see, visible fraction).

Convention: poses object-to-camera in metres, OpenCV axes; depth z-depth in metres.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from envs.masks import MASK_LEVELS, degrade_mask
from envs.scene import ClutterScene, SceneFrame
from envs.sensor import apply_depth_noise
from ove6d.apps.clutter_bench.config import BenchConfig
from ove6d.bop import BopDataset
from ove6d.camera import Camera
from ove6d.mesh import ObjectModel, mesh_files
from ove6d.objects.library import SPLITS, load_user_object, make_object, split_keys


@dataclass(frozen=True)
class Target:
    """One object to estimate in one frame.

    Attributes:
        name: object (codebook) id. obj_id: its integer id in results files.
        mask: (H, W) bool, the mask the methods see (GT visible mask, maybe degraded).
        R_gt: (3, 3), t_gt: (3,) the true pose. visible: BOP's visible fraction.
    """

    name: str
    obj_id: int
    mask: np.ndarray
    R_gt: np.ndarray
    t_gt: np.ndarray
    visible: float


@dataclass(frozen=True)
class Frame:
    """One image: depth (H, W) as the methods see it, the camera and the targets."""

    scene_id: int
    im_id: int
    depth_m: np.ndarray
    camera: Camera
    targets: list[Target]


def object_pool(config: BenchConfig) -> list[ObjectModel]:
    """The procedural split's objects, or every mesh file of a folder."""
    if config.objects in SPLITS:
        return [make_object(f, s) for f, s in split_keys(config.objects, config.pool_per_family())]
    if not Path(config.objects).is_dir():
        raise ValueError(f"--objects must be a split {SPLITS} or a folder, got {config.objects!r}")
    files = mesh_files(config.objects)
    # Collision pieces (CoACD, up to 30 s a mesh) and symmetries are cached by mesh hash.
    return [load_user_object(p, units=config.units)
            for p in tqdm(files, desc="user meshes", unit="mesh", leave=False)]


def sim_scene_frames(config: BenchConfig, pool: list, scenes: range | None = None
                     ) -> Iterator[tuple[int, list, SceneFrame, np.ndarray, np.random.Generator]]:
    """Seeded clutter scenes (scene ``s`` from ``default_rng([seed, s])``), one image each,
    for ``s`` in ``scenes`` (default: all ``config.scenes``): ``(s, objects, frame, depth_m,
    rng)`` with the scene's objects (``frame``'s object k is ``objects[k]``), the frame's true
    depth, labels and visible fractions, the depth with the configured sensor noise, and the
    scene's generator as the noise left it."""
    camera = Camera.linemod()
    scene = ClutterScene(pool, config.scene_config(len(pool)), camera)
    try:
        for s in range(config.scenes) if scenes is None else scenes:
            rng = np.random.default_rng([config.seed, s])
            scene.reset(rng)
            frame = scene.render()
            depth = apply_depth_noise(frame.depth_m, camera, config.depth_noise, rng)
            yield s, scene.objects, frame, depth, rng
    finally:
        scene.close()


def sim_frames(config: BenchConfig, pool: list, ids: dict[str, int],
               scenes: range | None = None) -> Iterator[Frame]:
    """The frames of :func:`sim_scene_frames`; every object at least ``min_visible`` visible
    is a target, its mask the true visible one degraded as configured (true with
    ``--masks predicted``: the bench replaces it, see :mod:`.predicted`)."""
    level = "gt" if config.predicted_masks else config.masks
    for s, objects, frame, depth, rng in sim_scene_frames(config, pool, scenes):
        keep = [k for k in range(len(objects)) if frame.visible_fraction[k] >= config.min_visible]
        yield Frame(s, 0, depth, frame.camera, [
            Target(objects[k].name, ids[objects[k].name],
                   degrade_mask(frame.mask_visible(k), level, rng),
                   frame.R_obj2cam[k], frame.t_obj2cam_m[k], float(frame.visible_fraction[k]))
            for k in keep])


def bop_frames(dataset: BopDataset, images: list[tuple[int, int]], config: BenchConfig,
               models: dict[int, ObjectModel]) -> Iterator[Frame]:
    """The dataset's images with their targets; depth noise and mask degradation as
    configured (seeded per image)."""
    level = config.masks if config.masks in MASK_LEVELS else "gt"  # predicted: true masks
    for scene_id, im_id in images:
        rng = np.random.default_rng([config.seed, scene_id, im_id])
        camera = dataset.camera(scene_id, im_id)
        depth = dataset.depth_m(scene_id, im_id)
        if depth.shape != camera.shape:
            raise ValueError(f"{dataset.split_dir / f'{scene_id:06d}'}/depth/{im_id:06d}.png: "
                             f"shape {depth.shape}, camera.json says {camera.shape}")
        depth = apply_depth_noise(depth, camera, config.depth_noise, rng)
        targets = [Target(models[i.obj_id].name, i.obj_id,
                          degrade_mask(dataset.mask(i), level, rng), i.R_m2c, i.t_m2c_m,
                          i.visib_fract)
                   for i in dataset.instances(scene_id, im_id)
                   if i.visib_fract >= config.min_visible]
        yield Frame(scene_id, im_id, depth, camera, targets)
