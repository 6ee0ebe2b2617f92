"""``ove6d bench``: the clutter stress benchmark, several methods on the very same frames.

Seeded physical clutter scenes (``envs.scene``; 6-10 unseen objects, LINEMOD camera at
0.5-1.2 m), every object at least 10 % visible a target, optional depth noise and mask
degradation. Methods: OVE6D with the shipped weights, without and with ICP; the same cascade
with the non-learned histogram retrieval; Open3D FPFH + RANSAC + ICP; the centroid
(``t_init``) with the identity rotation + ICP. Metrics as BOP defines them (ADD(-S) at
0.1·d, MSSD and MSPD average recall over BOP's thresholds, VSD with τ = 20 mm, δ = 15 mm at
0.3), overall and per visible-fraction bin, with times per target.

Writes ``results.json``, ``targets.csv``, ``recall_vs_visibility.png``, ``error_cdf.png``
and ``overlay_*.png`` into the output folder and prints a summary table.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from ove6d.camera import Camera
from ove6d.codebook import CodebookDatabase
from ove6d.estimator import EstimatorConfig, PoseEstimator
from ove6d.mesh import surface_samples
from ove6d.metrics import (
    MSPD_THRESHOLDS_PX,
    MSSD_THRESHOLDS,
    add_or_adds_error,
    mspd_error,
    mssd_error,
    recall,
    rotation_error,
    translation_error,
    vsd_error,
)
from ove6d.preprocess import initial_location
from ove6d.pretrained import DEFAULT_WEIGHTS, load_network, weights_path
from ove6d.registration import fpfh_ransac_pose, refine_pose_icp
from ove6d.render import MeshRenderer
from ove6d.visualize import pose_overlay

METHODS = ("ove6d", "ove6d+icp", "histogram", "histogram+icp", "fpfh+ransac+icp",
           "centroid+icp")
VISIBILITY_BINS = ((0.1, 0.3), (0.3, 0.5), (0.5, 0.7), (0.7, 0.9), (0.9, 1.01))
VSD_TAU_M, VSD_DELTA_M, VSD_THRESHOLD = 0.02, 0.015, 0.3


@dataclass(frozen=True)
class BenchConfig:
    out_dir: str = field(default="outputs/bench", metadata={"help": "output folder"})
    db_dir: str = field(default="outputs/codebooks", metadata={"help": "codebook database"})
    weights: str = field(default=DEFAULT_WEIGHTS, metadata={"help": "shipped name or file"})
    objects: str = field(default="test", metadata={
        "help": "test, heldout, or a folder of mesh files (see --units)"})
    units: str = field(default="mm", metadata={"help": "units of the mesh files in a folder"})
    per_family: int = field(default=2, metadata={"help": "procedural objects per family"})
    scenes: int = field(default=50, metadata={"help": "clutter scenes"})
    objects_min: int = field(default=6, metadata={"help": "fewest objects per scene"})
    objects_max: int = field(default=10, metadata={"help": "most objects per scene"})
    min_visible: float = field(default=0.1, metadata={"help": "targets are at least this visible"})
    depth_noise: str = field(default="none", metadata={"help": "none, low, kinect or high"})
    masks: str = field(default="gt", metadata={"help": "gt, mild, moderate or severe"})
    views: int = field(default=4000, metadata={"help": "codebook viewpoints N"})
    topk: int = field(default=50, metadata={"help": "retrieved viewpoints K"})
    top_p: int = field(default=5, metadata={"help": "verified hypotheses P"})
    inplane_search_deg: float = field(default=10.0, metadata={
        "help": "coarse step of OVE6D's in-plane search (0 = the network's angle only)"})
    methods: tuple[str, ...] = field(default=METHODS, metadata={"help": "methods to run"})
    overlays: int = field(default=3, metadata={"help": "frames drawn with poses"})
    seed: int = field(default=0, metadata={"help": "seed of scenes, noise and masks"})
    quick: bool = field(default=False, metadata={
        "help": "smoke preset: 3 scenes of 4-6 objects, 500-view codebooks"})

    def __post_init__(self) -> None:
        unknown = set(self.methods) - set(METHODS)
        if unknown:
            raise ValueError(f"unknown methods {sorted(unknown)}; choose from {METHODS}")

    def resolved(self) -> BenchConfig:
        """The config with the quick preset applied."""
        if not self.quick:
            return self
        return replace(self, scenes=min(self.scenes, 3), objects_min=4, objects_max=6, views=500,
                       quick=False)


def run_bench(config: BenchConfig) -> dict:
    """Run the benchmark; write the outputs; return ``results.json``'s contents."""
    from envs.masks import degrade_mask, mask_degradation
    from envs.scene import ClutterScene, SceneConfig
    from envs.sensor import apply_depth_noise, depth_noise

    config = config.resolved()
    depth_noise(config.depth_noise), mask_degradation(config.masks)  # fail early on bad names
    start = time.perf_counter()
    pool = _object_pool(config)
    network = load_network(weights_path(config.weights))
    database = CodebookDatabase(config.db_dir)
    for obj in tqdm(pool, desc="codebooks", unit="object"):
        database.ensure(network, obj, config.views, progress=True)
    camera = Camera.linemod()
    scene = ClutterScene(pool, SceneConfig(objects_min=config.objects_min,
                                           objects_max=min(config.objects_max, len(pool))), camera)
    estimators = {m: PoseEstimator(network, database, _estimator_config(m, config))
                  for m in config.methods if m in METHODS[:4]}
    by_name = {o.name: o for o in pool}
    surfaces = {o.name: surface_samples(o.mesh) for o in pool}
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    stages: dict[str, list[dict]] = {m: [] for m in config.methods}
    with MeshRenderer([o.mesh for o in pool], camera.width, camera.height) as renderer:
        index = {o.name: i for i, o in enumerate(pool)}
        for s in tqdm(range(config.scenes), desc="bench", unit="scene"):
            rng = np.random.default_rng([config.seed, s])
            scene.reset(rng)
            frame = scene.render()
            depth = apply_depth_noise(frame.depth_m, camera, config.depth_noise, rng)
            keep = [k for k in range(len(scene.objects))
                    if frame.visible_fraction[k] >= config.min_visible]
            names = [scene.objects[k].name for k in keep]
            masks = [degrade_mask(frame.mask_visible(k), config.masks, rng) for k in keep]
            gt_depth = [renderer.render(camera, frame.R_obj2cam[k][None],
                                        frame.t_obj2cam_m[k][None], [index[n]]).depth_m
                        for k, n in zip(keep, names)]
            poses = {m: _run_method(m, estimators.get(m), depth, camera, names, masks,
                                    by_name, surfaces) for m in config.methods}
            for j, (k, name) in enumerate(zip(keep, names)):
                obj, R_gt, t_gt = by_name[name], frame.R_obj2cam[k], frame.t_obj2cam_m[k]
                for method, results in poses.items():
                    R, t, ms, status = results[j]
                    stages[method].append(ms)
                    rows.append(_errors(scene=s, obj=obj, visible=float(frame.visible_fraction[k]),
                                        method=method, R=R, t=t, R_gt=R_gt, t_gt=t_gt,
                                        ms=ms["total"],
                                        status=status, depth=depth, gt_depth=gt_depth[j],
                                        renderer=renderer, index=index[name], camera=camera))
            if s < config.overlays:
                shown = poses.get("ove6d+icp", poses[config.methods[0]])
                cv2.imwrite(str(out / f"overlay_{s}.png"), pose_overlay(
                    depth, camera, renderer,
                    [(index[n], frame.R_obj2cam[k], frame.t_obj2cam_m[k], *shown[j][:2])
                     for j, (k, n) in enumerate(zip(keep, names))]))
    scene.close()
    for estimator in estimators.values():
        estimator.close()
    results = {"config": asdict(config), "weights": network.weights_id,
               "targets": len(rows) // max(len(config.methods), 1),
               "seconds": time.perf_counter() - start,
               "methods": {m: {**_aggregate([r for r in rows if r["method"] == m]),
                               "stage_ms_median": {
                                   k: float(np.median([t.get(k, 0.0) for t in stages[m]]))
                                   for k in sorted({k for t in stages[m] for k in t})}}
                           for m in config.methods}}
    _write(out, rows, results)
    return results


