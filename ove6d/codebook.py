"""Viewpoint codebooks: per object, N views on a sphere of radius 5× the diameter, rendered,
preprocessed exactly as queries are and encoded by the network.

On disk, a codebook is one folder: ``meta.json`` (object id, diameter, symmetry, mesh hash,
weights id, settings, and the shape, dtype and CRC-32 of every array),
``embeddings.npy`` (N, D) float32, ``rotations.npy`` (N, 3, 3) virtual-camera rotations,
``inplane_terms.npy`` (N, C/8, S/16, S/16) float16 (each view's share of the in-plane head's
first convolution, all that head needs of a view: 1/32 of its feature map), ``images.npy`` +
``image_offsets.npy`` (the (S, S) uint8 crops, each zlib-compressed, back to back: lossless,
a sixth to a tenth of their raw size: most of a crop is background), ``histograms.npy``
(N, 40) non-learned descriptors, and ``mesh_vertices.npy`` (V, 3) float64 metres +
``mesh_faces.npy`` (F, 3) int64 for rendering hypotheses (meshes over
:data:`RENDER_MAX_FACES` faces are rendered and stored decimated). About 6 MB per object at
N = 4000. Every array is memory-mapped (a query reads the embeddings and its top-K rows of
the rest), so an opened codebook costs almost no memory until it is queried; everything loads
without pickle and is checked on opening (:func:`check_codebook`: ~2 ms; CRC-32 checksums
read from the files, not through the maps). A database of them, with atomic replacement, is
:mod:`ove6d.codebook_db`.

Convention: rotations are object-to-virtual-camera (see :mod:`ove6d.preprocess`).
"""

from __future__ import annotations

import json
import math
import mmap
import os
import re
import shutil
import time
import zlib
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
import trimesh
from tqdm import tqdm

from ove6d.descriptors import histogram_descriptor
from ove6d.devices import module_device, to_numpy
from ove6d.mesh import ObjectModel, simplified
from ove6d.network import OVE6DNet, encode, for_inference
from ove6d.symmetry import Symmetry
from ove6d.transforms import fibonacci_sphere, viewpoint_rotations
from ove6d.views import ViewRenderer

FORMAT_VERSION = 4
ARRAYS = ("embeddings", "rotations", "inplane_terms", "image_offsets", "images", "histograms",
          "mesh_vertices", "mesh_faces")
CHECKED_ON_QUERY = ("embeddings", "rotations")
"""Arrays every query reads whole (~1.3 MB for N = 4000): their checksums and finiteness are
checked when a codebook opens, or, for one opened with ``defer_checks``, on its first query
(:func:`verify_deferred`), which reads them anyway."""
CHECKED_ON_OPENING = ("image_offsets", "mesh_vertices", "mesh_faces")
"""Arrays whose checksums and finiteness every opening checks: those opening itself reads (the
crops' offsets, the mesh). The in-plane terms and crops (a few rows per query) and the
histograms (the non-learned retrieval's) only a full check does."""
DTYPES = {"image_offsets": "<i8", "images": "|u1", "mesh_vertices": "<f8", "mesh_faces": "<i8"}
"""Arrays whose dtype the format fixes (addresses, compressed bytes, the mesh)."""
EXTRA_ROWS = {"image_offsets": 1}
"""Rows beyond one per view (``views + 1`` offsets); the crops' bytes and the mesh's arrays
have rows of their own."""
OWN_ROWS = ("images", "mesh_vertices", "mesh_faces")
CHUNK_BYTES = 1 << 22  # checksums read files in pieces of 4 MiB
META_FIELDS = {"object_id": str, "diameter_m": (int, float), "views": int, "weights_id": str,
               "mesh_hash": str, "input_size": int, "crop_margin": (int, float),
               "symmetry": dict, "arrays": dict}
