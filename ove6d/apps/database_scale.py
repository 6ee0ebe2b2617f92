"""How a codebook database scales: disk, opening time, memory and time per query of a large
database against a small one holding the same queried objects.

``python -m ove6d.apps.database_scale --db-dir DB`` on a database built with, for example,
``ove6d codebook add --db-dir DB --pool test --per-family 100`` (1000 objects):

- disk: the database's size, per object;
- opening, in a fresh process: every codebook opened (an estimator ready for any of them),
  the seconds and the resident memory before and after;
- queries: seeded clutter scenes of ``--small`` of the database's procedural objects (spread
  over its sorted ids: one a family in a whole pool), estimated by an estimator over a
  database of just those objects (hard links to the same codebook files) and by one over
  every object of ``DB`` (every codebook opened, its renderer as full as
  ``renderer_objects`` lets it be), frame by frame in turns so that the machine's noise hits
  both alike.

Writes ``results.json`` and ``table.md`` to ``--out-dir``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from envs.scene import ClutterScene, SceneConfig
from ove6d.apps.clutter_bench.scoring import time_summary
from ove6d.apps.reports import write_results
from ove6d.camera import Camera
from ove6d.codebook_db import CodebookDatabase
from ove6d.estimator import PoseEstimator
from ove6d.metrics import add_or_adds_error
from ove6d.objects.library import make_object, object_key
from ove6d.pretrained import load_pretrained

_OPEN_PROBE = """
import json, sys, time
t0 = time.perf_counter()
from ove6d.codebook_db import CodebookDatabase
from ove6d.estimator import PoseEstimator
from ove6d.pretrained import load_pretrained

def rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024

estimator = PoseEstimator(load_pretrained(), CodebookDatabase(sys.argv[1]))
ids = json.loads(sys.argv[2])
base, start = rss_mb(), time.perf_counter()
for object_id in ids:
    estimator.codebook(object_id)
opened_s, opened = time.perf_counter() - start, rss_mb()
start = time.perf_counter()
estimator.prepare(ids)
print(json.dumps({"objects": len(ids), "open_s": opened_s, "base_mb": base,
                  "opened_mb": opened, "renderer_s": time.perf_counter() - start,
                  "rendered": len(estimator.rendered_object_ids), "prepared_mb": rss_mb()}))
"""


def disk_usage(db: CodebookDatabase, ids: list[str]) -> dict:
    sizes = [sum(p.stat().st_size for p in db.folder(i).rglob("*") if p.is_file()) for i in ids]
    return {"objects": len(ids), "total_gb": sum(sizes) / 1e9,
            "mb_per_object": float(np.mean(sizes)) / 1e6,
            "mb_per_object_max": float(np.max(sizes)) / 1e6}


def open_all(db: CodebookDatabase, ids: list[str]) -> dict:
    """Opening time and memory in a fresh process (nothing cached in this one)."""
    done = subprocess.run([sys.executable, "-c", _OPEN_PROBE, str(db.root), json.dumps(ids)],
                          check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def query_times(db: CodebookDatabase, ids: list[str], small: int, scenes: int, seed: int
                ) -> dict:
    """Per-object estimation time and ADD(-S) recall, small database vs all of ``db``."""
    keys = [key for key in map(object_key, ids) if key is not None]
    if len(keys) < small:
        raise ValueError(f"{db.root} holds {len(keys)} procedural objects (FAMILY-SEED ids), "
                         f"the scenes need {small}: build a pool (ove6d codebook add --pool)")
    objects = [make_object(*keys[i]) for i in np.linspace(0, len(keys) - 1, small).astype(int)]
    camera = Camera.linemod()
    scene = ClutterScene(objects, SceneConfig(objects_min=min(4, small),
                                              objects_max=min(8, small)), camera)
    network = load_pretrained()
    by_name = {o.name: o for o in objects}
    with tempfile.TemporaryDirectory() as tmp:
        small_db = _linked_database(db, [o.name for o in objects], Path(tmp))
        runs = {"small": PoseEstimator(network, small_db), "large": PoseEstimator(network, db)}
        runs["small"].prepare([o.name for o in objects])
        runs["large"].prepare(ids)
        ms: dict[str, list[float]] = {k: [] for k in runs}
        hits: dict[str, list[bool]] = {k: [] for k in runs}
        try:
            for s in tqdm(range(scenes), desc="queries", unit="scene"):
                scene.reset(np.random.default_rng([seed, s]))
                frame = scene.render()
                keep = [k for k in range(len(scene.objects)) if frame.visible_fraction[k] >= 0.1]
                targets = [(scene.objects[k].name, frame.mask_visible(k)) for k in keep]
                for name in (("small", "large") if s % 2 == 0 else ("large", "small")):
                    estimates = runs[name].estimate(frame.depth_m, camera, targets)
                    for k, estimate in zip(keep, estimates):
                        obj = by_name[estimate.object_id]
                        ms[name].append(estimate.timings_ms["total"])
                        hits[name].append(estimate.has_pose and add_or_adds_error(
                            estimate.R_obj2cam, estimate.t_obj2cam_m, frame.R_obj2cam[k],
                            frame.t_obj2cam_m[k], obj.mesh.vertices, obj.symmetry)
                            < 0.1 * obj.diameter_m)
        finally:
            scene.close()
            for estimator in runs.values():
                estimator.close()
    return {name: {"objects": len(objects) if name == "small" else len(ids),
                   "targets": len(ms[name]), **time_summary(np.array(ms[name])),
                   "add_recall": float(np.mean(hits[name]))} for name in runs}


def _linked_database(db: CodebookDatabase, ids: list[str], root: Path) -> CodebookDatabase:
    """A database of ``ids`` whose files are hard links to ``db``'s (the very same codebooks)."""
    for object_id in ids:
        source = db.version(object_id)
        target = root / object_id / source.name
        target.mkdir(parents=True)
        for path in source.iterdir():
            os.link(path, target / path.name)
        (root / object_id / "CURRENT").write_text(source.name + "\n")
    return CodebookDatabase(root)


