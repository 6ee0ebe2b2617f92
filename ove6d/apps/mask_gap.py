"""``python -m ove6d.apps.mask_gap``: what poses on predicted masks lose, and to what.

On the bench's seeded clutter frames, each target is estimated (OVE6D+ICP) on five masks: the
simulator's visible mask; the segmenter's instance that overlaps it most (``predicted``, what
``ove6d bench --masks predicted --identity overlap`` uses) and the same without clearing the
support planes (``planes-kept``); the predicted instance cut to the true mask (``no-bleed``: its
pixels on neighbours and the table removed) and joined with it (``no-miss``: the object pixels it
missed added). The ADD(-S) recall of each, overall and per object family, says whether the loss
is bleeding or missing and where; the masks' mean IoU, bleed and miss (shares of the true
mask's area) say how large each is.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ove6d.apps.clutter_bench.config import BenchConfig
from ove6d.apps.clutter_bench.frames import object_pool, sim_scene_frames
from ove6d.apps.clutter_bench.predicted import best_overlap
from ove6d.apps.reports import command_line, under_command, write_report
from ove6d.codebook_db import CodebookDatabase, store_codebooks
from ove6d.estimator import EstimatorConfig, PoseEstimator
from ove6d.metrics import add_or_adds_error
from ove6d.parallel import ParallelConfig
from ove6d.pretrained import DEFAULT_WEIGHTS, load_pretrained
from ove6d.segmentation.planes import SupportConfig
from ove6d.segmentation.segmenter import InstanceSegmenter

VARIANTS = ("gt", "predicted", "planes-kept", "no-bleed", "no-miss")


def target_masks(true: np.ndarray, labels: np.ndarray, labels_planes_kept: np.ndarray
                 ) -> dict[str, np.ndarray]:
    """The five masks of one target (see the module docstring), (H, W) bool each."""
    def instance(of: np.ndarray) -> np.ndarray:
        k = best_overlap(of, true)
        return of == k if k else np.zeros_like(true)

    predicted = instance(labels)
    return {"gt": true, "predicted": predicted, "planes-kept": instance(labels_planes_kept),
            "no-bleed": predicted & true, "no-miss": predicted | true}


def mask_shares(mask: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """IoU with the true mask; bleed (pixels outside it) and miss (its pixels left out) as
    shares of the true mask's area."""
    area = max(int(true.sum()), 1)
    return {"iou": float((mask & true).sum() / max(int((mask | true).sum()), 1)),
            "bleed": float((mask & ~true).sum() / area), "miss": float((~mask & true).sum() / area)}


def measure(clutter: str, scenes: int, views: int, db_dir: str = "", seed: int = 0) -> list[dict]:
    """One row per target at least 10 % visible: family, visible fraction, and per variant
    its ADD(-S) / d (None without a pose) and mask shares."""
    config = BenchConfig(clutter=clutter, scenes=scenes, views=views, seed=seed,
                         db_dir=db_dir).resolved()
    pool = object_pool(config)
    store_codebooks(DEFAULT_WEIGHTS, config.db_dir, pool, views, ParallelConfig(), "ensure")
    segmenter = InstanceSegmenter()
    planes_kept = InstanceSegmenter(support=SupportConfig(clearance_m=0.0))
    rows = []
    with PoseEstimator(load_pretrained(), CodebookDatabase(config.db_dir),
                       EstimatorConfig(icp="after")) as estimator:
        for _, objects, frame, depth, _ in tqdm(sim_scene_frames(config, pool), total=scenes,
                                                desc=f"mask gap {clutter}", unit="frame"):
            labels = segmenter.segment(depth, frame.camera).labels
            labels_kept = planes_kept.segment(depth, frame.camera).labels
            for k, obj in enumerate(objects):
                if frame.visible_fraction[k] < config.min_visible:
                    continue
                true = frame.mask_visible(k)
                masks = target_masks(true, labels, labels_kept)
                found = estimator.estimate(depth, frame.camera,
                                           [(obj.name, m) for m in masks.values()])
                row = {"family": getattr(obj, "family", "user"),
                       "visible_fraction": float(frame.visible_fraction[k])}
                for (name, mask), e in zip(masks.items(), found):
                    error = (add_or_adds_error(e.R_obj2cam, e.t_obj2cam_m, frame.R_obj2cam[k],
                                               frame.t_obj2cam_m[k], obj.mesh.vertices,
                                               obj.symmetry) / obj.diameter_m
                             if e.has_pose else None)
                    row[name] = {"add_d": error, **mask_shares(mask, true)}
                rows.append(row)
    return rows


def format_table(rows: list[dict]) -> str:
    """Markdown: per variant ADD(-S) and mask shares, then ADD(-S) per family."""
    def recall(mine: list[dict], name: str) -> float:
        right = [r[name]["add_d"] is not None and r[name]["add_d"] < 0.1 for r in mine]
        return 100 * float(np.mean(right)) if mine else float("nan")

    lines = [f"{len(rows)} targets, OVE6D+ICP.", "",
             "| mask | ADD(-S) | IoU with the true mask | bleed | miss |",
             "| --- | ---: | ---: | ---: | ---: |"]
    for name in VARIANTS:
        mean = {k: np.mean([r[name][k] for r in rows]) for k in ("iou", "bleed", "miss")}
        lines.append(f"| {name} | {recall(rows, name):.1f} | {mean['iou']:.3f} | "
                     f"{mean['bleed']:.3f} | {mean['miss']:.3f} |")
    lines += ["", "ADD(-S) per family (targets):", "",
              "| family | targets | " + " | ".join(VARIANTS) + " |",
              "| --- | ---: |" + " ---: |" * len(VARIANTS)]
    for family in sorted({r["family"] for r in rows}):
        mine = [r for r in rows if r["family"] == family]
        lines.append(f"| {family} | {len(mine)} | " + " | ".join(
            f"{recall(mine, name):.0f}" for name in VARIANTS) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ove6d.apps.mask_gap",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--clutter", default="light", choices=["light", "dense", "bin"])
    parser.add_argument("--scenes", type=int, default=15, help="bench scenes (seed 0)")
    parser.add_argument("--views", type=int, default=4000, help="codebook viewpoints N")
    parser.add_argument("--db-dir", default="",
                        help="codebook database (default: the user cache, one folder per N)")
    parser.add_argument("--out-dir", default="outputs/mask-gap", help="output folder")
    parser.add_argument("--doc", default="", help="also write the table to this file")
    args = parser.parse_args(argv)
    if args.scenes < 1 or args.views < 1:
        raise SystemExit("--scenes and --views must be >= 1")
    rows = measure(args.clutter, args.scenes, args.views, args.db_dir)
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(rows, indent=1))
    text = under_command(command_line("ove6d.apps.mask_gap", argv), format_table(rows))
    write_report(text, out, "table.md", args.doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
