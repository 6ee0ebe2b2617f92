"""``ove6d bench``: the clutter stress benchmark, several methods on the very same frames.

Seeded physical clutter scenes (``envs.scene``; 6-10 unseen objects, LINEMOD camera at
0.5-1.2 m), every object at least 10 % visible a target, optional depth noise and mask
degradation. Methods: OVE6D with the shipped weights, without and with ICP; the same cascade
with the non-learned histogram retrieval; Open3D FPFH + RANSAC + ICP; the centroid
(``t_init``) with the identity rotation + ICP. Metrics as BOP'19 defines them: ADD(-S)
recall at 0.1·d; average recalls AR_MSSD, AR_MSPD and AR_VSD over BOP's threshold grids
(VSD on distance images, δ = 15 mm, τ and θ 0.05 … 0.5) and AR, their mean; overall and per
visible-fraction bin, with times per target.

Writes ``results.json``, ``targets.csv``, ``recall_vs_visibility.png``, ``error_cdf.png``
and ``overlay_*.png`` into the output folder and prints a summary table.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from ove6d.bop import BopDataset, results_csv_name, write_results_csv
from ove6d.camera import Camera
from ove6d.codebook import CodebookDatabase
from ove6d.estimator import EstimatorConfig, PoseEstimator
from ove6d.mesh import surface_samples
from ove6d.metrics import (
    MSPD_THRESHOLDS_PX,
    MSSD_THRESHOLDS,
    VSD_THRESHOLDS,
    add_or_adds_error,
    mspd_error,
    mssd_error,
    recall,
    rotation_error,
    translation_error,
    vsd_errors,
)
from ove6d.preprocess import initial_location
from ove6d.pretrained import DEFAULT_WEIGHTS, load_network, weights_path
from ove6d.registration import fpfh_ransac_pose, refine_pose_icp
from ove6d.render import MeshRenderer
from ove6d.visualize import pose_overlay

METHODS = ("ove6d", "ove6d+icp", "histogram", "histogram+icp", "fpfh+ransac+icp",
           "centroid+icp")
VISIBILITY_BINS = ((0.1, 0.3), (0.3, 0.5), (0.5, 0.7), (0.7, 0.9), (0.9, 1.01))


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
    masks: str = field(default="gt", metadata={
        "help": "gt, mild, moderate or severe; with --bop-root also mask_visib (= gt) or a "
                "folder of masks laid out like the split (SCENE/IM_GT.png)"})
    views: int = field(default=4000, metadata={"help": "codebook viewpoints N"})
    topk: int = field(default=50, metadata={"help": "retrieved viewpoints K"})
    top_p: int = field(default=5, metadata={"help": "verified hypotheses P"})
    inplane_search_deg: float = field(default=10.0, metadata={
        "help": "coarse step of OVE6D's in-plane search (0 = the network's angle only)"})
    methods: tuple[str, ...] = field(default=METHODS, metadata={"help": "methods to run"})
    overlays: int = field(default=3, metadata={"help": "frames drawn with poses"})
    seed: int = field(default=0, metadata={"help": "seed of scenes, noise and masks"})
    bop_root: str = field(default="", metadata={
        "help": "evaluate on a BOP dataset in this folder instead of simulated scenes"})
    split: str = field(default="test", metadata={"help": "BOP split folder"})
    bop_models: str = field(default="models", metadata={
        "help": "BOP models folder under the root (T-LESS: models_cad)"})
    bop_camera: str = field(default="camera.json", metadata={
        "help": "BOP camera file under the root (T-LESS: camera_primesense.json)"})
    targets: str = field(default="", metadata={
        "help": "BOP targets JSON (default: ROOT/test_targets_bop19.json, else all instances)"})
    images: int = field(default=0, metadata={"help": "BOP: the first N images only (0 = all)"})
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


@dataclass(frozen=True)
class _Target:
    name: str
    obj_id: int
    mask: np.ndarray
    R_gt: np.ndarray
    t_gt: np.ndarray
    visible: float


@dataclass(frozen=True)
class _Frame:
    scene_id: int
    im_id: int
    depth_m: np.ndarray
    camera: Camera
    targets: list[_Target]


def run_bench(config: BenchConfig) -> dict:
    """Run the benchmark; write the outputs (only once it has finished); return
    ``results.json``'s contents."""
    from envs.masks import MASK_LEVELS, mask_degradation
    from envs.sensor import depth_noise

    config = config.resolved()
    depth_noise(config.depth_noise)  # fail early on bad names
    if not (config.bop_root and config.masks not in MASK_LEVELS):
        mask_degradation(config.masks)
    start = time.perf_counter()
    if config.bop_root:
        dataset = BopDataset(config.bop_root, config.split, config.targets or None,
                             "mask_visib" if config.masks in MASK_LEVELS else config.masks,
                             config.bop_models, config.bop_camera)
        images = dataset.images[: config.images or None]
        obj_ids = sorted({i.obj_id for im in images for i in dataset.instances(*im)})
        pool = [dataset.object_model(i) for i in obj_ids]
        ids = dict(zip((o.name for o in pool), obj_ids))
        size = (int(dataset.camera_info["width"]), int(dataset.camera_info["height"]))
        frames = _bop_frames(dataset, images, config, dict(zip(obj_ids, pool)))
        count = len(images)
        csv_names = {m: results_csv_name(m.replace("+", "-"), dataset.name,
                                         config.split.split("_")[0])  # test_primesense: "test"
                     for m in config.methods}
    else:
        pool = _object_pool(config)
        ids = {o.name: i + 1 for i, o in enumerate(pool)}
        size = (Camera.linemod().width, Camera.linemod().height)
        frames = _sim_frames(config, pool, ids)
        count = config.scenes
    network = load_network(weights_path(config.weights))
    database = CodebookDatabase(config.db_dir)
    for obj in tqdm(pool, desc="codebooks", unit="object"):
        database.ensure(network, obj, config.views, progress=True)
    estimators = {m: PoseEstimator(network, database, _estimator_config(m, config))
                  for m in config.methods if m in METHODS[:4]}
    by_name = {o.name: o for o in pool}
    surfaces = {o.name: surface_samples(o.mesh) for o in pool}
    rows: list[dict] = []
    stages: dict[str, list[dict]] = {m: [] for m in config.methods}
    estimates: dict[str, list[dict]] = {m: [] for m in config.methods}
    overlays: list[np.ndarray] = []
    with MeshRenderer([o.mesh for o in pool], *size) as renderer:
        index = {o.name: i for i, o in enumerate(pool)}
        for f in tqdm(frames, total=count, desc="bench", unit="image"):
            names, masks = [t.name for t in f.targets], [t.mask for t in f.targets]
            gt_depth = [renderer.render(f.camera, t.R_gt[None], t.t_gt[None],
                                        [index[t.name]]).depth_m for t in f.targets]
            poses = {m: _run_method(m, estimators.get(m), f.depth_m, f.camera, names, masks,
                                    by_name, surfaces) for m in config.methods}
            for method, results in poses.items():
                time_s = sum(r[2]["total"] for r in results) / 1000
                estimates[method] += [{"scene_id": f.scene_id, "im_id": f.im_id,
                                       "obj_id": t.obj_id, "score": r[4], "R": r[0], "t_m": r[1],
                                       "time_s": time_s}
                                      for t, r in zip(f.targets, results) if r[0] is not None]
            for j, t in enumerate(f.targets):
                obj = by_name[t.name]
                for method, results in poses.items():
                    R, R_t, ms, status, _ = results[j]
                    stages[method].append(ms)
                    rows.append(_errors(scene=f.scene_id, im_id=f.im_id, obj=obj, visible=t.visible,
                                        method=method, R=R, t=R_t, R_gt=t.R_gt, t_gt=t.t_gt,
                                        ms=ms["total"], status=status, depth=f.depth_m,
                                        gt_depth=gt_depth[j], renderer=renderer,
                                        index=index[t.name], camera=f.camera))
            if len(overlays) < config.overlays:
                shown = poses.get("ove6d+icp", poses[config.methods[0]])
                overlays.append(pose_overlay(f.depth_m, f.camera, renderer, [
                    (index[t.name], t.R_gt, t.t_gt, *shown[j][:2])
                    for j, t in enumerate(f.targets)]))
    for estimator in estimators.values():
        estimator.close()
    results = {"config": asdict(config), "weights": network.weights_id,
               "dataset": (dataset.name if config.bop_root else "simulated clutter"),
               "object_ids": ids,
               "targets": len(rows) // max(len(config.methods), 1),
               "seconds": time.perf_counter() - start,
               "methods": {m: {**_aggregate([r for r in rows if r["method"] == m]),
                               "stage_ms_median": {
                                   k: float(np.median([t.get(k, 0.0) for t in stages[m]]))
                                   for k in sorted({k for t in stages[m] for k in t})}}
                           for m in config.methods}}
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for n, image in enumerate(overlays):
        cv2.imwrite(str(out / f"overlay_{n}.png"), image)
    if config.bop_root:
        for method, rows_m in estimates.items():
            write_results_csv(out / csv_names[method], rows_m)
    _write(out, rows, results)
    return results


