"""Which stage of the cascade fails, per visible-fraction bin: the measurement the occlusion
work starts from.

``python -m ove6d.apps.stage_failures --clutter dense --scenes 20`` runs OVE6D with ICP after
selection on the benchmark's seeded scenes (``ove6d bench``'s frames, GT visible masks) and,
per target, follows its pose through the cascade:

- ``t in P``: one of the P hypotheses' refined locations (``t_p = 2·t_init − t_syn``) within
  0.1·d of the truth (``t_init`` itself sits on the visible surface, about a radius in front
  of the centre by design: its error is shown for reference);
- ``rot in P``: one of the P verified hypotheses within 15° of the true rotation
  (symmetry-aware): retrieval, in-plane regression and verification kept a right one;
- ``best of P``: one of the P hypotheses (rotation and refined location) within ADD(-S)
  0.1·d: what a perfect selection would get;
- ``selected``: the hypothesis the outlier ratio chose is within 0.1·d (no ICP);
- ``ICP``: the returned pose after ICP is within 0.1·d; ``ICP broke`` counts targets whose
  selected pose was right and the returned one is not.

"P" is the hypotheses the cascade kept for selection: the P verified ones, or up to
``top_p_more`` when none of them fit (``--top-p-more 0``: always P).

Prints the table and writes it to ``OUT_DIR/stage_failures.md`` (and ``--doc FILE``) with
``results.json`` (one row per target).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from envs.scene import ClutterLevel
from ove6d.apps.clutter_bench.config import BenchConfig
from ove6d.apps.clutter_bench.frames import object_pool, sim_frames
from ove6d.apps.clutter_bench.scoring import VISIBILITY_BINS, bin_label
from ove6d.apps.reports import command_line, write_report
from ove6d.codebook_db import CodebookDatabase
from ove6d.config import add_config_arguments, check_fields, config_from_args
from ove6d.estimator import EstimatorConfig, PoseEstimate, PoseEstimator
from ove6d.metrics import add_or_adds_error, rotation_error
from ove6d.pretrained import DEFAULT_WEIGHTS, load_network, weights_path

CORRECT_ROTATION_DEG = 15.0
COLUMNS = ("t_in_p", "rot_in_p", "best_of_p", "selected", "icp")


def target_row(estimate: PoseEstimate, obj, R_gt: np.ndarray, t_gt: np.ndarray,
               visible: float) -> dict:
    """One target's path through the cascade (see the module docstring)."""
    d = obj.diameter_m
    row = {"object": obj.name, "visible_fraction": visible, "status": estimate.status}
    if not estimate.has_pose:
        return {**row, **dict.fromkeys(COLUMNS, False), "t_init_error_d": float("nan"),
                "t_selected_error_d": float("nan"), "outlier_ratio": float("nan")}

    def correct(R: np.ndarray, t: np.ndarray) -> bool:
        return add_or_adds_error(R, t, R_gt, t_gt, obj.mesh.vertices, obj.symmetry) < 0.1 * d

    hypotheses = estimate.hypotheses
    t_init_error = float(np.linalg.norm(estimate.t_init_m - t_gt)) / d
    t_errors = [float(np.linalg.norm(h.t_obj2cam_m - t_gt)) / d for h in hypotheses]
    return {**row, "t_init_error_d": t_init_error, "t_selected_error_d": t_errors[0],
            "outlier_ratio": hypotheses[0].outlier_ratio,
            "t_in_p": min(t_errors) < 0.1,
            "rot_in_p": any(np.rad2deg(rotation_error(h.R_obj2cam, R_gt, obj.symmetry))
                            <= CORRECT_ROTATION_DEG for h in hypotheses),
            "best_of_p": any(correct(h.R_obj2cam, h.t_obj2cam_m) for h in hypotheses),
            "selected": correct(hypotheses[0].R_obj2cam, hypotheses[0].t_obj2cam_m),
            "icp": correct(estimate.R_obj2cam, estimate.t_obj2cam_m)}


