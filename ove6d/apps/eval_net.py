"""``ove6d eval-net``: how well network weights retrieve viewpoints, regress in-plane angles and
verify hypotheses on objects never trained on, next to an untrained network and the non-learned
histogram descriptor, on the very same rendered queries.

Objects: test-split instances of the training families and every held-out family. Queries per
object under three conditions: clean; augmented (depth noise, blur, rescale); occluded (20-50 %
of the silhouette hidden). Codebooks: N views on a Fibonacci sphere at 5× the diameter.
Errors are symmetry-aware. docs/network.md has the table and the command.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ove6d.config import check_fields
from ove6d.descriptors import histogram_descriptor
from ove6d.inplane import search_inplane
from ove6d.network import OVE6DNet, build_network, cos_sin_to_angle, encode, rotate_images
from ove6d.objects.library import make_object, split_keys
from ove6d.pretrained import DEFAULT_WEIGHTS, load_network, weights_path
from ove6d.training.augment import AugmentConfig
from ove6d.training.triplets import TripletConfig, TripletSampler
from ove6d.transforms import (
    fibonacci_sphere,
    inplane_rotation,
    random_rotations,
    viewpoint_rotations,
)

CONDITIONS = {
    "clean": None,
    "augmented": AugmentConfig(occlusion_prob=0.0, rescale_prob=1.0, rescale_range=(0.4, 0.8),
                               noise_max_fraction=0.01, blur_prob=1.0, cutout_prob=0.0,
                               erode_max_px=0),
    "occluded": AugmentConfig(occlusion_prob=1.0, occlusion_range=(0.2, 0.5), rescale_prob=0.0,
                              noise_max_fraction=0.0, blur_prob=0.0, cutout_prob=0.0,
                              erode_max_px=0),
}


@dataclass(frozen=True)
class EvalNetConfig:
    out_dir: str = field(default="outputs/eval-net", metadata={"help": "output folder"})
    weights: str = field(default=DEFAULT_WEIGHTS, metadata={"help": "shipped name or .safetensors"})
    views: int = field(default=1000, metadata={"help": "codebook viewpoints N"})
    queries: int = field(default=30, metadata={"help": "queries per object and condition"})
    test_per_family: int = field(default=2, metadata={"help": "test-split objects a family"})
    heldout_per_family: int = field(default=5, metadata={"help": "objects a held-out family"})
    topk: int = field(default=10, metadata={"help": "retrieved views for top-k and verification"})
    seed: int = field(default=0, metadata={"help": "seed of queries and the untrained network"})

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass
class _Scores:
    top1_err_deg: list = field(default_factory=list)
    topk_best_deg: list = field(default_factory=list)
    inplane_err_deg: list = field(default_factory=list)
    verify_first_correct: list = field(default_factory=list)
    aligned_err_deg: list = field(default_factory=list)

    def summary(self) -> dict:
        top1 = np.array(self.top1_err_deg)
        out = {f"top1_within_{a}": float((top1 <= a).mean()) for a in (10, 15, 20)}
        out["top1_median_deg"] = float(np.median(top1))
        out["topk_within_15"] = float((np.array(self.topk_best_deg) <= 15).mean())
        out["inplane_within_10"] = (float((np.array(self.inplane_err_deg) <= 10).mean())
                                    if self.inplane_err_deg else None)
        out["verify_first_correct"] = (float(np.mean(self.verify_first_correct))
                                       if self.verify_first_correct else None)
        out["aligned_within_15"] = (float((np.array(self.aligned_err_deg) <= 15).mean())
                                    if self.aligned_err_deg else None)
        out["queries"] = len(top1)
        return out


def evaluate(config: EvalNetConfig) -> dict:
    """Run the comparison; write ``results.json`` and ``table.md``; return the results."""

    trained = load_network(weights_path(config.weights))
    torch.manual_seed(config.seed)
    methods: dict[str, OVE6DNet | None] = {
        "shipped": trained, "untrained": build_network(trained.config).eval(), "histogram": None}
    sets = {"test": split_keys("test", config.test_per_family),
            "heldout": split_keys("heldout", config.heldout_per_family)}
    objects = {name: [make_object(f, s) for f, s in keys] for name, keys in sets.items()}
    all_objects = objects["test"] + objects["heldout"]
    sampler = TripletSampler(all_objects, trained.config.input_size, TripletConfig())
    scores = {(m, s, c): _Scores() for m in methods for s in sets for c in CONDITIONS}
    R_codebook = viewpoint_rotations(fibonacci_sphere(config.views))
    start = time.perf_counter()
    for index, obj in enumerate(tqdm(all_objects, desc="eval-net", unit="object")):
        set_name = "test" if index < len(objects["test"]) else "heldout"
        rng = np.random.default_rng([config.seed, index])
        cb_crops, cb_R = sampler.render_crops(index, R_codebook, 5.0 * obj.diameter_m)
        R_query = random_rotations(rng, config.queries)
        distance = rng.uniform(*sampler.config.distance_factors) * obj.diameter_m
        # The true viewpoint with zero in-plane angle, for the in-plane test.
        vp_crops, vp_R = sampler.render_crops(index, viewpoint_rotations(-R_query[:, 2]),
                                              5.0 * obj.diameter_m)
        for condition, augment in CONDITIONS.items():
            q_rng = np.random.default_rng([config.seed, index, len(condition)])
            q_crops, q_R = sampler.render_crops(index, R_query, distance,
                                                q_rng if augment else None, augment)
            for method, model in methods.items():
                _score_object(scores[(method, set_name, condition)], model, obj.symmetry,
                              cb_crops, cb_R, q_crops, q_R, vp_crops, vp_R, config.topk)
    sampler.close()
    results = {"config": asdict(config), "seconds": time.perf_counter() - start,
               "weights": trained.weights_id,
               "rows": [{"method": m, "objects": s, "condition": c, **scores[(m, s, c)].summary()}
                        for (m, s, c) in scores]}
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=2))
    (out / "table.md").write_text(format_table(results["rows"]))
    return results


def _score_object(scores: _Scores, model: OVE6DNet | None, symmetry, cb_crops, cb_R, q_crops,
                  q_R, vp_crops, vp_R, topk: int) -> None:
    if model is None:
        cb_e, q_e = histogram_descriptor(cb_crops), histogram_descriptor(q_crops)
    else:
        cb_e, _ = encode(model, cb_crops)
        q_e, _ = encode(model, q_crops)
    ranked = np.argsort(-(q_e @ cb_e.T), axis=1)[:, :topk]
    for i in range(len(q_crops)):
        angles = np.rad2deg(symmetry.viewpoint_angles(q_R[i], cb_R[ranked[i]])[0])
        scores.top1_err_deg.append(float(angles[0]))
        scores.topk_best_deg.append(float(angles.min()))
    if model is None:
        return
    with torch.no_grad():
        q_f = model.features(torch.from_numpy(q_crops)[:, None])
        vp_f = model.features(torch.from_numpy(vp_crops)[:, None])
        theta = cos_sin_to_angle(model.inplane(q_f, vp_f)).numpy()
        R_est = inplane_rotation(theta) @ vp_R
        scores.inplane_err_deg += np.rad2deg(symmetry.rotation_errors(R_est, q_R)).tolist()
        for i in range(len(q_crops)):
            k_f = model.features(torch.from_numpy(cb_crops[ranked[i]])[:, None])
            query = q_f[i : i + 1].expand(len(k_f), -1, -1, -1)
            pred = model.inplane(query, k_f)
            theta = cos_sin_to_angle(pred).numpy()
            # The estimator's crop-space in-plane search re-ranks the retrieved views by how
            # well each, turned, agrees with the query's depth (default settings).
            _, agreement = search_inplane(q_crops[i], cb_crops[ranked[i]], theta)
            aligned = symmetry.viewpoint_angles(q_R[i], cb_R[ranked[i][agreement.argmax()]])
            scores.aligned_err_deg.append(float(np.rad2deg(aligned[0][0])))
            hyp = inplane_rotation(theta) @ cb_R[ranked[i]]
            error = symmetry.rotation_errors(hyp, np.repeat(q_R[i][None], len(hyp), 0))
            correct = np.rad2deg(error) <= 15.0
            if correct.any():  # verification can only pick a correct one if there is one
                s = model.verify(query, rotate_images(k_f, pred))
                scores.verify_first_correct.append(bool(correct[int(s.argmax())]))


def format_table(rows: list[dict]) -> str:
    """Markdown table of the rows of :func:`evaluate`."""
    def pct(x):
        return "—" if x is None else f"{100 * x:.0f}"

    lines = ["| objects | condition | method | top-1 ≤10° | ≤15° | ≤20° | median° | top-10 ≤15° "
             "| aligned top-1 ≤15° | in-plane ≤10° | verify 1st ok |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in sorted(rows, key=lambda r: (r["objects"] != "test", list(CONDITIONS).index(
            r["condition"]), r["method"])):
        lines.append(f"| {r['objects']} | {r['condition']} | {r['method']} | "
                     f"{pct(r['top1_within_10'])} | {pct(r['top1_within_15'])} | "
                     f"{pct(r['top1_within_20'])} | {r['top1_median_deg']:.1f} | "
                     f"{pct(r['topk_within_15'])} | {pct(r['aligned_within_15'])} | "
                     f"{pct(r['inplane_within_10'])} | "
                     f"{pct(r['verify_first_correct'])} |")
    return "\n".join(lines) + "\n"