def _sim_frames(config: BenchConfig, pool: list, ids: dict[str, int]) -> Iterator[_Frame]:
    """Seeded clutter scenes (scene ``s`` from ``default_rng([seed, s])``), one image each."""
    from envs.masks import degrade_mask
    from envs.scene import ClutterScene, SceneConfig
    from envs.sensor import apply_depth_noise

    camera = Camera.linemod()
    scene = ClutterScene(pool, SceneConfig(objects_min=config.objects_min,
                                           objects_max=min(config.objects_max, len(pool))), camera)
    try:
        for s in range(config.scenes):
            rng = np.random.default_rng([config.seed, s])
            scene.reset(rng)
            frame = scene.render()
            depth = apply_depth_noise(frame.depth_m, camera, config.depth_noise, rng)
            keep = [k for k in range(len(scene.objects))
                    if frame.visible_fraction[k] >= config.min_visible]
            yield _Frame(s, 0, depth, camera, [
                _Target(scene.objects[k].name, ids[scene.objects[k].name],
                        degrade_mask(frame.mask_visible(k), config.masks, rng),
                        frame.R_obj2cam[k], frame.t_obj2cam_m[k], float(frame.visible_fraction[k]))
                for k in keep])
    finally:
        scene.close()


def _bop_frames(dataset: BopDataset, images: list[tuple[int, int]], config: BenchConfig,
                models: dict) -> Iterator[_Frame]:
    """The dataset's images with their targets; depth noise and mask degradation as
    configured (seeded per image)."""
    from envs.masks import MASK_LEVELS, degrade_mask
    from envs.sensor import apply_depth_noise

    level = config.masks if config.masks in MASK_LEVELS else "gt"
    for scene_id, im_id in images:
        rng = np.random.default_rng([config.seed, scene_id, im_id])
        camera = dataset.camera(scene_id, im_id)
        depth = dataset.depth_m(scene_id, im_id)
        if depth.shape != camera.shape:
            raise ValueError(f"{dataset.split_dir / f'{scene_id:06d}'}/depth/{im_id:06d}.png: "
                             f"shape {depth.shape}, camera.json says {camera.shape}")
        depth = apply_depth_noise(depth, camera, config.depth_noise, rng)
        targets = [_Target(models[i.obj_id].name, i.obj_id,
                           degrade_mask(dataset.mask(i), level, rng), i.R_m2c, i.t_m2c_m,
                           i.visib_fract)
                   for i in dataset.instances(scene_id, im_id)
                   if i.visib_fract >= config.min_visible]
        yield _Frame(scene_id, im_id, depth, camera, targets)


