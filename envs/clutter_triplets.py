"""Training triplets whose query side is cut from settled MuJoCo clutter scenes.

A batch settles a clutter scene (a preset of :mod:`envs.scene`, objects drawn from the training
objects), looks at it from ``cameras`` random camera poses and, for each scene object seen
enough, cuts the query crop out of the scene's depth image with the object's true visible mask
(real occluders, real contact with the table and the neighbours), preprocessed exactly as an
estimator query. The anchor ``V`` is the object alone, rendered clean at the query's viewpoint
turned in-plane by ``-θ`` (so ``query ≈ rotate(anchor, θ)``, as in
:class:`ove6d.training.triplets.TripletSampler`), and its ``V_γ`` is the nearest of the
object's other views: the same batch format, so shards of both kinds train alike.

Convention: rotations are object-to-camera in the query crop's virtual camera (the one that
looks along the visible mask's ray, as the estimator's preprocessing does); metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from envs.scene import ClutterLevel, ClutterScene, SceneFrame, clutter_config
from ove6d.camera import Camera
from ove6d.config import check_fields
from ove6d.objects.library import TabletopObject
from ove6d.preprocess import preprocess
from ove6d.training.augment import AugmentConfig, augment_depth
from ove6d.training.triplets import TripletBatch, TripletConfig, ViewBlock, assemble_batch
from ove6d.transforms import inplane_rotation
from ove6d.views import ViewRenderer


@dataclass(frozen=True)
class ClutterTripletConfig:
    clutter: ClutterLevel = field(default="dense", metadata={"help": "clutter preset of scenes"})
    cameras: int = field(default=12, metadata={"help": "camera poses per settled scene"})
    visible_min: float = field(default=0.1, metadata={
        "help": "least visible fraction of a query (its pixels / the unoccluded view's)"})
    scenes_max: int = field(default=4, metadata={
        "help": "scenes a batch may settle to gather its objects"})

    def __post_init__(self) -> None:
        check_fields(self)
        if self.cameras < 2:
            raise ValueError(f"cameras must be >= 2 (an object needs two views), got "
                             f"{self.cameras}")
        if not 0.0 < self.visible_min <= 1.0:
            raise ValueError(f"visible_min must lie in (0, 1], got {self.visible_min}")
        if self.scenes_max < 1:
            raise ValueError(f"scenes_max must be >= 1, got {self.scenes_max}")


class ClutterTripletSampler:
    """Renders :class:`TripletBatch` es from clutter scenes of a fixed list of objects.

    Args:
        objects: training objects; each scene's pool is drawn from them and ``object_index``
            indexes this list.
        input_size: crop side S of the network.
        config: scenes and cameras; triplets: batch composition (``objects_per_batch``,
            ``views_per_object``, crop geometry, ``same_view_deg``); augment: applied to the
            queries without synthetic occluders (the scene's are real).
        camera: the scene camera (default: LINEMOD-like 640×480).
    """

    def __init__(self, objects: Sequence[TabletopObject], input_size: int,
                 config: ClutterTripletConfig | None = None,
                 triplets: TripletConfig | None = None, augment: AugmentConfig | None = None,
                 camera: Camera | None = None) -> None:
        self.objects = list(objects)
        self.size = int(input_size)
        self.config = config or ClutterTripletConfig()
        self.triplets = triplets or TripletConfig()
        self.augment = replace(augment or AugmentConfig(), occlusion_prob=0.0)
        self.camera = camera or Camera.linemod()
        self.scene_config = clutter_config(self.config.clutter)
        if len(self.objects) < self.scene_config.objects_max:
            raise ValueError(f"{self.config.clutter!r} scenes hold up to "
                             f"{self.scene_config.objects_max} objects, got {len(self.objects)}")
        self.views = ViewRenderer([o.mesh for o in self.objects],
                                  [o.diameter_m for o in self.objects], self.size,
                                  self.triplets.crop_margin, self.triplets.canvas_scale)

    def sample(self, rng: np.random.Generator) -> TripletBatch:
        """One batch: ``objects_per_batch`` objects (fewer if ``scenes_max`` scenes do not
        show that many twice), each with 2 to ``views_per_object`` views."""
        blocks: list[ViewBlock] = []
        for _ in range(self.config.scenes_max):
            blocks += self._scene_blocks(rng, self.triplets.objects_per_batch - len(blocks))
            if len(blocks) >= self.triplets.objects_per_batch:
                break
        if not blocks:
            raise RuntimeError(f"{self.config.scenes_max} {self.config.clutter!r} scenes showed "
                               "no object twice; lower visible_min or add cameras")
        return assemble_batch(blocks, self.objects, self.triplets.same_view_deg)

    def _scene_blocks(self, rng: np.random.Generator, wanted: int) -> list[ViewBlock]:
        """Blocks of up to ``wanted`` objects of one freshly settled scene."""
        pool = rng.choice(len(self.objects), size=self.scene_config.objects_max, replace=False)
        scene = ClutterScene([self.objects[i] for i in pool], self.scene_config, self.camera)
        try:
            scene.reset(rng)
            frames = []
            for _ in range(self.config.cameras):
                scene.place_camera(*scene.sample_camera(rng))
                frames.append(scene.render(full_masks=False))
            indices = [int(pool[i]) for i in scene.active]
        finally:
            scene.close()
        blocks = []
        for k in rng.permutation(len(indices)):
            if len(blocks) == wanted:
                break
            block = self._object_block(rng, indices[k], frames, int(k))
            if block is not None:
                blocks.append(block)
        return blocks

    def _object_block(self, rng: np.random.Generator, index: int, frames: list[SceneFrame],
                      k: int) -> ViewBlock | None:
        """Scene object ``k`` (object ``index``)'s pairs over the frames where it is seen
        enough, or None."""
        diameter = float(self.views.diameters[index])
        crops, pixels, rotations, distances = [], [], [], []
        for frame in frames:
            mask = frame.mask_visible(k)
            if not mask.any():
                continue
            depth = np.where(mask, frame.depth_m, 0.0).astype(np.float32)
            crop = preprocess(augment_depth(depth, diameter, rng, self.augment), None,
                              frame.camera, diameter, self.size, self.triplets.crop_margin)
            if crop is None:
                crop = preprocess(depth, None, frame.camera, diameter, self.size,
                                  self.triplets.crop_margin)
            if crop is None:
                continue
            crops.append(crop.image)
            pixels.append(int(crop.mask.sum()))
            rotations.append(crop.R_ray.T @ frame.R_obj2cam[k])
            distances.append(float(np.linalg.norm(crop.t_init_m)))
        if len(crops) < 2:
            return None
        order = rng.permutation(len(crops))[: self.triplets.views_per_object]
        queries = np.stack([crops[i] for i in order])
        theta = rng.uniform(-np.pi, np.pi, size=len(order))
        R_anchor = inplane_rotation(theta).transpose(0, 2, 1) @ np.stack(
            [rotations[i] for i in order])
        anchors, R_virtual = self.views.render_crops(index, R_anchor,
                                                     float(np.median(distances)))
        # Crops share one scale (crop_margin × diameter spans S), so pixel counts compare.
        seen = np.array(pixels)[order] >= self.config.visible_min * (anchors > 0).sum(axis=(1, 2))
        if seen.sum() < 2:
            return None
        return ViewBlock(index, anchors[seen], queries[seen], theta[seen], R_virtual[seen])

    def close(self) -> None:
        self.views.close()
