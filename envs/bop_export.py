"""``ove6d export-bop``: seeded clutter scenes written as a BOP dataset.

The scenes are the ones ``ove6d bench`` draws with the same seed, object split and counts
(scene ``s`` from ``np.random.default_rng([seed, s])``), one image per scene, so that
benchmarking the export from disk reproduces the simulated benchmark. Writes ``camera.json``,
``models/`` (PLY in mm, ``models_info.json`` with BOP symmetries), ``test/SCENE/`` with
``scene_camera.json`` (``cam_R_w2c``/``cam_t_w2c``: the table frame as the world),
``scene_gt.json``, ``scene_gt_info.json``, ``depth/`` (uint16 PNG, ``depth_scale`` mm per
unit), ``mask/``, ``mask_visib/`` and optionally ``rgb/``, and ``test_targets_bop19.json``
(objects at least ``min_visible`` visible). The folder appears complete or not at all.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from envs.scene import ClutterLevel, ClutterScene, clutter_config
from ove6d.bop import TARGETS_FILE, bbox_xywh, image_name, model_name, models_info_entry
from ove6d.camera import Camera
from ove6d.config import check_fields
from ove6d.mesh import export_mesh
from ove6d.objects.library import Split, make_object, per_family_for, split_keys


@dataclass(frozen=True)
class ExportConfig:
    out_dir: str = field(default="outputs/bop/ove6dsim", metadata={
        "help": "dataset folder to create (its name is the dataset name: no '_' or '-')"})
    scenes: int = field(default=10, metadata={"help": "clutter scenes (one image each)"})
    seed: int = field(default=0, metadata={"help": "seed of the scenes (as ove6d bench)"})
    objects: Split = field(default="test", metadata={
        "help": "object split"})
    clutter: ClutterLevel = field(default="light", metadata={"help": "clutter preset"})
    per_family: int = field(default=0, metadata={
        "help": "procedural objects per family (0: 2, or enough for the preset's scenes)"})
    objects_min: int = field(default=0, metadata={
        "help": "fewest objects per scene (0: the preset's)"})
    objects_max: int = field(default=0, metadata={
        "help": "most objects per scene (0: the preset's)"})
    min_visible: float = field(default=0.1, metadata={
        "help": "objects at least this visible become targets"})
    depth_scale: float = field(default=0.1, metadata={
        "help": "millimetres per depth PNG unit (0.1: 0.1 mm steps up to 6.5 m)"})
    rgb: bool = field(default=False, metadata={"help": "also write rgb/ images"})
    overwrite: bool = field(default=False, metadata={
        "help": "replace an existing dataset folder (once the new one is complete)"})

    def __post_init__(self) -> None:
        check_fields(self)
        if self.scenes < 1 or min(self.per_family, self.objects_min, self.objects_max) < 0:
            raise ValueError("scenes must be >= 1 and per_family, objects_min, objects_max >= 0")
        clutter_config(self.clutter, self.objects_min, self.objects_max)  # min <= max
        if not self.depth_scale > 0:
            raise ValueError(f"depth_scale must be > 0, got {self.depth_scale}")
        name = Path(self.out_dir).name
        if not name or "_" in name or "-" in name:
            raise ValueError(f"the dataset folder's name is the BOP dataset name and must not "
                             f"contain '_' or '-' (BOP splits result file names on them), "
                             f"got {name!r}")


def export_bop(config: ExportConfig) -> dict:
    """Write the dataset (see the module docstring); return a summary."""
    out = Path(config.out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} exists and is not a folder")
    if out.exists() and any(out.iterdir()) and not config.overwrite:
        raise ValueError(f"{out} exists and is not empty; choose a new folder or --overwrite")
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        summary = _write_dataset(config, partial)
        if out.exists():
            shutil.rmtree(out)
        partial.rename(out)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return summary


def _write_dataset(config: ExportConfig, root: Path) -> dict:
    scene_config = clutter_config(config.clutter, config.objects_min, config.objects_max)
    per_family = per_family_for(config.objects, scene_config.objects_max, config.per_family)
    pool = [make_object(f, s) for f, s in split_keys(config.objects, per_family)]
    obj_ids = {o.name: i + 1 for i, o in enumerate(pool)}
    camera = Camera.linemod()
    _write_json(root / "camera.json", {"cx": camera.cx, "cy": camera.cy,
                                       "depth_scale": config.depth_scale, "fx": camera.fx,
                                       "fy": camera.fy, "height": camera.height,
                                       "width": camera.width})
    for obj in pool:
        export_mesh(obj.mesh, root / "models" / f"{model_name(obj_ids[obj.name])}.ply", units="mm")
    _write_json(root / "models" / "models_info.json",
                {str(obj_ids[o.name]): models_info_entry(o) for o in pool})
    _write_json(root / "models" / "objects.json",  # which procedural object each id is
                {str(obj_ids[o.name]): o.metadata() for o in pool})
    scene = ClutterScene(pool, clutter_config(config.clutter, config.objects_min,
                                              config.objects_max, len(pool)), camera)
    targets = []
    try:
        for s in tqdm(range(config.scenes), desc="export-bop", unit="scene"):
            scene.reset(np.random.default_rng([config.seed, s]))
            frame = scene.render(rgb=config.rgb)
            ids = [obj_ids[o.name] for o in scene.objects]
            targets += [{"im_id": 0, "inst_count": 1, "obj_id": ids[k], "scene_id": s}
                        for k in range(len(ids)) if frame.visible_fraction[k] >= config.min_visible]
            _write_image(root / "test" / f"{s:06d}", 0, frame, ids, config.depth_scale)
    finally:
        scene.close()
    _write_json(root / TARGETS_FILE, targets)
    return {"config": asdict(config), "objects": len(pool), "targets": len(targets)}


def _write_image(folder: Path, im_id: int, frame, obj_ids: list[int], depth_scale: float) -> None:
    """One image's files, merged into the scene's JSON files."""
    for sub in ("depth", "mask", "mask_visib") + (("rgb",) if frame.rgb is not None else ()):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    units = np.round(frame.depth_m.astype(np.float64) * 1000.0 / depth_scale)
    if units.max(initial=0) > np.iinfo(np.uint16).max:
        raise ValueError(f"depth beyond {np.iinfo(np.uint16).max * depth_scale / 1000:.1f} m "
                         f"does not fit uint16 at depth_scale {depth_scale}; raise depth_scale")
    cv2.imwrite(str(folder / "depth" / f"{image_name(im_id)}.png"), units.astype(np.uint16))
    if frame.rgb is not None:
        cv2.imwrite(str(folder / "rgb" / f"{image_name(im_id)}.png"), frame.rgb[..., ::-1])
    R_t2c = frame.R_cam2table.T
    camera = {"cam_K": frame.camera.K.ravel().tolist(), "depth_scale": depth_scale,
              "cam_R_w2c": R_t2c.ravel().tolist(),
              "cam_t_w2c": (-R_t2c @ frame.t_cam2table_m * 1000.0).tolist()}
    gt, info = [], []
    for k, obj_id in enumerate(obj_ids):
        full, visible = frame.masks_full[k], frame.mask_visible(k)
        cv2.imwrite(str(folder / "mask" / f"{image_name(im_id, k)}.png"), 255 * full.astype(np.uint8))
        cv2.imwrite(str(folder / "mask_visib" / f"{image_name(im_id, k)}.png"),
                    255 * visible.astype(np.uint8))
        gt.append({"cam_R_m2c": frame.R_obj2cam[k].ravel().tolist(),
                   "cam_t_m2c": (frame.t_obj2cam_m[k] * 1000.0).tolist(), "obj_id": obj_id})
        info.append({"bbox_obj": [int(x) for x in frame.bbox_obj[k]],
                     "bbox_visib": bbox_xywh(visible),
                     "px_count_all": int(frame.px_count_all[k]),
                     "px_count_valid": int((visible & (frame.depth_m > 0)).sum()),
                     "px_count_visib": int(visible.sum()),
                     "visib_fract": float(frame.visible_fraction[k])})
    for name, entry in (("scene_camera", camera), ("scene_gt", gt), ("scene_gt_info", info)):
        path = folder / f"{name}.json"
        table = json.loads(path.read_text()) if path.is_file() else {}
        table[str(im_id)] = entry
        _write_json(path, table)


def _write_json(path: Path, data) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1))
