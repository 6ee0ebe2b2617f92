"""Object-centred views: render an object straight into a zoomed canvas and preprocess it
exactly as a query (:func:`ove6d.preprocess.preprocess`). Shared by training triplets,
codebooks and evaluation, so all three see identical crops.

Convention: the object's bounding-box centre sits on the canvas camera's optical axis at
``distance_m`` (wherever its mesh origin is, so poses stay in the mesh's own frame); the canvas
focal makes ``crop_margin × diameter`` span the crop side S; the canvas is ``canvas_scale × S``
wide so that the preprocessing can recentre on the mask. Returned rotations are those seen by
each crop's virtual camera (``R_ray.T @ R``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

from ove6d.camera import Camera
from ove6d.preprocess import preprocess_batch
from ove6d.render import MeshRenderer
from ove6d.training.augment import AugmentConfig, augment_depth


class ViewRenderer:
    """Renders preprocessed crops (B, S, S) of any of a fixed set of meshes."""

    def __init__(self, meshes: Sequence[trimesh.Trimesh], diameters_m: Sequence[float],
                 input_size: int, crop_margin: float = 1.3, canvas_scale: float = 1.5) -> None:
        self.size = int(input_size)
        self.crop_margin = crop_margin
        self.canvas = int(round(self.size * canvas_scale))
        self.diameters = np.asarray(diameters_m, dtype=np.float64)
        self.centres = np.array([np.asarray(m.bounds, dtype=np.float64).mean(axis=0)
                                 for m in meshes])
        self.renderer = MeshRenderer(list(meshes), self.canvas, self.canvas)

    def canvas_camera(self, diameter_m: float, distance_m: float) -> Camera:
        """Object-centred camera whose crop of ``crop_margin × diameter`` spans S pixels."""
        focal = self.size * distance_m / (self.crop_margin * diameter_m)
        centre = (self.canvas - 1) / 2
        return Camera(self.canvas, self.canvas, focal, focal, centre, centre,
                      znear_m=0.1 * distance_m, zfar_m=10.0 * distance_m)

    def render_crops(self, index: int, R: np.ndarray, distance_m: float,
                     rng: np.random.Generator | None = None,
                     augment: AugmentConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Crops (B, S, S) float32 of mesh ``index`` at rotations R (B, 3, 3), augmented by
        ``augment`` when both it and ``rng`` are given, and the virtual cameras' rotations."""
        diameter = float(self.diameters[index])
        camera = self.canvas_camera(diameter, distance_m)
        t = np.array([0.0, 0.0, distance_m]) - R @ self.centres[index]  # box centre on the axis
        depths = self.renderer.render_depth_batch(camera, R, t, index=index)
        settings = (diameter, self.size, self.crop_margin)
        views = [None] * len(R)
        if rng is not None and augment is not None:
            augmented = np.stack([augment_depth(depth, diameter, rng, augment) for depth in depths])
            views = preprocess_batch(augmented, None, camera, *settings)
        plain = [b for b, view in enumerate(views) if view is None]  # not augmented, or all hidden
        for b, view in zip(plain, preprocess_batch(depths[plain], None, camera, *settings)):
            views[b] = view
        crops = np.zeros((len(R), self.size, self.size), np.float32)
        R_virtual = np.array(R, dtype=np.float64, copy=True)
        for b, crop in enumerate(views):
            if crop is not None:
                crops[b] = crop.image
                R_virtual[b] = crop.R_ray.T @ R[b]
        return crops, R_virtual

    def close(self) -> None:
        self.renderer.close()
