"""Onboard a folder of your own meshes and stress-test the estimator on them in simulated clutter.

A folder of mesh files (OBJ, PLY, STL; millimetres here) is all it takes: each mesh gets its
symmetries detected, convex collision pieces for the physics (CoACD, cached) and a codebook;
seeded clutter scenes of them are settled by MuJoCo, and OVE6D with and without ICP is scored
with BOP'19 metrics per visible-fraction bin (``ove6d bench --objects DIR`` does the same).

    .venv/bin/python examples/onboard_and_bench.py --out-dir outputs/example-bench
"""

from __future__ import annotations

import argparse
from pathlib import Path

import trimesh

from ove6d.apps.clutter_bench.config import BenchConfig
from ove6d.apps.clutter_bench.run import run_bench


def write_meshes(folder: Path) -> None:
    """Four meshes in millimetres, standing in for yours."""
    c = trimesh.creation
    meshes = {"can.obj": c.cylinder(35, 110, sections=48), "brick.ply": c.box((60, 100, 140)),
              "cone.stl": c.cone(40, 100, sections=48), "torus.ply": c.torus(45, 15)}
    folder.mkdir(parents=True, exist_ok=True)
    for name, mesh in meshes.items():
        mesh.export(folder / name)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", default="outputs/example-bench")
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--views", type=int, default=500, help="codebook viewpoints N")
    args = parser.parse_args(argv)
    out = Path(args.out_dir)
    write_meshes(out / "meshes")

    config = BenchConfig(out_dir=str(out / "bench"), db_dir=str(out / "codebooks"),
                         objects=str(out / "meshes"), units="mm", scenes=args.scenes,
                         objects_min=3, objects_max=4, views=args.views,
                         methods=("ove6d", "ove6d+icp"), overlays=1)
    summary = run_bench(config)
    print((out / "bench" / "table.md").read_text())
    print(f"per-target rows in {out / 'bench' / 'targets.csv'}, plots beside them "
          f"({summary['targets']} targets)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