RENDER_MAX_FACES = 200_000
"""Meshes with more faces are rendered (and stored for hypothesis renders) decimated to this."""
IMAGE_SCALE = 127.5  # uint8 crop = round(normalised depth × scale), 0 = background
_NPY_HEADER = re.compile(rb"\{'descr': '(?P<descr>[<>|][fiu][1248])', 'fortran_order': "
                         rb"(?P<fortran>True|False), 'shape': \((?P<shape>(?:\d+, )*\d*,?)\), "
                         rb"\} *\n")
"""The header :func:`numpy.save` writes (format 1.0) for arrays of plain numbers."""


def quantize_crops(crops: np.ndarray) -> np.ndarray:
    """(N, S, S) float crops -> uint8 (object pixels 1..255, background 0)."""
    q = np.clip(np.rint(crops * IMAGE_SCALE), 1, 255).astype(np.uint8)
    return np.where(crops > 0, q, 0).astype(np.uint8)


def dequantize_crops(images: np.ndarray) -> np.ndarray:
    """Inverse of :func:`quantize_crops` (to within half a step), float32."""
    return np.asarray(images, dtype=np.float32) / IMAGE_SCALE


@dataclass(frozen=True, eq=False)
class CropStore:
    """N quantised (S, S) crops, each compressed with zlib, stored back to back.

    Attributes:
        data: (B,) uint8 compressed bytes (memory-mapped when opened from disk).
        offsets: (N + 1,) int64; crop i is ``data[offsets[i]:offsets[i + 1]]``.
        size: S. source: what error messages name (the file).
    """

    data: np.ndarray
    offsets: np.ndarray
    size: int
    source: str = "crops"

    @classmethod
    def compress(cls, images: np.ndarray) -> CropStore:
        """From (N, S, S) uint8 crops (:func:`quantize_crops`)."""
        chunks = [zlib.compress(np.ascontiguousarray(image).tobytes(), 6) for image in images]
        offsets = np.concatenate([[0], np.cumsum([len(c) for c in chunks])]).astype(np.int64)
        data = np.frombuffer(b"".join(chunks), dtype=np.uint8)
        return cls(data, offsets, int(images.shape[1]))

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def rows(self, indices: np.ndarray) -> np.ndarray:
        """(k, S, S) uint8 crops ``indices`` (read in file order; each bounded to S·S bytes).

        Raises:
            ValueError: a crop does not decompress to exactly S·S bytes (a damaged file).
        """
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        n, size = len(self), self.size * self.size
        out = np.empty((len(indices), self.size, self.size), np.uint8)
        for j in np.argsort(indices, kind="stable"):
            i = int(indices[j])
            if not 0 <= i < n:
                raise IndexError(f"crop {i} of {n}")
            inflater = zlib.decompressobj()
            try:
                raw = inflater.decompress(
                    self.data[self.offsets[i] : self.offsets[i + 1]].tobytes(), size)
            except zlib.error as exc:
                raise ValueError(f"{self.source}: crop {i} is damaged ({exc})") from None
            if len(raw) != size or not inflater.eof:
                raise ValueError(f"{self.source}: crop {i} is damaged (not {size} bytes)")
            out[j] = np.frombuffer(raw, np.uint8).reshape(self.size, self.size)
        return out


@dataclass(frozen=True, eq=False)
class Codebook:
    """One object's codebook (arrays may be memory-mapped, read-only).

    Attributes:
        meta: the ``meta.json`` contents.
        embeddings: (N, D) float32 unit vectors. rotations: (N, 3, 3).
        inplane_terms: (N, C/8, S/16, S/16) float16 (see ``OVE6DNet.inplane_view_terms``).
        crops: the N quantised (S, S) crops. histograms: (N, 40) float32.
        model: the object (mesh in metres, symmetry).
        unchecked: the folder it was opened from while the checksums of
            :data:`CHECKED_ON_QUERY` are still to be checked (``defer_checks``), else None.
    """

    meta: dict
    embeddings: np.ndarray
    rotations: np.ndarray
    inplane_terms: np.ndarray
    crops: CropStore
    histograms: np.ndarray
    model: ObjectModel
    unchecked: Path | None = None

    @property
    def object_id(self) -> str:
        return self.meta["object_id"]

    @property
    def diameter_m(self) -> float:
        return float(self.meta["diameter_m"])


