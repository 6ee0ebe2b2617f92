"""How well symmetry detection recovers the procedural objects' declared symmetries, and how fast.

For each family and seed of a split: detect the symmetry of the mesh alone (as generated, and
subdivided once with vertex noise of 0.2 % of the diameter) and compare it with the symmetry the
generator declares: the same kind, continuous axis and discrete rotations, each within 2°.

Usage::

    python -m ove6d.apps.symmetry_check --objects test --per-family 5 [--families network]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import trimesh

from ove6d.objects.library import HELDOUT_FAMILIES, SPLITS, family_set, make_object, split_keys
from ove6d.symmetry_detection import detect_symmetry


def noisy_remesh(mesh: trimesh.Trimesh, diameter_m: float, seed: int = 0) -> trimesh.Trimesh:
    """``mesh`` subdivided once (4× the faces), vertices moved by 0.2 % of the diameter."""
    vertices, faces = trimesh.remesh.subdivide(mesh.vertices, mesh.faces)
    noise = np.random.default_rng(seed).normal(0, 0.002 * diameter_m / np.sqrt(3),
                                               vertices.shape)
    return trimesh.Trimesh(vertices + noise, faces)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ove6d.apps.symmetry_check",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--objects", default="test", choices=SPLITS, help="object split")
    parser.add_argument("--per-family", type=int, default=5, help="objects per family")
    parser.add_argument("--families", default="tabletop", choices=("tabletop", "network"),
                        help="the scenes' families, or every family the network trains on "
                             "(ignored for --objects heldout)")
    args = parser.parse_args(argv)
    families = HELDOUT_FAMILIES if args.objects == "heldout" else family_set(args.families)
    rows = []
    for family, seed in split_keys(args.objects, args.per_family, families):
        obj = make_object(family, seed)
        for variant, mesh in (("as made", obj.mesh),
                              ("remeshed+noise", noisy_remesh(obj.mesh, obj.diameter_m, seed))):
            start = time.perf_counter()
            found = detect_symmetry(mesh)
            rows.append((family, variant, len(mesh.faces), found.equivalent(obj.symmetry),
                         time.perf_counter() - start))
    print("| family | variant | objects | recovered | faces (max) | seconds (max) |\n"
          "| --- | --- | ---: | ---: | ---: | ---: |")
    for family in dict.fromkeys(r[0] for r in rows):
        for variant in ("as made", "remeshed+noise"):
            sel = [r for r in rows if r[0] == family and r[1] == variant]
            print(f"| {family} | {variant} | {len(sel)} | {sum(r[3] for r in sel)} | "
                  f"{max(r[2] for r in sel)} | {max(r[4] for r in sel):.2f} |")
    recovered = sum(r[3] for r in rows)
    print(f"\nrecovered {recovered}/{len(rows)}; detection time median "
          f"{np.median([r[4] for r in rows]):.2f} s, max {max(r[4] for r in rows):.2f} s")
    return 0 if recovered == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
