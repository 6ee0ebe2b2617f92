"""The BOP format: read and check a dataset on disk, the files a writer needs, and the results
CSV (https://bop.felk.cvut.cz, "Format of the datasets" and "Format of results").

Layout read: ``ROOT/camera.json``, ``ROOT/models/models_info.json`` and ``obj_XXXXXX.ply``
(other camera files and models folders by name, as T-LESS needs),
``ROOT/SPLIT/SCENE/{scene_camera,scene_gt,scene_gt_info}.json``, ``depth/IM.png``,
``mask_visib/IM_GT.png`` (or another masks folder of that layout), and optionally
``ROOT/test_targets_bop19.json``.

Convention: BOP stores model-to-camera poses, ``cam_R_m2c`` row-major, ``cam_t_m2c`` in mm;
depth PNGs are uint16 and ``value × depth_scale`` is millimetres; models are PLY in mm.
Everything returned here is in metres and OpenCV camera axes, as in the rest of ``ove6d``.
Every malformed input raises ``ValueError`` naming the file and the entry.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from ove6d.camera import Camera
from ove6d.mesh import ObjectModel, load_mesh
from ove6d.symmetry import Symmetry

TARGETS_FILE = "test_targets_bop19.json"
MM = 0.001


def read_json(path: Path, what: str):
    """JSON content of ``path``; ValueError naming the file when missing or malformed."""
    if not path.is_file():
        raise ValueError(f"{path}: missing ({what})")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path}: malformed JSON ({error})") from error


def image_name(im_id: int, gt_index: int | None = None) -> str:
    """BOP file stem: ``000012`` or ``000012_000003``."""
    return f"{im_id:06d}" if gt_index is None else f"{im_id:06d}_{gt_index:06d}"


def model_name(obj_id: int) -> str:
    return f"obj_{obj_id:06d}"


def bbox_xywh(mask: np.ndarray, offset_px: tuple[int, int] = (0, 0)) -> list[int]:
    """BOP box ``[x, y, width, height]`` of a mask (H, W) bool, as the BOP toolkit's
    ``calc_2d_bbox``: width = max x − min x (not + 1); ``offset_px`` (x, y) is subtracted
    (a mask rendered on an enlarged canvas); ``[-1, -1, -1, -1]`` when the mask is empty."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return [-1, -1, -1, -1]
    x0, y0 = int(xs.min()) - offset_px[0], int(ys.min()) - offset_px[1]
    return [x0, y0, int(xs.max() - xs.min()), int(ys.max() - ys.min())]


def symmetry_from_bop(info: dict, where: str) -> Symmetry:
    """Our :class:`Symmetry` from a ``models_info.json`` entry, translations kept
    (:meth:`Symmetry.from_bop`); ValueError naming ``where`` when malformed."""
    try:
        return Symmetry.from_bop(info)
    except ValueError as error:
        raise ValueError(f"{where}: {error}") from error


def models_info_entry(obj: ObjectModel) -> dict:
    """The ``models_info.json`` entry of an object (mm)."""
    lo, hi = obj.mesh.bounds / MM
    return {"diameter": obj.diameter_m / MM, "min_x": lo[0], "min_y": lo[1], "min_z": lo[2],
            "size_x": hi[0] - lo[0], "size_y": hi[1] - lo[1], "size_z": hi[2] - lo[2],
            **obj.symmetry.to_bop()}


@dataclass(frozen=True)
class BopInstance:
    """One annotated object instance in one image (poses model-to-camera, metres)."""

    scene_id: int
    im_id: int
    gt_index: int
    obj_id: int
    R_m2c: np.ndarray
    t_m2c_m: np.ndarray
    visib_fract: float


