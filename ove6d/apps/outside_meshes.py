"""Write a folder of meshes made outside the project's generators (trimesh primitives), for
trying ``ove6d bench --objects DIR`` on objects nobody declared a symmetry for.

Nine shapes in millimetres, as OBJ, PLY and STL: cylinder, capsule, cone, brick, hexagonal and
triangular prisms, ring, torus, and an open (not watertight) tube.

Usage::

    python -m ove6d.apps.outside_meshes --out-dir outputs/user-meshes
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import trimesh


def outside_meshes() -> dict[str, trimesh.Trimesh]:
    """File name → mesh in metres."""
    c = trimesh.creation
    tube = c.cylinder(0.03, 0.12, sections=40)
    side = abs(tube.face_normals[:, 2]) < 0.9
    return {"cylinder.obj": c.cylinder(0.035, 0.11, sections=48),
            "capsule.ply": c.capsule(0.08, 0.025),
            "cone.stl": c.cone(0.04, 0.1, sections=48),
            "brick.obj": c.box((0.06, 0.1, 0.14)),
            "hex_prism.ply": c.cylinder(0.04, 0.09, sections=6),
            "tri_prism.stl": c.cylinder(0.045, 0.07, sections=3),
            "ring.obj": c.annulus(0.025, 0.045, 0.03, sections=48),
            "torus.ply": c.torus(0.045, 0.015),
            "tube.stl": trimesh.Trimesh(tube.vertices, tube.faces[side])}  # open


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ove6d.apps.outside_meshes",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--out-dir", default="outputs/user-meshes", help="output folder")
    args = parser.parse_args(argv)
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meshes = outside_meshes()
    for name, mesh in meshes.items():
        mesh.apply_scale(1000.0)  # millimetres
        mesh.export(out / name)
    print(f"wrote {len(meshes)} meshes (mm) to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