def build_codebook(network: OVE6DNet, obj: ObjectModel, views: int = 4000,
                   distance_factor: float = 5.0, crop_margin: float = 1.3,
                   batch_size: int = 500, progress: bool = False) -> Codebook:
    """Render, preprocess and encode ``views`` viewpoints of ``obj`` (in memory), the network
    where its parameters are; ``progress`` shows a bar on stderr."""
    if views < 1:
        raise ValueError(f"a codebook needs at least one view, got {views}")
    start = time.perf_counter()
    network = for_inference(network)
    device = module_device(network)
    R = viewpoint_rotations(fibonacci_sphere(views))
    mesh = simplified(obj.mesh, RENDER_MAX_FACES)
    distance_m = distance_factor * obj.diameter_m
    histograms, rotations, terms, images, embeddings = [], [], [], [], []
    # Views are rendered and preprocessed on a thread of their own (it holds the GL context)
    # while the network encodes the batch before: the two overlap on the cores.
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="codebook-views") as views_thread:
        renderer = views_thread.submit(ViewRenderer, [mesh], [obj.diameter_m],
                                       network.config.input_size, crop_margin).result()

        def render(s: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
            crops, R_virtual = renderer.render_crops(0, R[s : s + batch_size], distance_m)
            return crops, R_virtual, histogram_descriptor(crops), quantize_crops(crops)

        try:
            starts = range(0, views, batch_size)
            pending = views_thread.submit(render, 0)
            for s in tqdm(starts, desc=f"codebook {obj.name}", unit="batch",
                          disable=not progress, leave=False):
                c, r, h, q = pending.result()
                if s + batch_size < views:
                    pending = views_thread.submit(render, s + batch_size)
                e, f = encode(network, c, keep_features=True)
                with torch.no_grad():
                    t = to_numpy(network.inplane_view_terms(torch.from_numpy(f).to(device)))
                histograms.append(h)
                rotations.append(r)
                terms.append(t.astype(np.float16))
                images.append(q)
                embeddings.append(e)
        finally:
            views_thread.submit(renderer.close).result()
    meta = {"format": FORMAT_VERSION, "object_id": obj.name, "diameter_m": obj.diameter_m,
            "symmetry": obj.symmetry.to_json(), "mesh_hash": obj.mesh_hash,
            "weights_id": getattr(network, "weights_id", "untrained"), "views": views,
            "distance_factor": distance_factor, "crop_margin": crop_margin,
            "input_size": network.config.input_size, "build_seconds": time.perf_counter() - start}
    return Codebook(meta, np.concatenate(embeddings), np.concatenate(rotations),
                    np.concatenate(terms), CropStore.compress(np.concatenate(images)),
                    np.concatenate(histograms),
                    obj if mesh is obj.mesh else ObjectModel(obj.name, mesh, obj.symmetry))


def save_codebook(codebook: Codebook, folder: str | Path) -> Path:
    """Write ``codebook`` to the new folder ``folder``, atomically: a temporary sibling, then a
    rename (a killed writer leaves only the temporary, which
    :class:`~ove6d.codebook_db.CodebookDatabase` cleans up).

    Raises:
        ValueError: ``folder`` exists (replace codebooks through a database).
    """
    folder = Path(folder)
    if folder.exists():
        raise ValueError(f"{folder} exists; a codebook is written to a new folder")
    tmp = folder.with_name(f".{folder.name}.tmp-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        arrays = {}
        for name in ARRAYS:
            array = np.ascontiguousarray(_stored_array(codebook, name))
            np.save(tmp / f"{name}.npy", array)
            arrays[name] = {"shape": list(array.shape), "dtype": array.dtype.str,
                            "crc32": f"{zlib.crc32(array.data) & 0xFFFFFFFF:08x}"}
        meta = {**codebook.meta, "arrays": arrays}
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2, allow_nan=False))
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def load_codebook(folder: str | Path, weights_id: str | None = None,
                  full_check: bool = False, defer_checks: bool = False) -> Codebook:
    """Open a saved codebook, in-plane terms and crops memory-mapped, after
    :func:`check_codebook` (``full_check``: also the checksums of the memory-mapped arrays;
    ``defer_checks``: the checksums of :data:`CHECKED_ON_QUERY` left to
    :func:`verify_deferred`, for a caller that opens many codebooks and queries few).

    Raises:
        FileNotFoundError: no codebook there. ValueError: a corrupt, partial or foreign codebook
            (the file and the problem named), or one made by other weights than ``weights_id``.
    """
    folder = Path(folder)
    defer_checks = defer_checks and not full_check
    meta, arrays, symmetry = _checked(folder, _checksummed(full_check, defer_checks))
    if weights_id is not None and meta["weights_id"] != weights_id:
        raise ValueError(
            f"{folder}: codebook of {meta['object_id']!r} was made with weights "
            f"{meta['weights_id']}, the estimator uses {weights_id}; rebuild it "
            f"(ove6d codebook add) with the current weights")
    # Checked when the codebook was built (validate_mesh); its checksum and faces since.
    mesh = trimesh.Trimesh(np.array(arrays["mesh_vertices"]), np.array(arrays["mesh_faces"]),
                           process=False)
    model = ObjectModel(meta["object_id"], mesh, symmetry)
    crops = CropStore(arrays["images"], np.array(arrays["image_offsets"]), meta["input_size"],
                      str(folder / "images.npy"))
    return Codebook(meta, arrays["embeddings"], arrays["rotations"], arrays["inplane_terms"],
                    crops, arrays["histograms"], model, folder if defer_checks else None)


