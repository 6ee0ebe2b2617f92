"""A picture of every procedural family: one object each, depth-rendered from above at 3/4.

Each panel is the object's depth image shaded by the surface normals computed from it, with
the family's name, its symmetry and whether it is tabletop, training-breadth or held out.

Usage::

    python -m ove6d.apps.family_sheet --out docs/families.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ove6d.camera import Camera
from ove6d.objects.families import TABLETOP_FAMILIES
from ove6d.objects.library import FAMILIES, HELDOUT_FAMILIES, make_object
from ove6d.render import MeshRenderer
from ove6d.transforms import viewpoint_rotations

_SIZE_PX = 160
_DIRECTION = np.array([0.55, -0.65, 0.52]) / np.linalg.norm([0.55, -0.65, 0.52])
"""Where every object is seen from (object frame): above, at three quarters."""


def shaded_depth(depth_m: np.ndarray, camera: Camera) -> np.ndarray:
    """Grey levels (H, W) in [0, 1] from a depth image: Lambert shading of the normals of the
    back-projected surface, light from the camera; background 1 (white)."""
    h, w = depth_m.shape
    v, u = np.mgrid[:h, :w]
    rays = camera.pixel_rays(np.stack([u.ravel(), v.ravel()], axis=1)).reshape(h, w, 3)
    points = rays * depth_m[..., None]
    normals = np.cross(np.gradient(points, axis=1), np.gradient(points, axis=0))
    norm = np.linalg.norm(normals, axis=-1)
    cos = np.abs(normals[..., 2]) / np.maximum(norm, 1e-12)
    return np.where(depth_m > 0, 0.15 + 0.75 * cos, 1.0)


def family_panels(seed: int = 0) -> list[tuple[str, np.ndarray]]:
    """``(title, grey image)`` for each family's object of ``seed``."""
    camera = Camera(_SIZE_PX, _SIZE_PX, 1.6 * _SIZE_PX, 1.6 * _SIZE_PX, _SIZE_PX / 2 - 0.5,
                    _SIZE_PX / 2 - 0.5)
    objects = [make_object(family, seed) for family in FAMILIES]
    R_obj2cam = viewpoint_rotations(_DIRECTION[None])
    panels = []
    with MeshRenderer([obj.mesh for obj in objects], _SIZE_PX, _SIZE_PX) as renderer:
        for index, obj in enumerate(objects):
            t_obj2cam = np.array([[0.0, 0.0, 2.5 * obj.diameter_m]])
            depth = renderer.render(camera, R_obj2cam, t_obj2cam, [index]).depth_m
            role = ("held out" if obj.family in HELDOUT_FAMILIES
                    else "tabletop" if obj.family in TABLETOP_FAMILIES else "training breadth")
            panels.append((f"{obj.family} ({obj.symmetry.kind})\n{role}",
                           shaded_depth(depth, camera)))
    return panels


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ove6d.apps.family_sheet",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="docs/families.png", help="PNG to write")
    parser.add_argument("--seed", type=int, default=0, help="object seed of every family")
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = family_panels(args.seed)
    columns = 7
    rows = -(-len(panels) // columns)
    figure, axes = plt.subplots(rows, columns, figsize=(columns * 1.7, rows * 1.95))
    for ax in axes.ravel():
        ax.axis("off")
    for ax, (title, image) in zip(axes.ravel(), panels):
        ax.imshow(image, cmap="gray", vmin=0.0, vmax=1.0)
        ax.set_title(title, fontsize=7)
    figure.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.out, dpi=110)
    print(f"wrote {args.out} ({len(panels)} families)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
