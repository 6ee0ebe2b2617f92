"""Benchmark of codebooks and the estimator on this machine.

``python -m ove6d.apps.estimator_profile`` prints and writes (``results.json`` in ``--out-dir``):

- codebook build time per object (N=4000 by default) and size on disk;
- resident memory of a process with a 20-object database open for queries, before and after
  querying one object (memory-mapped codebooks must not cost memory until queried);
- estimation time per object by stage, and ADD(-S) recall at 0.1·d, for the cascade variants
  on the same physical clutter scenes (``envs.scene``, LINEMOD camera, GT visible masks, no
  noise, objects at least 10 % visible): the paper's cascade (network in-plane angle and
  verification) and ours (crop-space in-plane search, depth verification), each without ICP
  and with ICP after selection (and before selection for ours).

Codebooks are stored in ``--db-dir`` and reused by later runs (build times are then read from
their ``meta.json``). Machines are shared: compare the variants' ratios within one run.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from envs.scene import ClutterScene, SceneConfig
from ove6d.apps.reports import write_results
from ove6d.cache import resolve_codebook_dir
from ove6d.camera import Camera
from ove6d.codebook_db import CodebookDatabase
from ove6d.estimator import STAGES, EstimatorConfig, PoseEstimator
from ove6d.metrics import add_or_adds_error
from ove6d.objects.library import make_object, split_keys
from ove6d.pretrained import load_pretrained

VARIANTS = {
    "paper": EstimatorConfig(inplane_search_deg=0.0, verification="network"),
    "paper+icp": EstimatorConfig(inplane_search_deg=0.0, verification="network", icp="after"),
    "ours": EstimatorConfig(),
    "ours+icp-before": EstimatorConfig(icp="before"),
    "ours+icp": EstimatorConfig(icp="after"),
}

_RSS_PROBE = """
import json, sys
import numpy as np
from ove6d.codebook_db import CodebookDatabase
from ove6d.estimator import PoseEstimator
from ove6d.pretrained import load_pretrained

def rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024

db = CodebookDatabase(sys.argv[1])
estimator = PoseEstimator(load_pretrained(), db)
base = rss_mb()
ids = [m["object_id"] for m in db.list()]
for object_id in ids:
    estimator.codebook(object_id)
opened = rss_mb()
codebook = estimator.codebook(ids[0])
top = np.arange(50)  # what one query reads: its top-K rows
terms = codebook.inplane_terms[top].astype("float32")
images = codebook.crops.rows(top)
similarity = codebook.embeddings @ codebook.embeddings[0]
queried = rss_mb()
print(json.dumps({"objects": len(ids), "base_mb": base, "opened_mb": opened,
                  "queried_mb": queried}))
"""


def _folder_mb(folder: Path) -> float:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) / 2**20


def bench_codebooks(db: CodebookDatabase, objects: list, views: int) -> dict:
    network = load_pretrained()
    for obj in tqdm(objects, desc=f"codebooks (N={views})", unit="object"):
        db.ensure(network, obj, views, progress=True)
    metas = {m["object_id"]: m for m in db.list()}
    seconds = [metas[o.name]["build_seconds"] for o in objects]
    sizes = [_folder_mb(db.folder(o.name)) for o in objects]
    return {"views": views, "objects": len(objects), "build_seconds_mean": float(np.mean(seconds)),
            "build_seconds_max": float(np.max(seconds)), "disk_mb_per_object": float(np.mean(sizes))}


def bench_memory(db: CodebookDatabase) -> dict:
    """RSS of a fresh process with the database open (own process: a clean measurement)."""
    out = subprocess.run([sys.executable, "-c", _RSS_PROBE, str(db.root)], check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def bench_estimation(db: CodebookDatabase, objects: list, scenes: int, per_scene: int,
                     seed: int, min_visible: float = 0.1) -> dict:

    network = load_pretrained()
    by_name = {o.name: o for o in objects}
    frames = []
    scene = ClutterScene(objects, SceneConfig(objects_min=per_scene, objects_max=per_scene),
                         Camera.linemod())
    for s in range(scenes):
        scene.reset(np.random.default_rng([seed, s]))
        frame = scene.render()
        targets = [(o.name, frame.mask_visible(k)) for k, o in enumerate(scene.objects)
                   if frame.visible_fraction[k] >= min_visible]
        keep = [k for k in range(len(scene.objects)) if frame.visible_fraction[k] >= min_visible]
        frames.append((frame.depth_m, targets, frame.R_obj2cam[keep], frame.t_obj2cam_m[keep]))
    scene.close()
    camera = Camera.linemod()
    results = {}
    for name, config in VARIANTS.items():
        timings = {stage: [] for stage in (*STAGES, "total")}
        hits = []
        with PoseEstimator(network, db, config) as estimator:
            estimator.prepare([o.name for o in objects])
            for depth, targets, R, t in tqdm(frames, desc=name, unit="scene"):
                for i, estimate in enumerate(estimator.estimate(depth, camera, targets)):
                    obj = by_name[estimate.object_id]
                    for stage in timings:
                        timings[stage].append(estimate.timings_ms.get(stage, 0.0))
                    hits.append(estimate.has_pose and add_or_adds_error(
                        estimate.R_obj2cam, estimate.t_obj2cam_m, R[i], t[i], obj.mesh.vertices,
                        obj.symmetry) < 0.1 * obj.diameter_m)
        results[name] = {"targets": len(hits), "add_recall": float(np.mean(hits)),
                         "ms_median": {k: float(np.median(v)) for k, v in timings.items()}}
    return results


def format_report(report: dict) -> str:
    cb, mem = report["codebooks"], report["memory"]
    lines = [f"- codebook (N={cb['views']}, {cb['objects']} objects): build "
             f"{cb['build_seconds_mean']:.1f} s mean, {cb['build_seconds_max']:.1f} s max; "
             f"{cb['disk_mb_per_object']:.1f} MB on disk per object",
             f"- resident memory, {mem['objects']}-object database: {mem['base_mb']:.0f} MB "
             f"(estimator ready) -> {mem['opened_mb']:.0f} MB (all codebooks opened) -> "
             f"{mem['queried_mb']:.0f} MB (one object queried)", "",
             "| variant | targets | ADD(-S) recall | " + " | ".join(STAGES) + " | total ms |",
             "| --- | ---: | ---: | " + " | ".join("---:" for _ in STAGES) + " | ---: |"]
    for name, r in report["estimation"].items():
        ms = r["ms_median"]
        lines.append(f"| {name} | {r['targets']} | {100 * r['add_recall']:.0f} % | "
                     + " | ".join(f"{ms[s]:.1f}" for s in STAGES) + f" | {ms['total']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ove6d.apps.estimator_profile",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--db-dir", default="",
                        help="codebook database (shared with the demo and the benchmark)")
    parser.add_argument("--out-dir", default="outputs/bench-estimator")
    parser.add_argument("--views", type=int, default=4000, help="codebook viewpoints N")
    parser.add_argument("--per-family", type=int, default=2,
                        help="test-split objects per family in the database (10 families)")
    parser.add_argument("--scenes", type=int, default=5, help="clutter scenes to estimate")
    parser.add_argument("--objects-max", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    objects = [make_object(f, s) for f, s in split_keys("test", args.per_family)]
    db = CodebookDatabase(resolve_codebook_dir(args.db_dir, args.views))
    report = {"codebooks": bench_codebooks(db, objects, args.views), "memory": bench_memory(db),
              "estimation": bench_estimation(db, objects, args.scenes, args.objects_max,
                                             args.seed)}
    write_results(report, format_report(report), args.out_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