# ---------------------------------------------------------------------- methods
def _estimator_config(method: str, config: BenchConfig) -> EstimatorConfig:
    return EstimatorConfig(views=config.views, topk=config.topk, top_p=config.top_p,
                           inplane_search_deg=config.inplane_search_deg,
                           icp="after" if method.endswith("+icp") else "off",
                           retrieval="histogram" if method.startswith("histogram") else "learned")


def _run_method(method, estimator, depth, camera, names, masks, by_name, surfaces):
    """Per target: (R, t, stage milliseconds with "total", status); R, t None without one."""
    if estimator is not None:
        return [(r.R_obj2cam, r.t_obj2cam_m, r.timings_ms, r.status)
                for r in estimator.estimate(depth, camera, list(zip(names, masks)))]
    out = []
    for name, mask in zip(names, masks):
        start = time.perf_counter()
        obj = by_name[name]
        observed = camera.backproject(depth, mask)
        if len(observed) < 30:
            out.append((None, None, {"total": 1000 * (time.perf_counter() - start)},
                        "too_few_points"))
            continue
        points, normals = surfaces[name]
        if method == "fpfh+ransac+icp":
            R, t = fpfh_ransac_pose(observed, points, normals, voxel_m=0.05 * obj.diameter_m)
        else:  # the centroid estimate t_init with the identity rotation
            R, t = np.eye(3), initial_location(depth, mask, camera)[0]
        R, t = refine_pose_icp(observed, points, normals, R, t,
                               (0.2 * obj.diameter_m, 0.05 * obj.diameter_m),
                               max_shift_m=0.5 * obj.diameter_m)
        out.append((R, t, {"total": 1000 * (time.perf_counter() - start)}, "ok"))
    return out


