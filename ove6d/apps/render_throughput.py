"""Benchmark: MuJoCo depth rendering throughput and procedural object generation time.

    python -m ove6d.apps.render_throughput [--frames 400] [--per-family 5]

Prints frames/s for one object at 128×128 (the codebook/training workhorse, depth only) and at
640×480, for a cluttered 8-object frame with depth + instance labels at 640×480, and the time to
generate one object per family. Absolute numbers depend on the machine; compare ratios.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ove6d.camera import Camera
from ove6d.objects.families import TABLETOP_FAMILIES
from ove6d.objects.library import make_object
from ove6d.render import MeshRenderer
from ove6d.transforms import random_rotations


def _rate(count: int, seconds: float) -> str:
    return f"{count / seconds:8.1f} frames/s  ({1000 * seconds / count:6.2f} ms/frame)"


def main(argv: list[str] | None = None) -> None:

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=400, help="frames per measurement")
    parser.add_argument("--per-family", type=int, default=5, help="objects timed per family")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)

    print("object generation (mean per object):")
    objects = []
    for family in TABLETOP_FAMILIES:
        start = time.perf_counter()
        made = [make_object(family, seed) for seed in range(args.per_family)]
        ms = 1000 * (time.perf_counter() - start) / args.per_family
        objects += made[:1]
        print(f"  {family:13s} {ms:7.1f} ms   {len(made[0].mesh.faces):6d} faces   "
              f"{len(made[0].collision_parts):3d} convex parts")

    mug = make_object("mug", 0)
    R = random_rotations(rng, args.frames)
    with MeshRenderer([mug.mesh], 640, 480) as renderer:
        for camera in (Camera(128, 128, 200.0, 200.0, 63.5, 63.5), Camera.linemod()):
            renderer.render_depth_batch(camera, R[:5], np.array([0.0, 0.0, 0.6]))  # warm up
            start = time.perf_counter()
            renderer.render_depth_batch(camera, R, np.array([0.0, 0.0, 0.6]))
            elapsed = time.perf_counter() - start
            print(f"depth, 1 object, {camera.width}x{camera.height}: {_rate(args.frames, elapsed)}")

    scene = objects[:8]
    camera = Camera.linemod()
    t = np.stack([[0.12 * (i % 4 - 1.5), 0.12 * (i // 4 - 0.5), 0.9] for i in range(len(scene))])
    with MeshRenderer([o.mesh for o in scene], 640, 480) as renderer:
        renderer.render(camera, random_rotations(rng, len(scene)), t)
        count = max(args.frames // 4, 1)
        start = time.perf_counter()
        for _ in range(count):
            renderer.render(camera, random_rotations(rng, len(scene)), t)
        elapsed = time.perf_counter() - start
        print(f"depth + labels, {len(scene)} objects, 640x480: {_rate(count, elapsed)}")


if __name__ == "__main__":
    main()