def verify_deferred(codebook: Codebook) -> Codebook:
    """``codebook`` with the checks ``defer_checks`` left out done: the checksums and
    finiteness of :data:`CHECKED_ON_QUERY`, from their memory-mapped pages (a query reads them
    anyway). A codebook without deferred checks comes back as it is.

    Raises:
        ValueError: an array changed or damaged since it was written, naming its file.
    """
    if codebook.unchecked is None:
        return codebook
    for name in CHECKED_ON_QUERY:
        array = _stored_array(codebook, name)
        _check_bytes(codebook.unchecked / f"{name}.npy", array, [array.data],
                     codebook.meta["arrays"][name]["crc32"])
    return replace(codebook, unchecked=None)


def _stored_array(codebook: Codebook, name: str) -> np.ndarray:
    """The array ``name`` of :data:`ARRAYS` as it is written."""
    if name == "images":
        return codebook.crops.data
    if name == "image_offsets":
        return codebook.crops.offsets
    if name == "mesh_vertices":
        return np.asarray(codebook.model.mesh.vertices, dtype=np.float64)
    if name == "mesh_faces":
        return np.asarray(codebook.model.mesh.faces, dtype=np.int64)
    return getattr(codebook, name)


def check_codebook(folder: str | Path, full_check: bool = False) -> tuple[dict, dict]:
    """Check a codebook folder; returns ``(meta, arrays)`` (arrays memory-mapped).

    Always: ``meta.json`` (format, fields and their types, a finite positive diameter), every
    array's shape and dtype against ``meta.json`` and the number of views, the CRC-32 and
    finiteness of :data:`CHECKED_ON_OPENING` and :data:`CHECKED_ON_QUERY`, the crop offsets'
    consistency, the mesh's faces
    (they index its vertices). ``full_check``: also the CRC-32 of the in-plane terms, crops and
    histograms, and their finiteness (every byte: a few ms for N = 4000).
    Checksums are computed from file reads, so checking maps no page of an array.

    Raises:
        FileNotFoundError: a file is missing (a partial codebook, or one deleted while being
            read). ValueError: the first problem found, naming the file.
    """
    meta, arrays, _ = _checked(Path(folder), _checksummed(full_check, defer_checks=False))
    return meta, arrays