def format_report(report: dict) -> str:
    disk, opened, q = report["disk"], report["opening"], report["queries"]
    ratios = {k: q["large"][f"ms_{k}"] / q["small"][f"ms_{k}"] for k in ("median", "mean", "p90")}
    return "\n".join([
        f"- disk: {disk['total_gb']:.2f} GB for {disk['objects']} objects "
        f"({disk['mb_per_object']:.1f} MB each, at most {disk['mb_per_object_max']:.1f} MB)",
        f"- opening every codebook: {opened['open_s']:.2f} s "
        f"({1000 * opened['open_s'] / opened['objects']:.2f} ms each); resident memory "
        f"{opened['base_mb']:.0f} MB -> {opened['opened_mb']:.0f} MB; renderer of "
        f"{opened['rendered']} objects {opened['renderer_s']:.1f} s -> "
        f"{opened['prepared_mb']:.0f} MB",
        "", "| database | objects | targets | ms per object: median / mean / p90 | ADD(-S) |",
        "| --- | ---: | ---: | ---: | ---: |",
        *(f"| {name} | {r['objects']} | {r['targets']} | {r['ms_median']:.1f} / "
          f"{r['ms_mean']:.1f} / {r['ms_p90']:.1f} | {100 * r['add_recall']:.1f} % |"
          for name, r in q.items()),
        "", "time per query, large / small: " + ", ".join(
            f"{k} {v:.3f}" for k, v in ratios.items()), ""])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ove6d.apps.database_scale",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--db-dir", required=True, help="the large codebook database")
    parser.add_argument("--small", type=int, default=10,
                        help="objects of the small database (spread over the large one's)")
    parser.add_argument("--scenes", type=int, default=20, help="clutter scenes queried")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out-dir", default="outputs/database-scale")
    args = parser.parse_args(argv)
    if not 2 <= args.small <= 20 or args.scenes < 1:
        parser.error("--small must be 2..20 and --scenes >= 1")
    db = CodebookDatabase(args.db_dir)
    weights = load_pretrained().weights_id
    ids = [m["object_id"] for m in db.list() if m["weights_id"] == weights]
    if not ids:
        parser.error(f"{args.db_dir} holds no codebook of the shipped weights")
    start = time.perf_counter()
    report = {"disk": disk_usage(db, ids), "opening": open_all(db, ids),
              "queries": query_times(db, ids, args.small, args.scenes, args.seed)}
    report["seconds"] = time.perf_counter() - start
    write_results(report, format_report(report), args.out_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
