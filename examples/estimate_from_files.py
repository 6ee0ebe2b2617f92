"""Estimate one object's pose from files: a mesh, a depth image, a mask and the intrinsics.

What a person with their own sensor does. The files are made here first (a seeded MuJoCo
clutter scene stands in for the sensor; the mesh is a procedural object exported in
millimetres), then everything is read back from disk as it would be from yours.

    .venv/bin/python examples/estimate_from_files.py --out-dir outputs/example-files
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from ove6d.camera import Camera
from ove6d.codebook_db import CodebookDatabase
from ove6d.estimator import PoseEstimator
from ove6d.inout import load_depth, load_mask, parse_intrinsics
from ove6d.mesh import ObjectModel, load_mesh
from ove6d.metrics import add_or_adds_error
from ove6d.objects.library import make_object
from ove6d.pretrained import load_pretrained
from ove6d.symmetry_detection import mesh_file_symmetry


def write_inputs(out: Path) -> dict:
    """A settled scene of three objects seen by the LINEMOD camera: depth PNG (uint16 mm),
    the first object's visible mask (PNG), K.json and its mesh (PLY, mm); returns its true
    pose."""
    from envs.scene import ClutterScene, clutter_config  # the simulator, standing in for a sensor

    objects = [make_object("mug", 0), make_object("box", 1), make_object("bottle", 2)]
    scene = ClutterScene(objects, clutter_config("light", 3, 3), Camera.linemod())
    scene.reset(np.random.default_rng(3))
    frame = scene.render()
    scene.close()
    k = int(np.argmax(frame.visible_fraction))
    target = scene.objects[k]
    cv2.imwrite(str(out / "depth.png"), np.round(frame.depth_m * 1000).astype(np.uint16))
    cv2.imwrite(str(out / "mask.png"), frame.mask_visible(k).astype(np.uint8) * 255)
    (out / "K.json").write_text(json.dumps({"K": frame.camera.K.tolist(),
                                            "width": frame.camera.width,
                                            "height": frame.camera.height}))
    mesh_mm = target.mesh.copy()
    mesh_mm.apply_scale(1000.0)
    mesh_mm.export(out / f"{target.name}.ply")
    return {"name": target.name, "R": frame.R_obj2cam[k], "t": frame.t_obj2cam_m[k]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", default="outputs/example-files")
    parser.add_argument("--views", type=int, default=1000,
                        help="codebook viewpoints (4000 is the paper's; fewer build faster)")
    args = parser.parse_args(argv)
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    truth = write_inputs(out)

    # From here on, only files: your mesh, depth, mask and intrinsics.
    mesh_path = out / f"{truth['name']}.ply"
    mesh = load_mesh(mesh_path, units="mm", center=False)  # poses come back in the file's frame
    # Its symmetries: a STEM.symmetry.json beside the file (BOP's form) or detected (cached)
    obj = ObjectModel(name="my-object", mesh=mesh, symmetry=mesh_file_symmetry(mesh_path, mesh))
    K, size = parse_intrinsics(str(out / "K.json"))
    camera = Camera.from_K(K, width=size["width"], height=size["height"])
    depth_m = load_depth(out / "depth.png")  # uint16 PNG: millimetres
    mask = load_mask(out / "mask.png")

    network = load_pretrained()
    database = CodebookDatabase(out / "codebooks")
    database.ensure(network, obj, views=args.views, progress=True)  # kept for the next run
    with PoseEstimator(network, database) as estimator:
        estimate = estimator.estimate_one(depth_m, camera, "my-object", mask)

    error_m = add_or_adds_error(estimate.R_obj2cam, estimate.t_obj2cam_m, truth["R"], truth["t"],
                                mesh.vertices, obj.symmetry)
    answer = estimate.to_json()
    answer.pop("hypotheses", None)
    print(json.dumps(answer, indent=2))
    print(f"ADD error {1000 * error_m:.1f} mm = {error_m / obj.diameter_m:.3f} of the diameter "
          f"({'correct' if error_m < 0.1 * obj.diameter_m else 'wrong'} at 0.1 d)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