def _checksummed(full_check: bool, defer_checks: bool) -> tuple[str, ...]:
    """The arrays whose checksums and finiteness an opening checks."""
    if full_check:
        return ARRAYS
    return CHECKED_ON_OPENING + (() if defer_checks else CHECKED_ON_QUERY)


def _checked(folder: Path, checksummed: tuple[str, ...]) -> tuple[dict, dict, Symmetry]:
    """:func:`check_codebook` with the checksums of ``checksummed`` (see
    :func:`_checksummed`), and the symmetry ``meta.json`` describes."""
    meta_path = folder / "meta.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"no codebook in {folder} (meta.json missing)")
    meta, symmetry = _read_meta(meta_path)
    arrays = {}
    for name in ARRAYS:
        path = folder / f"{name}.npy"
        try:
            array, offset = _map_npy(path)
        except FileNotFoundError:
            raise FileNotFoundError(f"{path}: missing (a partial codebook?)") from None
        except Exception as exc:  # numpy: ValueError, EOFError, SyntaxError, TokenError...
            raise ValueError(f"{path}: unreadable codebook array ({exc!r})") from exc
        expected = meta["arrays"][name]
        if name in DTYPES and array.dtype.str != DTYPES[name]:
            raise ValueError(f"{path}: {array.dtype.str}, a codebook's {name} are {DTYPES[name]}")
        if list(array.shape) != expected["shape"] or array.dtype.str != expected["dtype"]:
            raise ValueError(f"{path}: {array.dtype.str} {list(array.shape)}, meta.json says "
                             f"{expected['dtype']} {expected['shape']}")
        if name == "images":
            rows = int(arrays["image_offsets"][-1])
        elif name in OWN_ROWS:
            rows = len(array) if array.ndim == 2 and array.shape[1] == 3 and len(array) else -1
        else:
            rows = meta["views"] + EXTRA_ROWS.get(name, 0)
        if array.ndim == 0 or len(array) != rows:
            raise ValueError(f"{path}: shape {list(array.shape)} does not fit meta.json's "
                             f"{meta['views']} views (or a mesh's (n, 3))")
        if name in checksummed:
            _check_file(path, array, offset, expected["crc32"])
        if name == "image_offsets" and (array[0] != 0 or (np.diff(array) <= 0).any()):
            raise ValueError(f"{path}: crop offsets do not start at 0 and increase")
        arrays[name] = array
    faces = arrays["mesh_faces"]
    if faces.min() < 0 or faces.max() >= len(arrays["mesh_vertices"]):
        raise ValueError(f"{folder / 'mesh_faces.npy'}: faces index missing vertices")
    return meta, arrays, symmetry


def _map_npy(path: Path) -> tuple[np.ndarray, int]:
    """A ``.npy`` file memory-mapped read-only, and the file offset of its data: one open, no
    pickle, no object dtype. The headers :func:`numpy.save` writes are matched by a strict
    pattern; any other goes to numpy's readers (their ``ast.literal_eval`` took a third of an
    opening's time).

    Raises:
        ValueError: not a C-ordered ``.npy`` array of plain numbers, or shorter than its
            header says.
    """
    with open(path, "rb") as f:
        head = f.read(10)
        found = None
        if head[:8] == b"\x93NUMPY\x01\x00":
            found = _NPY_HEADER.fullmatch(f.read(int.from_bytes(head[8:10], "little")))
        if found is None:  # numpy's readers, for any other header layout
            f.seek(0)
            major, _ = np.lib.format.read_magic(f)
            read_header = (np.lib.format.read_array_header_1_0 if major == 1
                           else np.lib.format.read_array_header_2_0)
            shape, fortran_order, dtype = read_header(f)
        else:
            dtype, fortran_order = np.dtype(found["descr"].decode()), found["fortran"] == b"True"
            shape = tuple(int(n) for n in found["shape"].split(b",") if n.strip())
        if dtype.hasobject or fortran_order:
            raise ValueError(f"{dtype} {'Fortran' if fortran_order else 'C'}-ordered: not a "
                             f"codebook array")
        offset, count = f.tell(), math.prod(shape)
        buffer = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    return np.frombuffer(buffer, dtype, count, offset).reshape(shape), offset


