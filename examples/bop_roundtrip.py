"""Write simulated clutter as a BOP dataset, estimate every target from the files, write and
read back BOP's results CSV, and score it.

The dataset folder is the BOP format as the BOP toolkit reads it (models in mm with their
symmetries, ``scene_gt.json``, depth PNGs, visible masks, ``test_targets_bop19.json``); the
CSV is what the BOP evaluation server takes. ``ove6d export-bop`` and ``ove6d bench
--bop-root`` do the same from the command line.

    .venv/bin/python examples/bop_roundtrip.py --out-dir outputs/example-bop
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from envs.bop_export import ExportConfig, export_bop
from ove6d.bop import BopDataset, read_results_csv, write_results_csv
from ove6d.codebook_db import CodebookDatabase
from ove6d.estimator import PoseEstimator
from ove6d.metrics import add_or_adds_error
from ove6d.pretrained import load_pretrained


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", default="outputs/example-bop")
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--views", type=int, default=500, help="codebook viewpoints N")
    args = parser.parse_args(argv)
    out = Path(args.out_dir)

    root = out / "simclutter"  # the folder's name is the dataset's name in BOP file names
    export_bop(ExportConfig(out_dir=str(root), scenes=args.scenes, objects_min=3, objects_max=5,
                            overwrite=True))
    dataset = BopDataset(root)
    network = load_pretrained()
    database = CodebookDatabase(out / "codebooks")
    targets = {image: dataset.instances(*image) for image in dataset.images}
    models = {i.obj_id: dataset.object_model(i.obj_id) for found in targets.values() for i in found}
    for model in models.values():  # codebooks of the objects the targets show
        database.ensure(network, model, views=args.views)

    estimates = []
    with PoseEstimator(network, database) as estimator:
        for (scene_id, im_id), instances in targets.items():
            start = time.perf_counter()
            found = estimator.estimate(
                dataset.depth_m(scene_id, im_id), dataset.camera(scene_id, im_id),
                [(models[i.obj_id].name, dataset.mask(i)) for i in instances])
            seconds = time.perf_counter() - start
            estimates += [{"scene_id": scene_id, "im_id": im_id, "obj_id": i.obj_id,
                           "score": e.score, "R": e.R_obj2cam, "t_m": e.t_obj2cam_m,
                           "time_s": seconds} for i, e in zip(instances, found)]

    csv_path = write_results_csv(out / f"ove6d_{root.name}-test.csv", estimates)
    rows = read_results_csv(csv_path)  # what the BOP toolkit would read
    truth = {(i.scene_id, i.im_id, i.obj_id): i for found in targets.values() for i in found}
    right = []
    for row in rows:
        gt = truth[row["scene_id"], row["im_id"], row["obj_id"]]
        model = models[row["obj_id"]]
        error_m = add_or_adds_error(row["R"], row["t_m"], gt.R_m2c, gt.t_m2c_m,
                                    model.mesh.vertices, model.symmetry)
        right.append(error_m < 0.1 * model.diameter_m)
    print(f"{len(rows)} estimates in {csv_path}; ADD(-S) recall {100 * np.mean(right):.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