class BopDataset:
    """A BOP dataset split on disk (see the module docstring).

    Args:
        root: the dataset folder (holding ``models/`` and ``SPLIT/``).
        split: the split folder, e.g. ``test``.
        targets: a targets JSON (default: ``ROOT/test_targets_bop19.json`` if present, else
            every annotated instance).
        masks: ``mask_visib`` (the dataset's visible GT masks) or a folder laid out like
            ``ROOT/SPLIT`` with ``SCENE/IM_GT.png`` masks (e.g. from a segmenter).
        models: the models folder under ``root`` (T-LESS: ``models_cad``).
        camera: the camera file under ``root`` (T-LESS: ``camera_primesense.json``).
    """

    def __init__(self, root: str | Path, split: str = "test", targets: str | Path | None = None,
                 masks: str = "mask_visib", models: str = "models",
                 camera: str = "camera.json") -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise ValueError(f"{self.root}: BOP root folder not found")
        self.split = split
        self.split_dir = self.root / split
        if not self.split_dir.is_dir():
            raise ValueError(f"{self.split_dir}: split folder not found")
        self.name = self.root.resolve().name
        self.masks = masks
        if masks != "mask_visib" and not Path(masks).is_dir():
            raise ValueError(f"masks must be 'mask_visib' or a folder, got {masks!r}")
        self.camera_info = read_json(self.root / camera, "camera intrinsics")
        self.models_dir = self.root / models
        info_path = self.models_dir / "models_info.json"
        raw = read_json(info_path, "object models")
        try:
            self.models_info = {int(k): v for k, v in raw.items()}
        except (AttributeError, ValueError) as error:
            raise ValueError(f"{info_path}: keys must be object ids ({error})") from error
        targets_path = Path(targets) if targets else self.root / TARGETS_FILE
        self.targets_path = targets_path if (targets or targets_path.is_file()) else None
        self._scene_files: dict[int, dict] = {}

    # ------------------------------------------------------------------ objects
    def object_ids(self) -> list[int]:
        return sorted(self.models_info)

    def object_model(self, obj_id: int) -> ObjectModel:
        """The model of ``obj_id`` in metres, in its own frame (BOP poses refer to it)."""
        if obj_id not in self.models_info:
            raise ValueError(f"{self.models_dir / 'models_info.json'}: no object {obj_id}")
        path = self.models_dir / f"{model_name(obj_id)}.ply"
        if not path.is_file():
            raise ValueError(f"{path}: missing (model of object {obj_id})")
        symmetry = symmetry_from_bop(self.models_info[obj_id], f"models_info.json, object {obj_id}")
        return ObjectModel(f"{self.name}-{model_name(obj_id)}",
                           load_mesh(path, units="mm", center=False), symmetry)

    # ------------------------------------------------------------------ images and targets
    @cached_property
    def images(self) -> list[tuple[int, int]]:
        """(scene_id, im_id) of the images to evaluate, sorted."""
        if self.targets_path is not None:
            return sorted({(t["scene_id"], t["im_id"]) for t in self._target_list})
        out = []
        for folder in sorted(p for p in self.split_dir.iterdir() if p.is_dir()):
            if not folder.name.isdigit():
                continue
            out += [(int(folder.name), int(k)) for k in self._scene(int(folder.name))["gt"]]
        return sorted(out)

    def instances(self, scene_id: int, im_id: int) -> list[BopInstance]:
        """Annotated instances to estimate in an image: all of them, or per target entry its
        ``inst_count`` most visible instances of ``obj_id``."""
        files = self._scene(scene_id)
        where = f"{self.split_dir / f'{scene_id:06d}'}"
        gt = _entry(files["gt"], im_id, f"{where}/scene_gt.json")
        info = _entry(files["gt_info"], im_id, f"{where}/scene_gt_info.json")
        if len(info) != len(gt):
            raise ValueError(f"{where}/scene_gt_info.json: image {im_id} has {len(info)} entries, "
                             f"scene_gt.json {len(gt)}")
        out = []
        for index, (g, i) in enumerate(zip(gt, info)):
            entry = f"{where}/scene_gt.json, image {im_id}, instance {index}"
            try:
                obj_id = int(g["obj_id"])
                R = np.asarray(g["cam_R_m2c"], dtype=np.float64).reshape(3, 3)
                t = np.asarray(g["cam_t_m2c"], dtype=np.float64).reshape(3) * MM
                visib = float(i["visib_fract"])
            except (KeyError, TypeError, ValueError) as error:
                raise ValueError(f"{entry}: malformed ({error!r})") from error
            if obj_id not in self.models_info:
                raise ValueError(f"{entry}: object {obj_id} has no model in models_info.json")
            out.append(BopInstance(scene_id, im_id, index, obj_id, R, t, visib))
        if self.targets_path is None:
            return out
        chosen = []
        for target in self._target_list:
            if (target["scene_id"], target["im_id"]) != (scene_id, im_id):
                continue
            same = sorted((x for x in out if x.obj_id == target["obj_id"]),
                          key=lambda x: -x.visib_fract)
            chosen += same[: target.get("inst_count", 1)]
        return sorted(chosen, key=lambda x: x.gt_index)

    def camera(self, scene_id: int, im_id: int) -> Camera:
        """Intrinsics of an image (``cam_K``) at the dataset's image size."""
        where = f"{self.split_dir / f'{scene_id:06d}'}/scene_camera.json, image {im_id}"
        entry = _entry(self._scene(scene_id)["camera"], im_id, where)
        try:
            K = np.asarray(entry["cam_K"], dtype=np.float64).reshape(3, 3)
            return Camera.from_K(K, int(self.camera_info["width"]),
                                 int(self.camera_info["height"]))
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"{where}: bad intrinsics ({error!r})") from error

    def depth_m(self, scene_id: int, im_id: int) -> np.ndarray:
        """(H, W) float32 depth in metres (``depth_scale`` of the image, else camera.json)."""
        where = f"{self.split_dir / f'{scene_id:06d}'}/scene_camera.json, image {im_id}"
        entry = _entry(self._scene(scene_id)["camera"], im_id, where)
        scale = entry.get("depth_scale", self.camera_info.get("depth_scale", 1.0))
        path = self.split_dir / f"{scene_id:06d}" / "depth" / f"{image_name(im_id)}.png"
        depth = _read_png(path, "depth")
        if depth.dtype != np.uint16 or depth.ndim != 2:
            raise ValueError(f"{path}: depth must be a single-channel uint16 PNG, got "
                             f"{depth.dtype} {depth.shape}")
        return (depth.astype(np.float64) * float(scale) * MM).astype(np.float32)

    def mask(self, instance: BopInstance) -> np.ndarray:
        """(H, W) bool mask of an instance from the chosen masks folder."""
        folder = (self.split_dir / f"{instance.scene_id:06d}" / "mask_visib"
                  if self.masks == "mask_visib" else Path(self.masks) / f"{instance.scene_id:06d}")
        path = folder / f"{image_name(instance.im_id, instance.gt_index)}.png"
        mask = _read_png(path, "mask")
        if mask.ndim != 2:
            raise ValueError(f"{path}: mask must be a single-channel PNG, got shape {mask.shape}")
        return mask > 0

    # ------------------------------------------------------------------ internals
    def _scene(self, scene_id: int) -> dict:
        if scene_id not in self._scene_files:
            folder = self.split_dir / f"{scene_id:06d}"
            if not folder.is_dir():
                raise ValueError(f"{folder}: scene folder not found")
            self._scene_files[scene_id] = {
                key: _by_image(read_json(folder / f"scene_{key_file}.json", key_file),
                               folder / f"scene_{key_file}.json")
                for key, key_file in (("camera", "camera"), ("gt", "gt"), ("gt_info", "gt_info"))}
        return self._scene_files[scene_id]

    @cached_property
    def _target_list(self) -> list[dict]:
        data = read_json(self.targets_path, "targets")
        if not isinstance(data, list):
            raise ValueError(f"{self.targets_path}: expected a list of targets")
        for n, t in enumerate(data):
            if not (isinstance(t, dict) and all(isinstance(t.get(k), int)
                                                for k in ("scene_id", "im_id", "obj_id"))):
                raise ValueError(f"{self.targets_path}: entry {n} needs integer scene_id, im_id "
                                 f"and obj_id, got {t!r}")
            if t["obj_id"] not in self.models_info:
                raise ValueError(f"{self.targets_path}: entry {n}: object {t['obj_id']} has no "
                                 "model in models_info.json")
        return data