# ---------------------------------------------------------------------- methods
def _estimator_config(method: str, config: BenchConfig) -> EstimatorConfig:
    return EstimatorConfig(views=config.views, topk=config.topk, top_p=config.top_p,
                           inplane_search_deg=config.inplane_search_deg,
                           icp="after" if method.endswith("+icp") else "off",
                           retrieval="histogram" if method.startswith("histogram") else "learned")


def _run_method(method, estimator, depth, camera, names, masks, by_name, surfaces):
    """Per target: (R, t, stage milliseconds with "total", status, score); R, t None without
    one. The peers' score is 1 (they rank nothing)."""
    if estimator is not None:
        return [(r.R_obj2cam, r.t_obj2cam_m, r.timings_ms, r.status, r.score)
                for r in estimator.estimate(depth, camera, list(zip(names, masks)))]
    out = []
    for name, mask in zip(names, masks):
        start = time.perf_counter()
        obj = by_name[name]
        observed = camera.backproject(depth, mask)
        if len(observed) < 30:
            out.append((None, None, {"total": 1000 * (time.perf_counter() - start)},
                        "too_few_points", 0.0))
            continue
        points, normals = surfaces[name]
        if method == "fpfh+ransac+icp":
            R, t = fpfh_ransac_pose(observed, points, normals, voxel_m=0.05 * obj.diameter_m)
        else:  # the centroid estimate t_init with the identity rotation
            R, t = np.eye(3), initial_location(depth, mask, camera)[0]
        R, t = refine_pose_icp(observed, points, normals, R, t,
                               (0.2 * obj.diameter_m, 0.05 * obj.diameter_m),
                               max_shift_m=0.5 * obj.diameter_m)
        out.append((R, t, {"total": 1000 * (time.perf_counter() - start)}, "ok", 1.0))
    return out