def run(config: BenchConfig) -> list[dict]:
    """Rows of every target of the configured simulated scenes."""
    pool = object_pool(config)
    network = load_network(weights_path(config.weights))
    database = CodebookDatabase(config.resolved().db_dir)
    for obj in tqdm(pool, desc="codebooks", unit="object"):
        database.ensure(network, obj, config.views, progress=True)
    by_name = {o.name: o for o in pool}
    rows = []
    with PoseEstimator(network, database, replace(config.estimator, icp="after")) as estimator:
        frames = sim_frames(config, pool, {o.name: i + 1 for i, o in enumerate(pool)})
        for frame in tqdm(frames, total=config.scenes, desc="scenes", unit="scene"):
            estimates = estimator.estimate(frame.depth_m, frame.camera,
                                           [(t.name, t.mask) for t in frame.targets])
            rows += [target_row(e, by_name[t.name], t.R_gt, t.t_gt, t.visible)
                     for e, t in zip(estimates, frame.targets)]
    return rows


def format_table(rows: list[dict]) -> str:
    """Per bin: targets, median translation errors (t_init, selected hypothesis), and the
    share (%) passing each stage."""
    lines = ["| visible fraction | targets | t_init error (·d) | selected t error (·d) | "
             "t in P | rot in P | best of P | selected | ICP | ICP broke |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for lo, hi in ((0.1, 1.01), *VISIBILITY_BINS):
        part = [r for r in rows if lo <= r["visible_fraction"] < hi]
        if not part:
            continue
        share = {c: 100 * np.mean([r[c] for r in part]) for c in COLUMNS}
        broke = sum(r["selected"] and not r["icp"] for r in part)
        label = "all" if hi - lo > 0.9 else bin_label(lo, hi)
        lines.append(f"| {label} | {len(part)} | "
                     f"{_median(r['t_init_error_d'] for r in part)} | "
                     f"{_median(r['t_selected_error_d'] for r in part)} | "
                     + " | ".join(f"{share[c]:.0f}" for c in COLUMNS) + f" | {broke} |")
    return "\n".join(lines) + "\n"


def _median(values) -> str:
    finite = [v for v in values if np.isfinite(v)]
    return f"{np.median(finite):.3f}" if finite else "—"


@dataclass(frozen=True)
class StageFailuresConfig:
    clutter: ClutterLevel = field(default="dense", metadata={"help": "clutter preset"})
    scenes: int = field(default=20, metadata={"help": "the benchmark's first N scenes"})
    views: int = field(default=4000, metadata={"help": "codebook viewpoints N"})
    seed: int = field(default=0, metadata={"help": "seed of the scenes"})
    weights: str = field(default=DEFAULT_WEIGHTS, metadata={"help": "shipped name or file"})
    db_dir: str = field(default="", metadata={
        "help": "codebook database (default: the user cache, one folder per N)"})
    out_dir: str = field(default="outputs/stage-failures", metadata={"help": "output folder"})
    doc: str = field(default="", metadata={"help": "also write the table to this file"})
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig, metadata={
        "hide": ("icp",)})  # always ICP after selection
    """The cascade's settings (``--top-p 50`` with K = 50 shows what the whole top-K holds)."""

    def __post_init__(self) -> None:
        check_fields(self)

    def bench(self) -> BenchConfig:
        return BenchConfig(clutter=self.clutter, scenes=self.scenes, views=self.views,
                           seed=self.seed, weights=self.weights, db_dir=self.db_dir,
                           estimator=self.estimator)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ove6d.apps.stage_failures",
                                     description=__doc__.split("\n\n")[0])
    add_config_arguments(parser, StageFailuresConfig)
    args = config_from_args(StageFailuresConfig, parser.parse_args(argv))
    config, estimator = args.bench(), args.estimator
    rows = run(config)
    command = command_line("ove6d.apps.stage_failures", argv)
    text = (f"# Where the cascade fails under occlusion\n\n{args.scenes} seeded "
            f"`{args.clutter}` scenes (the benchmark's, seed {args.seed}), GT visible masks, "
            f"clean depth, targets at least 10 % visible, OVE6D with ICP after selection "
            f"(N={args.views}, K={estimator.topk}, P={estimator.top_p}, up to "
            f"{estimator.top_p_more} when none fits at outlier ratio "
            f"{estimator.more_above_ratio}; location refinement {estimator.location}, "
            f"weights `{args.weights}`). "
            f"Shares (%) of targets that pass each stage (see "
            f"`ove6d/apps/stage_failures.py`). Made by:\n\n```text\n{command}\n```\n\n"
            f"{format_table(rows)}")
    Path(args.out_dir).mkdir(parents=True, exist_ok=True)
    (Path(args.out_dir) / "results.json").write_text(json.dumps(rows, indent=1))
    write_report(text, args.out_dir, "stage_failures.md", args.doc)
    return 0


if __name__ == "__main__":
    sys.exit(main())