# ---------------------------------------------------------------------- scoring
def _errors(*, scene, obj, visible, method, R, t, R_gt, t_gt, ms, status, depth, gt_depth,
            renderer, index, camera) -> dict:
    row = {"scene": scene, "object": obj.name, "family": getattr(obj, "family", "user"),
           "visible_fraction": visible, "method": method, "status": status, "ms": ms}
    if R is None:
        return {**row, **{k: float("nan") for k in ("add_d", "mssd_d", "mspd_px", "vsd",
                                                    "rotation_deg", "translation_mm")}}
    points, d = obj.mesh.vertices, obj.diameter_m
    est_depth = renderer.render(camera, R[None], t[None], [index]).depth_m
    return {**row,
            "add_d": add_or_adds_error(R, t, R_gt, t_gt, points, obj.symmetry) / d,
            "mssd_d": mssd_error(R, t, R_gt, t_gt, points, obj.symmetry) / d,
            "mspd_px": mspd_error(R, t, R_gt, t_gt, points, camera.K, obj.symmetry)
            * 640 / camera.width,
            "vsd": vsd_error(depth, est_depth, gt_depth, VSD_DELTA_M, VSD_TAU_M),
            "rotation_deg": float(np.rad2deg(rotation_error(R, R_gt, obj.symmetry))),
            "translation_mm": 1000 * translation_error(t, t_gt)}


def _summary(rows: list[dict]) -> dict:
    if not rows:
        return {"targets": 0}
    column = {k: np.array([r[k] for r in rows], dtype=np.float64)
              for k in ("add_d", "mssd_d", "mspd_px", "vsd", "rotation_deg", "translation_mm",
                        "ms")}
    return {"targets": len(rows), "add_recall": recall(column["add_d"], 0.1),
            "mssd_ar": recall(column["mssd_d"], MSSD_THRESHOLDS),
            "mspd_ar": recall(column["mspd_px"], MSPD_THRESHOLDS_PX),
            "vsd_recall": recall(column["vsd"], VSD_THRESHOLD),
            "rotation_median_deg": float(np.nanmedian(column["rotation_deg"])),
            "translation_median_mm": float(np.nanmedian(column["translation_mm"])),
            "ms_median": float(np.median(column["ms"]))}