# ---------------------------------------------------------------------- scoring
def _errors(*, scene, im_id, obj, visible, method, R, t, R_gt, t_gt, ms, status, depth, gt_depth,
            renderer, index, camera) -> dict:
    row = {"scene": scene, "im_id": im_id, "object": obj.name, "family": getattr(obj, "family", "user"),
           "visible_fraction": visible, "method": method, "status": status, "ms": ms}
    if R is None:
        return {**row, **{k: float("nan") for k in ("add_d", "mssd_d", "mspd_px", "vsd_ar",
                                                    "rotation_deg", "translation_mm")}}
    points, d = obj.mesh.vertices, obj.diameter_m
    est_depth = renderer.render(camera, R[None], t[None], [index]).depth_m
    return {**row,
            "add_d": add_or_adds_error(R, t, R_gt, t_gt, points, obj.symmetry) / d,
            "mssd_d": mssd_error(R, t, R_gt, t_gt, points, obj.symmetry) / d,
            "mspd_px": mspd_error(R, t, R_gt, t_gt, points, camera.K, obj.symmetry)
            * 640 / camera.width,
            # this target's share of AR_VSD: recall over the τ × θ grid
            "vsd_ar": recall(vsd_errors(depth, est_depth, gt_depth, camera.K, d)[None],
                             VSD_THRESHOLDS),
            "rotation_deg": float(np.rad2deg(rotation_error(R, R_gt, obj.symmetry))),
            "translation_mm": 1000 * translation_error(t, t_gt)}


def _summary(rows: list[dict]) -> dict:
    if not rows:
        return {"targets": 0}
    column = {k: np.array([r[k] for r in rows], dtype=np.float64)
              for k in ("add_d", "mssd_d", "mspd_px", "vsd_ar", "rotation_deg", "translation_mm",
                        "ms")}
    ar = {"ar_vsd": float(np.nan_to_num(column["vsd_ar"], nan=0.0).mean()),
          "ar_mssd": recall(column["mssd_d"], MSSD_THRESHOLDS),
          "ar_mspd": recall(column["mspd_px"], MSPD_THRESHOLDS_PX)}
    return {"targets": len(rows), "add_recall": recall(column["add_d"], 0.1), **ar,
            "ar": float(np.mean(list(ar.values()))),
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
    lines = ["| method | targets | ADD(-S) | ≥30 % visible | AR | AR_VSD | AR_MSSD | AR_MSPD "
             "| rot ° | trans mm | ms |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for m, agg in results["methods"].items():
        a, v = agg["all"], agg["visible_0.3"]
        if not a.get("targets"):
            continue
        lines.append(f"| {m} | {a['targets']} | {100 * a['add_recall']:.1f} | "
                     f"{100 * v.get('add_recall', np.nan):.1f} | {100 * a['ar']:.1f} | "
                     f"{100 * a['ar_vsd']:.1f} | {100 * a['ar_mssd']:.1f} | "
                     f"{100 * a['ar_mspd']:.1f} | "
                     f"{a['rotation_median_deg']:.1f} | {a['translation_median_mm']:.1f} | "
                     f"{a['ms_median']:.0f} |")
    return "\n".join(lines) + "\n"
