"""Viewpoint codebooks: per object, N views on a sphere of radius 5× the diameter, rendered,
preprocessed exactly as queries are and encoded by the network; and a database folder of them.

On disk, one folder per object (``DB/<object_id>/``): ``meta.json`` (object id, diameter,
symmetry, mesh hash, weights id, settings), ``embeddings.npy`` (N, D) float32,
``rotations.npy`` (N, 3, 3) virtual-camera rotations, ``features.npy`` (N, C, h, w) float16
and ``images.npy`` (N, S, S) uint8 crops (both memory-mapped: a query reads only its top-K
rows), ``histograms.npy`` (N, 40) non-learned descriptors, and ``mesh.ply`` (millimetres)
for rendering hypotheses. Everything loads without pickle. A folder is written under a
temporary name and renamed, so adding or removing an object never disturbs the others or leaves
half a codebook.

Convention: rotations are object-to-virtual-camera (see :mod:`ove6d.preprocess`).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ove6d.descriptors import histogram_descriptor
from ove6d.mesh import ObjectModel, export_mesh, load_mesh
from ove6d.network import OVE6DNet, encode
from ove6d.symmetry import Symmetry
from ove6d.transforms import fibonacci_sphere, viewpoint_rotations
from ove6d.views import ViewRenderer

FORMAT_VERSION = 2
ARRAYS = ("embeddings", "rotations", "features", "images", "histograms")
IMAGE_SCALE = 127.5  # uint8 crop = round(normalised depth × scale), 0 = background


def quantize_crops(crops: np.ndarray) -> np.ndarray:
    """(N, S, S) float crops -> uint8 (object pixels 1..255, background 0)."""
    q = np.clip(np.rint(crops * IMAGE_SCALE), 1, 255).astype(np.uint8)
    return np.where(crops > 0, q, 0).astype(np.uint8)


def dequantize_crops(images: np.ndarray) -> np.ndarray:
    """Inverse of :func:`quantize_crops` (to within half a step), float32."""
    return np.asarray(images, dtype=np.float32) / IMAGE_SCALE


@dataclass(frozen=True, eq=False)
class Codebook:
    """One object's codebook (arrays may be memory-mapped, read-only).

    Attributes:
        meta: the ``meta.json`` contents.
        embeddings: (N, D) float32 unit vectors. rotations: (N, 3, 3).
        features: (N, C, h, w) float16. images: (N, S, S) uint8 quantised crops.
        histograms: (N, 40) float32.
        model: the object (mesh in metres, symmetry).
    """

    meta: dict
    embeddings: np.ndarray
    rotations: np.ndarray
    features: np.ndarray
    images: np.ndarray
    histograms: np.ndarray
    model: ObjectModel

    @property
    def object_id(self) -> str:
        return self.meta["object_id"]

    @property
    def diameter_m(self) -> float:
        return float(self.meta["diameter_m"])


def build_codebook(network: OVE6DNet, obj: ObjectModel, views: int = 4000,
                   distance_factor: float = 5.0, crop_margin: float = 1.3,
                   batch_size: int = 500, progress: bool = False) -> Codebook:
    """Render, preprocess and encode ``views`` viewpoints of ``obj`` (in memory); ``progress``
    shows a bar on stderr."""
    if views < 1:
        raise ValueError(f"a codebook needs at least one view, got {views}")
    start = time.perf_counter()
    R = viewpoint_rotations(fibonacci_sphere(views))
    renderer = ViewRenderer([obj.mesh], [obj.diameter_m], network.config.input_size, crop_margin)
    histograms, rotations, features, images, embeddings = [], [], [], [], []
    try:
        for s in tqdm(range(0, views, batch_size), desc=f"codebook {obj.name}", unit="batch",
                      disable=not progress, leave=False):
            c, r = renderer.render_crops(0, R[s : s + batch_size], distance_factor * obj.diameter_m)
            e, f = encode(network, c, keep_features=True)
            histograms.append(histogram_descriptor(c))
            rotations.append(r)
            features.append(f.astype(np.float16))
            images.append(quantize_crops(c))
            embeddings.append(e)
    finally:
        renderer.close()
    meta = {"format": FORMAT_VERSION, "object_id": obj.name, "diameter_m": obj.diameter_m,
            "symmetry": obj.symmetry.to_json(), "mesh_hash": obj.mesh_hash,
            "weights_id": getattr(network, "weights_id", "untrained"), "views": views,
            "distance_factor": distance_factor, "crop_margin": crop_margin,
            "input_size": network.config.input_size, "build_seconds": time.perf_counter() - start}
    return Codebook(meta, np.concatenate(embeddings), np.concatenate(rotations),
                    np.concatenate(features), np.concatenate(images), np.concatenate(histograms),
                    obj)


def save_codebook(codebook: Codebook, folder: str | Path) -> Path:
    """Write ``codebook`` to ``folder`` atomically (a temporary sibling, then a rename)."""
    folder = Path(folder)
    tmp = folder.with_name(f".{folder.name}.tmp-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for name in ARRAYS:
        np.save(tmp / f"{name}.npy", getattr(codebook, name))
    export_mesh(codebook.model.mesh, tmp / "mesh.ply", units="mm")
    (tmp / "meta.json").write_text(json.dumps(codebook.meta, indent=2))
    if folder.exists():
        shutil.rmtree(folder)
    os.replace(tmp, folder)
    return folder


def load_codebook(folder: str | Path, weights_id: str | None = None) -> Codebook:
    """Open a saved codebook, features memory-mapped.

    Raises:
        FileNotFoundError: no codebook there. ValueError: a corrupt or foreign file (named), or
            a codebook made by other weights than ``weights_id``.
    """
    folder = Path(folder)
    meta_path = folder / "meta.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"no codebook in {folder} (meta.json missing)")
    try:
        meta = json.loads(meta_path.read_text())
        if meta.get("format") != FORMAT_VERSION:
            raise ValueError(f"format {meta.get('format')!r}, expected {FORMAT_VERSION}")
        symmetry = Symmetry.from_json(meta["symmetry"])
        views = int(meta["views"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{meta_path}: not an OVE6D codebook ({exc})") from exc
    if weights_id is not None and meta["weights_id"] != weights_id:
        raise ValueError(
            f"{folder}: codebook of {meta['object_id']!r} was made with weights "
            f"{meta['weights_id']}, the estimator uses {weights_id}; rebuild it "
            f"(ove6d codebook add) with the current weights")
    arrays = {}
    for name in ARRAYS:
        path = folder / f"{name}.npy"
        try:
            arrays[name] = np.load(path, mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: unreadable codebook array ({exc})") from exc
        if len(arrays[name]) != views:
            raise ValueError(f"{path}: {len(arrays[name])} rows, meta.json says {views}")
    mesh = load_mesh(folder / "mesh.ply", units="mm", center=False)
    model = ObjectModel(meta["object_id"], mesh, symmetry)
    return Codebook(meta, np.asarray(arrays["embeddings"]), np.asarray(arrays["rotations"]),
                    arrays["features"], arrays["images"], np.asarray(arrays["histograms"]), model)


class CodebookDatabase:
    """A folder of codebooks, one sub-folder per object id."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def folder(self, object_id: str) -> Path:
        if not object_id or "/" in object_id or object_id.startswith("."):
            raise ValueError(f"invalid object id {object_id!r}")
        return self.root / object_id

    def add(self, network: OVE6DNet, obj: ObjectModel, views: int = 4000,
            overwrite: bool = False, progress: bool = False) -> Codebook:
        """Build and store the codebook of ``obj`` under its name."""
        folder = self.folder(obj.name)
        if folder.exists() and not overwrite:
            raise ValueError(f"{obj.name!r} is already in {self.root}; remove it or overwrite")
        codebook = build_codebook(network, obj, views, progress=progress)
        save_codebook(codebook, folder)
        return codebook

    def ensure(self, network: OVE6DNet, obj: ObjectModel, views: int = 4000,
               progress: bool = False) -> bool:
        """Build the codebook of ``obj`` unless one made from the same mesh, weights and number
        of views is stored; returns whether it was (re)built."""
        meta_path = self.folder(obj.name) / "meta.json"
        if meta_path.is_file():
            meta = json.loads(meta_path.read_text())
            if (meta.get("format"), meta.get("weights_id"), meta.get("views"),
                    meta.get("mesh_hash")) == (FORMAT_VERSION, getattr(network, "weights_id",
                                                                       "untrained"),
                                               views, obj.mesh_hash):
                return False
        self.add(network, obj, views, overwrite=True, progress=progress)
        return True

    def list(self) -> list[dict]:
        """``meta.json`` of every object, sorted by id."""
        if not self.root.is_dir():
            return []
        return [json.loads((p / "meta.json").read_text())
                for p in sorted(self.root.iterdir())
                if p.is_dir() and not p.name.startswith(".") and (p / "meta.json").is_file()]

    def remove(self, object_id: str) -> None:
        folder = self.folder(object_id)
        if not folder.is_dir():
            raise ValueError(f"unknown object id {object_id!r} in {self.root}")
        shutil.rmtree(folder)

    def open(self, object_id: str, weights_id: str | None = None) -> Codebook:
        folder = self.folder(object_id)
        if not folder.is_dir():
            known = [m["object_id"] for m in self.list()]
            raise ValueError(f"unknown object id {object_id!r}; the database has {known}")
        return load_codebook(folder, weights_id)
