"""How often a query's depth alone cannot tell its viewpoint within 15°: a ceiling for retrieval.

For the clean queries of ``ove6d eval-net`` (same objects, same seeded viewpoints), an oracle
matches the query's depth crop against every codebook view's crop, each turned in-plane in
``inplane_step_deg`` steps, by mean squared difference (crops at half resolution). When the
best-matching view is more than 15° from the truth (symmetry-aware), the query looks at least
as much like a wrong viewpoint as like its own: a mug whose handle hides behind its body is a
cylinder from a whole range of directions. The oracle's top-1 within 15° bounds what any
descriptor of these crops can reach on clean queries, up to the in-plane step.

Usage::

    python -m ove6d.apps.view_ambiguity [--views 1000 --queries 30]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from ove6d.apps.eval_net import EvalNetConfig, evaluation_objects, object_views
from ove6d.preprocess import BACKGROUND
from ove6d.training.triplets import TripletConfig, TripletSampler
from ove6d.transforms import fibonacci_sphere, viewpoint_rotations


def turned(crops: np.ndarray, angles_deg: np.ndarray) -> np.ndarray:
    """Crops (N, S, S) turned about their centre by each angle -> (N, A, S, S); uncovered
    pixels are background."""
    size = crops.shape[-1]
    centre = ((size - 1) / 2, (size - 1) / 2)
    out = np.empty((len(crops), len(angles_deg), size, size), np.float32)
    for a, angle in enumerate(angles_deg):
        M = cv2.getRotationMatrix2D(centre, float(angle), 1.0)
        for i, crop in enumerate(crops):
            out[i, a] = cv2.warpAffine(crop, M, (size, size), flags=cv2.INTER_LINEAR,
                                       borderMode=cv2.BORDER_CONSTANT, borderValue=BACKGROUND)
    return out


def oracle_errors_deg(q_crops: np.ndarray, q_R: np.ndarray, cb_crops: np.ndarray,
                      cb_R: np.ndarray, symmetry, inplane_step_deg: float = 10.0) -> np.ndarray:
    """Viewpoint error (Q,) in degrees of the codebook view whose crop, at its best in-plane
    turn, differs least from each query crop (mean squared difference at half resolution)."""
    def half(x: np.ndarray) -> np.ndarray:
        return x.reshape(*x.shape[:-2], x.shape[-2] // 2, 2, x.shape[-1] // 2, 2).mean((-3, -1))

    angles = np.arange(0.0, 360.0, inplane_step_deg)
    views = half(cb_crops).reshape(len(cb_crops), -1)  # (N, P)
    queries = half(turned(q_crops, angles)).reshape(len(q_crops), len(angles), -1)  # (Q, A, P)
    view_sq = (views**2).sum(1)
    errors = np.empty(len(q_crops))
    for i, q in enumerate(queries):
        distance = (q**2).sum(1)[:, None] - 2 * q @ views.T + view_sq[None]  # (A, N)
        best = int(distance.min(axis=0).argmin())
        errors[i] = np.rad2deg(symmetry.viewpoint_angles(q_R[i], cb_R[best:best + 1])[0][0])
    return errors


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ove6d.apps.view_ambiguity",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--views", type=int, default=1000, help="codebook viewpoints N")
    parser.add_argument("--queries", type=int, default=30, help="clean queries per object")
    parser.add_argument("--test-per-family", type=int, default=2)
    parser.add_argument("--heldout-per-family", type=int, default=5)
    parser.add_argument("--inplane-step-deg", type=float, default=10.0)
    parser.add_argument("--out", default="outputs/view_ambiguity.json", help="JSON to write")
    args = parser.parse_args(argv)
    config = EvalNetConfig(views=args.views, queries=args.queries,
                           test_per_family=args.test_per_family,
                           heldout_per_family=args.heldout_per_family)
    objects = evaluation_objects(config)
    everything = objects["test"] + objects["heldout"]
    sampler = TripletSampler(everything, 64, TripletConfig())
    R_codebook = viewpoint_rotations(fibonacci_sphere(config.views))
    per_family: dict[tuple[str, str], list[float]] = {}
    try:
        for index, obj in enumerate(tqdm(everything, desc="view ambiguity", unit="object")):
            cb_crops, cb_R, R_query, distance = object_views(sampler, index, config, R_codebook)
            q_crops, q_R = sampler.render_crops(index, R_query, distance)
            errors = oracle_errors_deg(q_crops, q_R, cb_crops, cb_R, obj.symmetry,
                                       args.inplane_step_deg)
            split = "test" if index < len(objects["test"]) else "heldout"
            per_family.setdefault((split, obj.family), []).extend(errors.tolist())
    finally:
        sampler.close()
    print("| objects | family | queries | oracle top-1 ≤15° | median° |\n"
          "| --- | --- | ---: | ---: | ---: |")
    rows = []
    for (split, family), errors in per_family.items():
        e = np.array(errors)
        rows.append({"objects": split, "family": family, "queries": len(e),
                     "within_15": float((e <= 15).mean()), "median_deg": float(np.median(e))})
        print(f"| {split} | {family} | {len(e)} | {100 * (e <= 15).mean():.0f} | "
              f"{np.median(e):.1f} |")
    for split in objects:
        e = np.concatenate([per_family[k] for k in per_family if k[0] == split])
        print(f"| {split} | all | {len(e)} | {100 * (e <= 15).mean():.0f} | {np.median(e):.1f} |")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"args": vars(args), "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