def _aggregate(rows: list[dict]) -> dict:
    visible = [r for r in rows if r["visible_fraction"] >= 0.3]
    return {"all": _summary(rows), "visible_0.3": _summary(visible),
            "bins": {f"{lo:.1f}-{min(hi, 1.0):.1f}": _summary(
                [r for r in rows if lo <= r["visible_fraction"] < hi])
                for lo, hi in VISIBILITY_BINS}}


# ---------------------------------------------------------------------- outputs
def _write(out: Path, rows: list[dict], results: dict) -> None:
    (out / "results.json").write_text(json.dumps(results, indent=2))
    with open(out / "targets.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["scene"])
        writer.writeheader()
        writer.writerows(rows)
    _plots(out, rows, results)


def _plots(out: Path, rows: list[dict], results: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(results["methods"])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    centres = [(lo + min(hi, 1.0)) / 2 for lo, hi in VISIBILITY_BINS]
    for m in methods:
        bins = results["methods"][m]["bins"]
        ax.plot(centres, [100 * b.get("add_recall", np.nan) for b in bins.values()], "o-",
                label=m)
    ax.set(xlabel="visible fraction of the target", ylabel="ADD(-S) recall at 0.1·d (%)",
           title="Recall under occlusion", ylim=(0, 100))
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "recall_vs_visibility.png", dpi=120)
    plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for m in methods:
        for ax, key, limit in ((axes[0], "rotation_deg", 180), (axes[1], "translation_mm", 100)):
            values = np.sort(np.nan_to_num([r[key] for r in rows if r["method"] == m],
                                           nan=np.inf))
            if len(values):
                ax.plot(values, np.arange(1, len(values) + 1) / len(values), label=m)
                ax.set_xlim(0, limit)
    axes[0].set(xlabel="rotation error (°, symmetry-aware)", ylabel="fraction of targets")
    axes[1].set(xlabel="translation error (mm)")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(out / "error_cdf.png", dpi=120)
    plt.close(fig)


def _object_pool(config: BenchConfig) -> list:
    from envs.objects.library import SPLITS, load_user_object, make_object, split_keys

    if config.objects in SPLITS:
        return [make_object(f, s) for f, s in split_keys(config.objects, config.per_family)]
    folder = Path(config.objects)
    if not folder.is_dir():
        raise ValueError(f"--objects must be a split {SPLITS} or a folder, got {config.objects!r}")
    files = sorted(p for p in folder.iterdir()
                   if p.suffix.lower() in (".obj", ".ply", ".stl", ".glb", ".off"))
    if not files:
        raise ValueError(f"no mesh files (.obj, .ply, .stl, .glb, .off) in {folder}")
    return [load_user_object(p, units=config.units) for p in files]


def format_summary(results: dict) -> str:
    """The terminal table: per method, all targets and those at least 30 % visible."""
    lines = ["| method | targets | ADD(-S) | ≥30 % visible | MSSD AR | MSPD AR | VSD | rot ° "
             "| trans mm | ms |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for m, agg in results["methods"].items():
        a, v = agg["all"], agg["visible_0.3"]
        if not a.get("targets"):
            continue
        lines.append(f"| {m} | {a['targets']} | {100 * a['add_recall']:.1f} | "
                     f"{100 * v.get('add_recall', np.nan):.1f} | {100 * a['mssd_ar']:.1f} | "
                     f"{100 * a['mspd_ar']:.1f} | {100 * a['vsd_recall']:.1f} | "
                     f"{a['rotation_median_deg']:.1f} | {a['translation_median_mm']:.1f} | "
                     f"{a['ms_median']:.0f} |")
    return "\n".join(lines) + "\n"