def _by_image(data, path: Path) -> dict:
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected an object keyed by image id")
    try:
        return {int(k): v for k, v in data.items()}
    except ValueError as error:
        raise ValueError(f"{path}: keys must be image ids ({error})") from error


def _entry(table: dict, im_id: int, where: str):
    if im_id not in table:
        raise ValueError(f"{where}: no entry for image {im_id}")
    return table[im_id]


def _read_png(path: Path, what: str) -> np.ndarray:
    if not path.is_file():
        raise ValueError(f"{path}: missing ({what})")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"{path}: unreadable {what} image")
    return image


# ---------------------------------------------------------------------- results
RESULTS_HEADER = ("scene_id", "im_id", "obj_id", "score", "R", "t", "time")


def results_rows(estimates: list[dict]) -> list[list]:
    """BOP CSV rows from dicts with scene_id, im_id, obj_id, score, R (3, 3), t_m (3,) and
    time_s (per image: every row of one image carries the same time)."""
    return [[e["scene_id"], e["im_id"], e["obj_id"], f"{e['score']:.6f}",
             " ".join(f"{x:.8f}" for x in np.asarray(e["R"]).ravel()),
             " ".join(f"{x / MM:.4f}" for x in np.asarray(e["t_m"]).ravel()),
             f"{e['time_s']:.4f}"] for e in estimates]