def _check_file(path: Path, array: np.ndarray, offset: int, crc32: str) -> None:
    """:func:`_check_bytes` of a memory-mapped array's bytes read from its file (data at
    ``offset``) in :data:`CHUNK_BYTES` pieces (the map is not touched)."""
    def chunks():
        left = array.nbytes
        with open(path, "rb") as f:
            f.seek(offset)
            while left:
                chunk = f.read(min(CHUNK_BYTES, left))
                if not chunk:
                    raise ValueError(f"{path}: truncated")
                left -= len(chunk)
                yield chunk
    _check_bytes(path, array, chunks(), crc32)


def _check_bytes(path: Path, array: np.ndarray, chunks: Iterable, crc32: str) -> None:
    """The CRC-32 (and, for floats, finiteness) of ``array``'s bytes given in ``chunks``
    (buffers) against ``crc32``; ValueError naming ``path``."""
    crc, finite = 0, True
    dtype = array.dtype if array.dtype.kind == "f" else None
    for chunk in chunks:
        crc = zlib.crc32(chunk, crc)
        if dtype is not None:
            finite = finite and bool(np.isfinite(np.frombuffer(chunk, dtype)).all())
    if f"{crc & 0xFFFFFFFF:08x}" != crc32:
        raise ValueError(f"{path}: checksum mismatch (the file was changed or damaged)")
    if not finite:
        raise ValueError(f"{path}: holds NaN or inf")


def _read_meta(path: Path) -> tuple[dict, Symmetry]:
    """``meta.json`` with its fields' types checked (ValueError naming the file and field), and
    the symmetry it describes."""
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not an OVE6D codebook (unreadable JSON: {exc})") from exc
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: not an OVE6D codebook (not a JSON object)")
    if meta.get("format") != FORMAT_VERSION:
        raise ValueError(f"{path}: not an OVE6D codebook of format {FORMAT_VERSION} (format "
                         f"{meta.get('format')!r}); rebuild it (ove6d codebook add --overwrite)")
    for key, kind in META_FIELDS.items():
        value = meta.get(key)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise ValueError(f"{path}: not an OVE6D codebook (field {key!r} is {value!r})")
    if not (np.isfinite(meta["diameter_m"]) and meta["diameter_m"] > 0 and meta["views"] >= 1
            and meta["input_size"] >= 1
            and np.isfinite(meta["crop_margin"]) and meta["crop_margin"] > 0):
        raise ValueError(f"{path}: not an OVE6D codebook (diameter_m {meta['diameter_m']!r}, "
                         f"views {meta['views']!r}, input_size {meta['input_size']!r}, "
                         f"crop_margin {meta['crop_margin']!r})")
    for name in ARRAYS:
        entry = meta["arrays"].get(name)
        if not (isinstance(entry, dict) and isinstance(entry.get("shape"), list)
                and isinstance(entry.get("dtype"), str) and isinstance(entry.get("crc32"), str)):
            raise ValueError(f"{path}: not an OVE6D codebook (arrays.{name} is {entry!r})")
    try:
        symmetry = Symmetry.from_json(meta["symmetry"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not an OVE6D codebook (symmetry: {exc})") from exc
    return meta, symmetry