def results_csv_name(method: str, dataset: str, split: str) -> str:
    """The BOP results file name ``METHOD_DATASET-SPLIT.csv``.

    BOP's evaluation reads method, dataset and split back by splitting the stem on ``_`` and
    then ``-``, so the method must not contain ``_`` and the dataset and split neither ``_``
    nor ``-``.

    Raises:
        ValueError: a name that would be read back as something else.
    """
    name = f"{method}_{dataset}-{split}.csv"
    if parse_results_csv_name(name) != (method, dataset, split):
        raise ValueError(f"BOP results name {name!r} would be read back as "
                         f"{parse_results_csv_name(name)}")
    return name


def parse_results_csv_name(name: str) -> tuple[str, str, str]:
    """``(method, dataset, split)`` of a results file name, read as BOP's tools read it.

    Raises:
        ValueError: the name does not have the form ``METHOD_DATASET-SPLIT.csv`` (each part
        non-empty; method without ``_``, dataset and split without ``_`` or ``-``).
    """
    stem, dot, suffix = name.partition(".")
    parts = stem.split("_")
    dataset_split = parts[1].split("-") if len(parts) == 2 else []
    if suffix != "csv" or len(dataset_split) != 2 or not all(parts + dataset_split):
        raise ValueError(f"BOP results file must be named METHOD_DATASET-SPLIT.csv (method "
                         f"without '_', dataset and split without '_' or '-'), got {name!r}")
    return parts[0], dataset_split[0], dataset_split[1]


def write_results_csv(path: str | Path, estimates: list[dict]) -> Path:
    """Write a BOP results CSV (R row-major, t in mm, time in s per image).

    Raises:
        ValueError: the file name does not parse as BOP's (:func:`parse_results_csv_name`).
    """
    path = Path(path)
    parse_results_csv_name(path.name)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(RESULTS_HEADER)
        writer.writerows(results_rows(estimates))
    return path


def read_results_csv(path: str | Path) -> list[dict]:
    """Inverse of :func:`write_results_csv` (R (3, 3), t in metres).

    Raises:
        ValueError: a malformed file (the file and row named).
    """
    path = Path(path)
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except (UnicodeDecodeError, csv.Error) as error:
        raise ValueError(f"{path}: not a BOP results CSV ({error})") from error
    out = []
    for n, r in enumerate(rows, start=2):
        try:
            out.append({"scene_id": int(r["scene_id"]), "im_id": int(r["im_id"]),
                        "obj_id": int(r["obj_id"]), "score": float(r["score"]),
                        "R": np.array(r["R"].split(), dtype=np.float64).reshape(3, 3),
                        "t_m": np.array(r["t"].split(), dtype=np.float64).reshape(3) * MM,
                        "time_s": float(r["time"])})
        except (KeyError, TypeError, ValueError, AttributeError) as error:
            raise ValueError(f"{path}: line {n} is not a BOP result ({error!r})") from error
    return out
